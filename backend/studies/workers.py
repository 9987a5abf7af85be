"""The worker processes of a study: they start fresh and end with the run that started them.

A study's coordinator (``reachassist study ...``) may die in any way, a ``kill -9`` included. Its
workers must not go on: they would burn the cores and, had they inherited its open files, hold
the study folder's lock so that ``--resume`` answers "another run is writing" until they finish.
So a worker is started with ``spawn`` (it inherits no open file of the run) and, first thing,
arms Linux's parent-death signal (the kernel ends it the moment the run ends) and a thread that
checks its parent every :data:`WATCH_PARENT_S` (for a kernel without that signal)."""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor

#: how often a study's worker checks that the run that started it is still there
WATCH_PARENT_S = 0.5
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _end_with_coordinator(coordinator: int) -> None:
    """A worker's first act (the pool's initializer): end when ``coordinator`` ends."""
    with contextlib.suppress(OSError, AttributeError):  # no prctl: the thread does it
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != coordinator:  # it died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == coordinator:
            time.sleep(WATCH_PARENT_S)
        os._exit(1)

    threading.Thread(target=watch, name="watch-coordinator", daemon=True).start()


def study_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` processes for a study's protocols, ended with this process."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_end_with_coordinator,
        initargs=(os.getpid(),),
    )
