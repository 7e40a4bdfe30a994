"""
Child processes that end with their parent (Linux's PR_SET_PDEATHSIG; no ROS import here).

A `run` or `pil` killed outright (SIGKILL, the OOM killer) cannot stop what it started: the
graph's nodes would go on in their DDS domain, whose lock went with the parent, and QEMU
would spin a core. Each child started with `ends_with_parent` gets a signal when the
thread that started it dies: `run` and the nodes SIGTERM (they stop and close their files
as on Ctrl-C; SIGINT, which a process started in the background of a script inherits
ignored, would not stop `run`), QEMU SIGKILL. Only the main thread starts children here
(a thread that ends would end its children with it). Elsewhere than Linux nothing is
arranged.
"""
from __future__ import annotations

import ctypes
import signal
import sys

PR_SET_PDEATHSIG = 1


def ends_with_parent(sig: int = signal.SIGKILL):
    """
    Return a preexec_fn for subprocess.Popen: the child gets `sig` when its parent dies.

    prctl is looked up here, in the parent: the function the child runs between fork and
    exec only calls it (no loader lock that another thread of the parent might hold).
    """
    if not sys.platform.startswith('linux'):
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def arrange() -> None:
        prctl(PR_SET_PDEATHSIG, sig)
    return arrange
