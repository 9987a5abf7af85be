"""Pacing of a session's loop to the wall clock, its pause, and the e-stop's own flag.

Both runtimes (``thread`` and ``process``, see ``backend.runtime.manager``) drive the loop with
one :class:`Pacer`: it follows the wall clock at the session's speed, holds while paused, counts
pacing windows that end late, and reads the e-stop every control tick. In the process runtime
the e-stop is a word of shared memory written by the API's request thread and read here, by the
device worker's loop, ahead of any queued command (:class:`SharedEstop`).
"""

from __future__ import annotations

import ctypes
import math
import threading
import time
from typing import Any

from backend.sim.loop import StopFlag
from backend.vocabulary.kinds import SPEED_FACTOR_MAX, SPEED_FACTOR_MIN

#: the longest "who" of an e-stop carried in shared memory (an e-mail address is at most 254)
WHO_BYTES = 256


def waits_for_the_writer(factor: float | None) -> bool:
    """Whether a loop at this speed factor (None: as fast as possible) may wait for its writer
    instead of a protective stop when the writer falls behind. Faster than real time the world
    is simulated and nothing moves at that pace, so it may wait (up to ``WRITER_WAIT_S``); in
    real time or slower the loop keeps the clock, as a real device's would."""
    return factor is None or factor > 1.0


def speed_factor(speed: str) -> float | None:
    """``realtime`` -> 1.0, ``as_fast_as_possible`` -> None, a number -> that factor (> 0)."""
    if speed == "realtime":
        return 1.0
    if speed == "as_fast_as_possible":
        return None
    try:
        factor = float(speed)
    except ValueError:
        raise ValueError(
            f"speed must be realtime, as_fast_as_possible or a number, got {speed!r}"
        ) from None
    if not (math.isfinite(factor) and SPEED_FACTOR_MIN <= factor <= SPEED_FACTOR_MAX):
        raise ValueError(
            f"a speed factor must lie in [{SPEED_FACTOR_MIN:g}, {SPEED_FACTOR_MAX:g}], got {factor}"
        )
    return factor


class SharedEstop:
    """The e-stop as two pieces of shared memory: a word (set once, never cleared) and who.

    Made by the service before the worker starts (``ctx`` a multiprocessing context) and handed
    to it with the process; :meth:`press` is a plain memory write, no message, no lock the loop
    could wait on."""

    def __init__(self, ctx: Any = None) -> None:
        # without a context (the thread runtime): plain ctypes memory of this process
        self.word = ctx.RawValue(ctypes.c_int, 0) if ctx is not None else ctypes.c_int(0)
        self.who = (
            ctx.RawArray(ctypes.c_char, WHO_BYTES)
            if ctx is not None
            else ctypes.create_string_buffer(WHO_BYTES)
        )

    def press(self, who: str) -> None:
        """Set the e-stop (the who first, then the word the loop reads)."""
        self.who.value = who.encode("utf-8", "replace")[: WHO_BYTES - 1]
        self.word.value = 1

    @property
    def pressed(self) -> bool:
        return bool(self.word.value)

    def pressed_by(self) -> str:
        return bytes(self.who.value).decode("utf-8", "replace") or "operator"


class Pacer:
    """The loop's pacing hook: follows the wall clock at ``factor`` and holds while paused.

    It looks at the clock every 5 ms of simulated time. A look that finds the loop behind its
    wall-clock schedule by more than one control period counts as a tick-deadline miss
    (``misses``; ``max_lag_s`` is the worst lag seen; ``windows`` the looks taken).

    Every tick it also reads the e-stop: ``shared`` (the process runtime's shared word) is copied
    into ``flag``, which the loop reads at the start of its next tick and answers with zero
    assistance. ``estop_zeroed_at`` is the ``time.monotonic()`` of the first tick run after the
    pacer saw the e-stop (that tick applied zero assistance: an upper bound of the moment), or
    of the loop's end when it ended on that very tick (:meth:`finish`).
    """

    CHECK_S = 0.005
    MISS_AFTER_S = 0.001

    def __init__(
        self,
        factor: float | None,
        flag: StopFlag | None = None,
        shared: SharedEstop | None = None,
    ) -> None:
        self.factor = factor
        self.flag = flag
        self.shared = shared
        self._resume = threading.Event()
        self._resume.set()
        self._t0: float | None = None
        self._held = 0.0
        self._next_check = 0.0
        self.misses = 0
        self.windows = 0
        self.max_lag_s = 0.0
        self._estop_seen = False
        self.estop_zeroed_at: float | None = None

    def pause(self) -> None:
        if self._estop_seen:  # nothing holds a loop that has an e-stop to answer
            return
        self._resume.clear()

    def resume(self) -> None:
        self._resume.set()

    @property
    def paused(self) -> bool:
        return not self._resume.is_set()

    def _watch_estop(self) -> None:
        flag = self.flag
        if flag is None:
            return
        shared = self.shared
        # the word is set once and never cleared: whatever another thread wrote into the flag
        # meanwhile (a protective request), the e-stop is put back every tick
        if shared is not None and flag.kind != "estop" and shared.word.value:
            flag.estop(shared.pressed_by())
        if flag.kind == "estop":
            self._resume.set()  # a paused or held loop runs its zero-assistance tick now
            if self._estop_seen:
                if self.estop_zeroed_at is None:
                    self.estop_zeroed_at = time.monotonic()
            else:
                self._estop_seen = True

    def finish(self) -> None:
        """The loop has ended: an e-stop seen on its last tick was answered by that tick."""
        if self._estop_seen and self.estop_zeroed_at is None:
            self.estop_zeroed_at = time.monotonic()

    def hold(self) -> None:
        """Wait while paused; the time held does not count against the schedule. The e-stop
        is read every 5 ms meanwhile (it ends the hold)."""
        if self._resume.is_set() or self._estop_seen:
            return
        start = time.monotonic()
        while not self._resume.wait(0.005):
            self._watch_estop()
        self._held += time.monotonic() - start

    def __call__(self, t_sim: float) -> None:
        self._watch_estop()
        self.hold()
        if self.factor is None or t_sim < self._next_check:
            return
        self._next_check = t_sim + self.CHECK_S
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now - t_sim / self.factor
        self.windows += 1
        ahead = self._t0 + self._held + t_sim / self.factor - now
        if ahead > 0.0:
            # in slices of at most 5 ms of wall time, reading the e-stop between them (a slow
            # speed factor makes a window of 5 ms of simulated time last longer)
            while ahead > 0.0 and not self._estop_seen:
                time.sleep(min(ahead, self.CHECK_S))
                self._watch_estop()
                ahead = self._t0 + self._held + t_sim / self.factor - time.monotonic()
        elif -ahead > self.MISS_AFTER_S:
            self.misses += 1
            self.max_lag_s = max(self.max_lag_s, -ahead)
