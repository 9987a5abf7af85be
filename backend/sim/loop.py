"""The one closed loop, and the two seams it drives: a :class:`Plant` and a :class:`LoopTask`.

Every control period, whatever the device (docs/architecture.md, "One tick"):

    measure -> stop flags -> safety check -> task command -> safety limit -> apply -> advance
    -> observe -> sink -> conclude -> pace -> tick report -> hold -> stop?

- A :class:`Plant` is a device: simulated (``backend.sim.plant``), a test's linear plant, or a
  hardware driver. It measures, applies a command already limited by the envelope, advances by one
  control period, and gives the gravity torque of its joints.
- A :class:`LoopTask` is what is being done with the device and by which controller (seed 1's
  trials on the exoskeleton, seed 2's laps on the end effector): it computes the command from a
  measurement, records its samples, cues the virtual patient, and says when a trial ends and when
  the protocol is done - the way a dm_control ``Task`` plugs into its ``Environment``.
- The :class:`~backend.safety.SafetyEnvelope` stands between the two and is the task's only way
  to the plant: no command reaches ``apply`` unlimited, whatever the task computes (NaN included).

The caller takes part through :class:`LoopHooks` (pacing, a stop / e-stop flag, a sample sink,
events and trial results as they happen). This module is compiled with the rest of the loop
(``make native``): plain floats and tuples, native classes, nothing that blocks.
"""

from __future__ import annotations

import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Final

import numpy as np
from mypy_extensions import mypyc_attr
from numpy.typing import NDArray

from backend.safety import SafetyEnvelope, SafetyStop
from backend.sim.events import Event
from backend.sim.messages import SettingApplied
from backend.sim.results import TrialRecord
from backend.vocabulary.declare import ParamSet


class StopFlag:
    """Set from another thread to stop the loop, read every tick: ``"stop"``, ``"estop"``, or
    ``"protective"`` (a protective stop asked for by the caller, e.g. its writer fell behind)."""

    __slots__ = ("kind", "reason", "who")

    def __init__(self) -> None:
        self.kind: str | None = None
        self.who = "operator"
        self.reason = ""

    def stop(self) -> None:
        if self.kind != "estop":
            self.kind = "stop"

    def estop(self, who: str = "operator") -> None:
        self.kind = "estop"
        self.who = who

    def protective(self, reason: str) -> None:
        if self.kind is None:
            self.kind = "protective"
            self.reason = reason

    def clear_protective(self) -> None:
        """Forget a protective request once the operator has resumed (stop and e-stop stay)."""
        if self.kind == "protective":
            self.kind = None
            self.reason = ""


class SettingChange:
    """A setting the therapist asked to change for the trials to come (``change_id``: the
    request as the service stored it)."""

    __slots__ = ("change_id", "name", "value")

    def __init__(self, change_id: int, name: str, value: float) -> None:
        self.change_id = change_id
        self.name = name
        self.value = value


class SettingsBox:
    """The setting changes asked for while the loop runs (from another thread), in order; the
    loop takes them between trials, never during one."""

    __slots__ = ("_asked",)

    def __init__(self) -> None:
        self._asked: deque[SettingChange] = deque()

    def ask(self, change: SettingChange) -> None:
        self._asked.append(change)

    @property
    def waiting(self) -> bool:
        return len(self._asked) > 0

    def take(self) -> SettingChange | None:
        try:
            return self._asked.popleft()
        except IndexError:
            return None


#: changes a setting for the trials to come; returns its value before (ValueError: refused)
ApplySetting = Callable[[str, float], float]

#: receives a trial's (or lap's) new samples, by trial or lap number; False if it cannot keep up
Sink = Callable[[int, dict[str, NDArray[np.float64]]], bool]


