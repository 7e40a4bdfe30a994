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


def set_nice(value: int) -> Optional[str]:
    """
    Give every thread of this process the niceness value (19: the least CPU beside others).

    For a viewer beside the graph (foxglove_live): on 2 cores its CPU is the recorder's and
    the graph's, yet it must get some (SCHED_IDLE may give it none while a core is busy).
    Any user may lower its own priority; None, or why not.
    """
    try:
        for tid in os.listdir('/proc/self/task'):
            os.setpriority(os.PRIO_PROCESS, int(tid), value)
    except OSError as exc:
        return str(exc.strerror)
    return None


def tty_workers() -> list:
    """
    Return the thread ids of the kernel's unbound workqueue threads (`kworker/u*`).

    They run the tty layer's receive work (flush_to_ldisc): the bytes of a USB serial port
    (the Nucleo's ST-LINK) or of a pseudo-terminal (the emulator) reach their reader only
    once one of them has run, and a read or a poll that finds no input waits for it. They
    run on the ordinary scheduler, so beside a CPU-bound process a STATE waited 0.5-4 ms
    for a core while the graph under SCHED_FIFO was ready (docs, "On a busy PC").
    """
    pids = []
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/comm') as stream:
                    if stream.read().startswith('kworker/u'):
                        pids.append(int(entry))
            except OSError:   # gone meanwhile
                continue
    return pids


def raise_tty_workers(priority: int) -> tuple:
    """
    Put the tty workers under SCHED_FIFO at priority; return (what to restore, refusal).

    The first is {tid: (policy, priority)} of each thread changed, for
    `restore_threads`; the second None, or why the OS refused (the threads changed before
    that are in the first). Workers the kernel starts later keep its defaults.
    """
    changed: dict = {}
    for tid in tty_workers():
        try:
            before = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
            if before != (os.SCHED_FIFO, priority):
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
                changed[tid] = before
        except ProcessLookupError:   # the kernel retired it meanwhile
            continue
        except (OSError, AttributeError) as exc:
            return changed, str(getattr(exc, 'strerror', exc))
    return changed, None


def restore_threads(changed: dict) -> None:
    """Give each thread of `raise_tty_workers`'s record its policy and priority back."""
    for tid, (policy, priority) in changed.items():
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
        except OSError:   # retired meanwhile, or no longer ours to change
            continue
