"""The service's heap kept to what it uses (issue 31's soak).

A 30-minute soak (8 sessions back to back, the API read, live streams) grew the service's RSS by
40 % while the memory it held stayed the same: ``mallinfo2`` showed the bytes in use flat at
~79 MB and the free bytes inside glibc's heaps growing from 10 to 95 MB. It is fragmentation,
not a leak: each of the service's threads (the API's worker threads, the sessions' writers, the
recording streams) gets a malloc arena of its own, up to 8 a core, and each arena keeps the
holes left by the sessions' short-lived buffers (decoded chunks, recording batches, streamed
file reads). Two things keep it down, on glibc (nothing is done elsewhere):

- fewer arenas (``mallopt(M_ARENA_MAX)``), set once at start-up before the threads exist,
  unless the operator set ``MALLOC_ARENA_MAX`` (glibc's own variable wins);
- the free pages of every arena handed back to the system (``malloc_trim(0)``) after a session
  has ended, at most once every :data:`TRIM_EVERY_S` (a trim walks the heaps: ~0.5-3 ms on
  this 2-core host, under the arenas' locks, never on a control loop's thread).

bench/README.md ("Soak") has the figures before and after.
"""

from __future__ import annotations

import ctypes
import logging
import os
import sys
import threading
import time

log = logging.getLogger(__name__)

#: glibc's mallopt parameter for the most arenas (malloc.h)
_M_ARENA_MAX = -8
#: the arenas the service keeps (glibc's default is 8 a core)
ARENAS = 2
#: the least time between two trims (s)
TRIM_EVERY_S = 1.0


def _glibc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 - glibc, not musl
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        libc.malloc_trim.argtypes = [ctypes.c_size_t]
    except (OSError, AttributeError):
        return None
    return libc


_LIBC = _glibc()
_lock = threading.Lock()
_last_trim = 0.0


def limit_arenas(arenas: int = ARENAS) -> bool:
    """Keep at most ``arenas`` malloc arenas (call before the service's threads start); False
    where it does not apply (not glibc) or ``MALLOC_ARENA_MAX`` already says."""
    if _LIBC is None or os.environ.get("MALLOC_ARENA_MAX"):
        return False
    return bool(_LIBC.mallopt(_M_ARENA_MAX, arenas))


def release_free_memory(*, now: float | None = None) -> bool:
    """Hand the heaps' free pages back to the system, unless it was done less than
    :data:`TRIM_EVERY_S` ago; True if it trimmed."""
    global _last_trim
    if _LIBC is None:
        return False
    t = time.monotonic() if now is None else now
    with _lock:
        if t - _last_trim < TRIM_EVERY_S:
            return False
        _last_trim = t
    start = time.perf_counter()
    _LIBC.malloc_trim(0)
    log.debug("heap trimmed in %.2f ms", (time.perf_counter() - start) * 1e3)
    return True