@dataclass
class LoopHooks:
    """How the caller takes part in the loop; every hook is optional.

    - ``pace(t)``: called every control period with the simulated time (s); may sleep to follow
      the wall clock. ``None``: as fast as possible.
    - ``stop``: a :class:`StopFlag`, checked every period.
    - ``sink(trial_index, block)``: receives about every ``sink_period_s`` the new samples of the
      trial in progress as numpy arrays; returning False (e.g. a full queue) is a protective stop.
    - ``on_event(event)``, ``on_trial(record)``: as they happen.
    - ``on_progress(done, total)``: trials or laps finished.
    - ``on_protective_stop(reason)``: after a protective stop the device holds (zero assistance,
      simulated time stands still) and the loop calls this from its own thread; it may block
      until the operator decides and returns True to go on (the stop is cleared) or False to end.
      Without it a protective stop ends the protocol. An emergency stop always ends it.
    - ``tick_budget_s``: a control tick (measure to hold) that takes longer is a protective stop
      (``None``: not timed).
    - ``settings``: the therapist's setting changes (a :class:`SettingsBox`), taken between
      trials; ``on_setting(applied)`` hears each as it is taken (or refused).
    - ``keep_signals``: False hands on and keeps each finished trial without its whole signals
      (a session's player: the sink had every sample already, so a worker neither holds a
      copy of each trial for the session's life nor sends it again).
    """

    pace: Callable[[float], None] | None = None
    stop: StopFlag | None = None
    sink: Sink | None = None
    sink_period_s: float = 0.1
    on_event: Callable[[Event], None] | None = None
    on_trial: Callable[[TrialRecord], None] | None = None
    on_progress: Callable[[int, int], None] | None = None
    on_protective_stop: Callable[[str], bool] | None = None
    tick_budget_s: float | None = None
    settings: SettingsBox | None = None
    on_setting: Callable[[SettingApplied], None] | None = None
    keep_signals: bool = True


class Measurement:
    """One reading of a device's sensors: time and the sample's stamp (s), and per channel its
    position, velocity and effort, in the device's units (the exoskeleton: rad, rad/s, N·m per
    joint; the end effector: m, m/s, N per axis of the base frame). Read-only.

    (A plain class, not a dataclass or NamedTuple: the loop makes one a tick, and compiled, a plain
    class is built ~10x faster than either.)
    """

    __slots__ = ("effort", "position", "stamp", "t", "velocity")
    t: Final[float]
    stamp: Final[float]
    position: Final[tuple[float, ...]]
    velocity: Final[tuple[float, ...]]
    effort: Final[tuple[float, ...]]

    def __init__(
        self,
        t: float,
        stamp: float,
        position: tuple[float, ...],
        velocity: tuple[float, ...],
        effort: tuple[float, ...],
    ) -> None:
        self.t = t
        self.stamp = stamp
        self.position = position
        self.velocity = velocity
        self.effort = effort


@mypyc_attr(allow_interpreted_subclasses=True)
class Plant:
    """A device as the loop sees it (simulated, a test's, or a hardware driver).

    ``measure`` reads every sensor once; ``apply`` takes a command the safety envelope has limited
    (the device's units, one value per channel); ``advance(dt)`` lets ``dt`` seconds pass (a
    simulator steps its physics; a driver waits for its next cycle); ``gravity_torque`` is the
    load of the arm on each joint now (a controller's feed-forward). ``t`` is the device's clock.
    """

    @property
    def t(self) -> float:
        raise NotImplementedError

    def measure(self) -> Measurement:
        raise NotImplementedError

    def apply(self, command: tuple[float, ...]) -> None:
        raise NotImplementedError

    def advance(self, dt: float) -> None:
        raise NotImplementedError

    def gravity_torque(self) -> tuple[float, ...]:
        raise NotImplementedError


#: rows of one block of :class:`SampleRows` (~1 s of an exoskeleton's samples at 1 kHz)
BLOCK_ROWS = 1024


class SampleRows:
    """A trial's (or lap's) samples: one interleaved row a tick, a column per name, and how many
    the sink has had.

    The rows go into blocks of :data:`BLOCK_ROWS` rows, each made once (zero-filled, so its
    pages are touched when it is made, not tick by tick) and kept from one trial to the next:
    a trial writes over the one before and adds a block only past the longest trial so far.
    A session's memory is its longest trial's, reached once, and a tick never copies a
    growing buffer (one array grown by ``extend`` was copied whole when it outgrew its place:
    4 MB, a tick's worth of time, and the old and the new copy both resident until a trim)."""

    __slots__ = ("_at", "_block", "_blocks", "_k", "_n", "_sent", "block_len", "names", "width")

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.width = len(names)
        self.block_len = BLOCK_ROWS * self.width
        self._blocks: list[array[float]] = []
        self._block: array[float] = array("d")  # the block being written
        self._k = -1  # its index in _blocks
        self._at = self.block_len  # where the next row goes in it (full: take the next block)
        self._n = 0  # rows of this trial
        self._sent = 0

    def reset(self) -> None:
        self._n = 0
        self._sent = 0
        self._k = -1
        self._at = self.block_len

    def add(self, row: tuple[float, ...]) -> None:
        at = self._at
        if at == self.block_len:
            self._next_block()
            at = 0
        block = self._block
        for k in range(self.width):
            block[at + k] = row[k]
        self._at = at + self.width
        self._n += 1

    def _next_block(self) -> None:
        k = self._k + 1
        if k == len(self._blocks):
            self._blocks.append(array("d", bytes(8 * self.block_len)))
        self._block = self._blocks[k]
        self._k = k

    @property
    def unsent(self) -> int:
        """Rows the sink has not had yet."""
        return self._n - self._sent

    def columns(self, start: int = 0) -> dict[str, NDArray[np.float64]]:
        """The signals from row ``start`` on, a contiguous copy per name."""
        w, n = self.width, self._n
        parts = []
        first, last = start // BLOCK_ROWS, (n - 1) // BLOCK_ROWS if n > start else -1
        for b in range(first, last + 1):
            lo = start - b * BLOCK_ROWS if b == first else 0
            hi = n - b * BLOCK_ROWS if b == last else BLOCK_ROWS
            block = np.frombuffer(self._blocks[b], dtype=np.float64).reshape(-1, w)
            parts.append(block[lo:hi])
        if not parts:  # no row from ``start`` on
            parts.append(np.empty((0, w)))
        table = parts[0] if len(parts) == 1 else np.concatenate(parts)
        return {name: table[:, k].copy() for k, name in enumerate(self.names)}

    def send(self, sink: Sink | None, key: int) -> bool:
        """Give the sink the rows it has not had (under ``key``); False if it refused them."""
        if sink is None or self.unsent == 0:
            return True
        block = self.columns(self._sent)
        self._sent = self._n
        return bool(sink(key, block))


