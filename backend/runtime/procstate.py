"""Is a silent peer hung, or only waiting for the machine? What its threads' states say.

Both watchdogs of the process runtime count silence: the device worker's (no heartbeat from
the service) and the supervisor's (nothing from the worker). Silence alone cannot tell a hung
peer from one the machine has not given the CPU to (a browser, a report or a build on the same
cores). Linux can: every thread's scheduler state is in ``/proc/<pid>/task/<tid>/stat``.

- ``stopped``: a thread is stopped (``T``/``t``: SIGSTOP, a debugger). Hung: act at once.
- ``runnable``: a thread is running or waiting for a CPU (``R``). It is working; a watchdog
  allows it a bounded grace (:data:`BUSY_GRACE_S` of the caller) before it acts.
- ``sleeping``: every thread waits (``S``/``D``/``I``) yet the peer said nothing: a deadlock.
  Hung: act at once.
- ``gone``: no such process (``Z``/``X`` or absent).
- ``unknown``: no ``/proc`` (not Linux): the strict rule (silence alone) applies.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Literal

PeerState = Literal["stopped", "runnable", "sleeping", "gone", "unknown"]

#: the most threads looked at (a service has a few dozen; this bounds the work of one look)
MAX_THREADS = 512


def _state_letter(stat: str) -> str:
    # "pid (comm) S ...": comm may hold spaces and parentheses; the state follows the last ")"
    tail = stat[stat.rfind(")") + 1 :].split()
    return tail[0] if tail else "?"


def peer_state(pid: int) -> PeerState:
    """The scheduler state of process ``pid`` as a watchdog reads it (see the module)."""
    if pid <= 0:
        return "unknown"
    base = f"/proc/{pid}/task"
    try:
        tids = os.listdir(base)[:MAX_THREADS]
    except FileNotFoundError:
        return "gone" if os.path.isdir("/proc/self/task") else "unknown"
    except OSError:
        return "unknown"
    letters = set()
    for tid in tids:
        try:
            with open(f"{base}/{tid}/stat", encoding="ascii", errors="replace") as f:
                letters.add(_state_letter(f.read()))
        except OSError:
            continue  # the thread ended meanwhile
    if not letters or letters <= {"Z", "X", "x"}:
        return "gone"
    if letters & {"T", "t"}:
        return "stopped"
    if "R" in letters:
        return "runnable"
    return "sleeping"


class BusyGrace:
    """A watchdog's grace for a silent peer that is busy, not hung.

    :meth:`allows` is True while ``pid``'s silence is shorter than ``grace_s`` and one of its
    threads is runnable (working, or waiting for a CPU); a stopped or all-asleep peer has none.
    ``say(silent_s)`` is called the first time the grace is given (the watchdog logs it)."""

    def __init__(self, pid: int, grace_s: float, say: Callable[[float], None]) -> None:
        self.pid = pid
        self.grace_s = grace_s
        self._say: Callable[[float], None] | None = say

    def allows(self, silent_s: float) -> bool:
        if silent_s >= self.grace_s or peer_state(self.pid) != "runnable":
            return False
        say, self._say = self._say, None
        if say is not None:
            say(silent_s)
        return True
