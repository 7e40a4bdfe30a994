"""
Real-time scheduling of a process where the OS allows it (no ROS import here).

Used by the nodes (parameter realtime_priority), the floor ring and the Nucleo emulator.
Never required: a machine without CAP_SYS_NICE or an RT budget refuses, and the caller
says so and runs on the ordinary scheduler.
"""
from __future__ import annotations

import os
from typing import Optional


def set_fifo_priority(priority: int) -> Optional[str]:
    """
    Put every thread of this process (DDS's too) under SCHED_FIFO at priority (1-99).

    Threads are set one by one (/proc/self/task): on Linux a scheduling policy is a thread's,
    and the middleware's threads exist by now. Return None, or why the OS refused.
    """
    try:
        for tid in os.listdir('/proc/self/task'):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return str(getattr(exc, 'strerror', exc))
    return None