@mypyc_attr(allow_interpreted_subclasses=True)
class LoopTask:
    """What is done with the device, tick by tick (subclassed per task; see the module docstring).

    The loop calls, every control period: :meth:`command` (or :meth:`idle` when the envelope has
    stopped the device), then after the plant advanced :meth:`observe` (record the tick's row in
    ``samples`` under trial ``key``; 0 records nothing) and :meth:`conclude` (end a trial with
    :meth:`finish_trial`; set ``done`` at the end of the protocol). ``period`` is the control
    period (s), ``zero`` the command of no assistance, ``time_bound_s`` the simulated time after
    which the loop ends the protocol whatever happens.
    """

    def __init__(
        self,
        signals: tuple[str, ...],
        period: float,
        zero: tuple[float, ...],
        trials: int,
        time_bound_s: float,
    ) -> None:
        self.samples = SampleRows(signals)
        self.period = period
        self.zero = zero
        self.trials = trials
        self.time_bound_s = time_bound_s
        self.key = 0
        self.done = False
        self.records: list[TrialRecord] = []
        self.hooks = LoopHooks()

    def begin(self, hooks: LoopHooks) -> None:
        """Called once before the first tick."""
        self.hooks = hooks

    def command(self, t: float, meas: Measurement) -> tuple[float, ...]:
        """The controller's command for this tick (the envelope limits it); a ``ValueError`` is
        a protective stop."""
        raise NotImplementedError

    def idle(self) -> None:
        """This tick the device is stopped: no command was asked for."""

    def observe(self, t: float, meas: Measurement, cmd: tuple[float, ...]) -> None:
        """After the plant advanced with ``cmd`` (what was applied): record, follow events."""
        raise NotImplementedError

    def conclude(self, t: float) -> None:
        """End a trial when it is over; set ``done`` when the protocol is."""
        raise NotImplementedError

    def between_trials(self) -> bool:
        """No trial (or lap) is under way now: a setting may change for the ones to come."""
        return False

    def adjust(self, params: ParamSet) -> None:
        """Take these parameters for the trials to come (a setting changed between trials);
        ``ValueError``: this task takes no change."""
        raise ValueError("this task's settings cannot change during a session")

    def finish_trial(self, rec: TrialRecord) -> None:
        """Hand a finished trial on: its last samples first, then the record itself."""
        hooks = self.hooks
        self.samples.send(hooks.sink, self.key)
        if not hooks.keep_signals:
            rec = replace(rec, signals={})
        self.records.append(rec)
        if hooks.on_trial is not None:
            hooks.on_trial(rec)
        if hooks.on_progress is not None:
            hooks.on_progress(len(self.records), self.trials)

    def emit(self, ev: Event) -> None:
        if self.hooks.on_event is not None:
            self.hooks.on_event(ev)


class LoopOutcome:
    """How the loop ended: ``completed`` | ``stopped`` | ``e_stopped`` | ``protective_stop``."""

    __slots__ = ("reason", "sim_time_s", "status")

    def __init__(self, status: str, reason: str | None, sim_time_s: float) -> None:
        self.status = status
        self.reason = reason
        self.sim_time_s = sim_time_s


def run(
    plant: Plant,
    task: LoopTask,
    envelope: SafetyEnvelope,
    hooks: LoopHooks,
    apply_setting: ApplySetting | None = None,
) -> LoopOutcome:
    """Play ``task`` on ``plant`` through ``envelope`` until it is done or stopped; the
    therapist's setting changes (``hooks.settings``) go through ``apply_setting`` between
    trials."""
    flag = hooks.stop
    box = hooks.settings
    pace = hooks.pace
    sink = hooks.sink
    dt = task.period
    sink_every = max(1, round(hooks.sink_period_s / dt))
    tick_budget = hooks.tick_budget_s
    task.begin(hooks)
    rows = task.samples
    max_t = task.time_bound_s
    zero = task.zero
    stop: SafetyStop | None = None
    while True:
        tick_start = time.perf_counter() if tick_budget else 0.0
        meas = plant.measure()
        t = meas.t
        if flag is not None and flag.kind is not None:
            if flag.kind == "estop":
                stop = envelope.emergency_stop(t, flag.who)
            elif flag.kind == "protective":
                stop = envelope.protective_stop(t, flag.reason)
        stop = envelope.check(t, meas.stamp, meas.position, meas.velocity, meas.effort) or stop
        if box is not None and box.waiting and task.between_trials():
            _take_settings(box, task, apply_setting, hooks, t)
        ref = zero
        if stop is None:
            try:
                ref = task.command(t, meas)
            except ValueError as exc:  # a controller refusing its input is a protective stop
                stop = envelope.protective_stop(t, f"controller: {exc}")
                ref = zero
                task.idle()
        else:
            task.idle()
        cmd = envelope.limit(t, ref, meas.position)
        plant.apply(cmd)
        plant.advance(dt)
        task.observe(t, meas, cmd)
        key = task.key
        if sink is not None and key and rows.unsent >= sink_every and not rows.send(sink, key):
            stop = envelope.protective_stop(t, "the sample writer fell behind (queue full)")
        task.conclude(t)
        if pace is not None:
            pace(t)
        if tick_budget:
            stop = envelope.report_tick(t, time.perf_counter() - tick_start) or stop
        stop = _hold(stop, envelope, flag, hooks, t)
        if task.done or stop is not None:
            break
        if flag is not None and flag.kind == "stop":
            break
        if t > max_t:
            stop = envelope.protective_stop(t, "the protocol ran past its time limit")
            break
    if task.key:
        rows.send(sink, task.key)  # a trial stopped part-way: what it recorded so far
    status, reason = _stop_status(stop, flag)
    return LoopOutcome(status, reason, plant.t)


def _take_settings(
    box: SettingsBox,
    task: LoopTask,
    apply_setting: ApplySetting | None,
    hooks: LoopHooks,
    t: float,
) -> None:
    """Take the changes asked for, in order, for the trials to come; each is told back."""
    first = len(task.records) + 1
    change = box.take()
    while change is not None:
        old: float | None = None
        refused: str | None = None
        if apply_setting is None:
            refused = "this device's settings cannot change during a session"
        else:
            try:
                old = apply_setting(change.name, change.value)
            except ValueError as exc:
                refused = str(exc)
        if hooks.on_setting is not None:
            hooks.on_setting(
                SettingApplied(change.change_id, change.name, old, change.value, first, t, refused)
            )
        change = box.take()


def _hold(
    stop: SafetyStop | None,
    env: SafetyEnvelope,
    flag: StopFlag | None,
    hooks: LoopHooks,
    t: float,
) -> SafetyStop | None:
    """A protective stop holds the device while the caller decides (``on_protective_stop``):
    resuming clears it, anything else keeps it and ends the loop. An emergency stop asked for
    during the hold is latched over the protective one."""
    if stop is None or stop.emergency or hooks.on_protective_stop is None:
        return stop
    go_on = hooks.on_protective_stop(f"{stop.kind.value}: {stop.message}")
    if flag is not None and flag.kind == "estop":
        return env.emergency_stop(t, flag.who)
    if not go_on or (flag is not None and flag.kind == "stop"):
        return stop
    env.reset()
    if flag is not None:
        flag.clear_protective()
    return None


def _stop_status(stop: SafetyStop | None, flag: StopFlag | None) -> tuple[str, str | None]:
    if stop is not None:
        if stop.emergency:
            return "e_stopped", stop.message
        return "protective_stop", f"{stop.kind.value}: {stop.message}"
    if flag is not None and flag.kind == "stop":
        return "stopped", "stopped by operator"
    return "completed", None
