"""A running session, whatever runs its loop (:class:`SessionRun`): its live status
(:class:`LiveStatus`, brought up to date by :func:`follow` with each of the loop's messages), its
writer and its commands; the errors a command can meet; the statuses a session runs in and ends
in. The thread run (:mod:`backend.runtime.thread_run`) and the process run
(:mod:`backend.runtime.process_run`) are its two kinds; :mod:`backend.runtime.manager` starts,
commands and ends them."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, Literal

from backend.devices.registry import DeviceSpec, device
from backend.runtime import worker as worker_module
from backend.runtime.channel import (
    SessionConfig,
)
from backend.runtime.live import SessionRecording
from backend.runtime.writer import SessionWriter
from backend.sim.events import Event
from backend.sim.messages import (
    Chunk,
    End,
    Message,
    StatusChange,
    TrialDone,
)
from backend.viz.recording import STATE_NAMES
from backend.vocabulary.declare import result_values
from backend.vocabulary.kinds import SessionStatus

ACTIVE = tuple(s.value for s in SessionStatus if s.active)
TERMINAL = tuple(s.value for s in SessionStatus if s.terminal)
QUEUE_SIZE = 256  # ~25 s of 100 ms chunks: far more than a healthy writer ever lags
WRITER_WAIT_S = worker_module.WRITER_WAIT_S  # as fast as possible: how long the loop may wait
#: process runtime: how long the writer's transaction gathers the worker's messages
GROUP_S = 0.2
Runtime = Literal["process", "thread"]
RUNTIMES: tuple[Runtime, ...] = ("process", "thread")


class SessionStateError(ValueError):
    """The session is not in a state that allows the action."""


class RunsElsewhereError(SessionStateError):
    """The session runs on another service instance (and no relay can reach it)."""


class SessionNotFoundError(LookupError):
    """No session with that id."""


class ManagerBusyError(RuntimeError):
    """The manager could not take the request now (another start holds it): try again."""


@dataclass
class LiveStatus:
    """What the live view shows: status, automaton state, trial, latest torque, FA.

    Written by the loop's hooks (plain attribute writes), read by the service's threads."""

    status: str = "running"
    state: str = "Q0"
    state_since_s: float = 0.0
    t_s: float = 0.0
    trial: int = 0
    trials: int = 0
    assist: bool = False
    latest_torque_nm: float = 0.0
    latest_force_n: float | None = None
    tau_aan_nm: float | None = None
    #: the current phase's assistance onset, s after the phase's entry (None: none to wait for)
    assist_after_s: float | None = None
    last_fa: float | None = None
    last_trial: dict[str, Any] | None = None
    queue_depth: int = 0
    reason: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def assistance(self) -> str:
        """What the device gives now: ``off`` (paused, ended, or no assistance engaged), ``on``, or
        ``resisting`` (the trial's tau_AAN is negative, k > 1: the torque opposes the movement)."""
        if self.status != "running" or not self.assist:
            return "off"
        if self.latest_force_n is None and self.tau_aan_nm is not None and self.tau_aan_nm < 0.0:
            return "resisting"
        return "on"

    def assist_starts_in_s(self) -> float | None:
        """While a phase waits for its assistance onset: the seconds left (the phase's time
        limit, seed 1 Table 5); else None (already assisting, immediate, no assistance)."""
        after = self.assist_after_s
        if after is None or after <= 0.0 or self.assist or self.status not in ("running", "paused"):
            return None
        return max(0.0, after - max(0.0, self.t_s - self.state_since_s))

    def snapshot(self) -> dict[str, Any]:
        mode = self.assistance()
        return {
            "status": self.status,
            "state": self.state,
            "state_name": STATE_NAMES.get(int(self.state[1:]) if self.state[1:].isdigit() else -1),
            "time_in_state_s": max(0.0, self.t_s - self.state_since_s),
            "t_s": self.t_s,
            "trial": self.trial,
            "trials": self.trials,
            "assist": mode != "off",
            "assistance": mode,
            "latest_torque_nm": self.latest_torque_nm,
            "latest_force_n": self.latest_force_n,
            "tau_aan_nm": self.tau_aan_nm,
            "assist_starts_in_s": self.assist_starts_in_s(),
            "last_fa": self.last_fa,
            "last_trial": self.last_trial,
            "queue_depth": self.queue_depth,
            "reason": self.reason,
        }


def follow(live: LiveStatus, spec: DeviceSpec, msg: Message) -> None:
    """Bring the live status up to date with one of the loop's messages (either runtime)."""
    match msg:
        case Chunk(trial=index, block=block):
            live.trial = index
            if len(block["t"]):
                live.t_s = float(block["t"][-1])
                reading = spec.live_reading(block)
                if reading.torque_nm is not None:
                    live.latest_torque_nm = reading.torque_nm
                if reading.force_n is not None:
                    live.latest_force_n = reading.force_n
                live.assist = reading.engaged
        case Event():
            live.t_s = msg.t
            live.trial = msg.trial
            if msg.tau_aan_nm is not None:
                live.tau_aan_nm = msg.tau_aan_nm
            if msg.to_state != msg.from_state or msg.to_state != live.state:
                # a new state: its own time and its own onset (or none)
                live.state = msg.to_state
                live.state_since_s = msg.t
                live.assist_after_s = msg.assist_after_s
            else:
                # within the state (seed 1 Table 5's intra-state jump): the phase's onset has
                # come, the state's time goes on (a countdown must not start again here)
                live.assist_after_s = None
        case TrialDone(record=rec):
            values = result_values(rec.result)
            fa = values.get("fa")
            live.last_fa = float(fa) if isinstance(fa, float) else None
            live.last_trial = values
        case StatusChange(status=status, reason=reason) | End(status=status, reason=reason):
            live.status, live.reason = status, reason


class SessionRun:
    """One running session, whatever runs its loop: its live status, its writer, its commands.

    ``alive`` until its end is stored; ``misses`` / ``windows`` / ``max_lag_s`` are its pacing
    figures; ``estop_zeroed_at`` the ``time.monotonic()`` at which an e-stop's zero-assistance
    tick ran (``None`` before)."""

    runtime: Runtime

    def __init__(self, session_id: int, config: SessionConfig, unit: int) -> None:
        self.session_id = session_id
        self.config = config
        self.unit = unit
        self.spec = device(config.device)
        self.live = LiveStatus(trials=config.trials)
        self.writer: SessionWriter
        self.starting = True  # until start() has returned: counts as alive

    @property
    def ended(self) -> threading.Event:
        return self.writer.ended

    @property
    def recording(self) -> SessionRecording | None:
        return self.writer.recording

    @property
    def queue_depth(self) -> int:
        return self.writer.queue.qsize()

    @property
    def pid(self) -> int | None:
        """The device worker's process id (None: the loop is a thread of the service)."""
        return None

    def _running(self) -> bool:
        raise NotImplementedError

    @property
    def alive(self) -> bool:
        """Until its end is stored (a loop that has finished counts until then)."""
        if self.ended.is_set():
            return False
        if self.starting:
            return True
        if self.live.status in TERMINAL:  # the loop has finished: its end is being stored
            self.ended.wait(5.0)
            return not self.ended.is_set()
        return self._running() or self.writer.is_alive()

    def start(self) -> None:
        raise NotImplementedError

    def join(self, timeout: float | None = None) -> None:
        raise NotImplementedError

    #: the longest time between two heartbeats to the device worker (None: no worker)
    heartbeat_gap_s: float | None = None

    # pacing figures (each run reads them where its loop keeps them)
    @property
    def misses(self) -> int:
        """Pacing windows the loop missed."""
        raise NotImplementedError

    @property
    def windows(self) -> int:
        """Pacing windows the loop ran."""
        raise NotImplementedError

    @property
    def max_lag_s(self) -> float:
        """The loop's largest lag behind its pacing (s)."""
        raise NotImplementedError

    @property
    def estop_zeroed_at(self) -> float | None:
        """The ``time.monotonic()`` of the e-stop's zero-assistance tick (None before)."""
        raise NotImplementedError

    @property
    def paused(self) -> bool:
        raise NotImplementedError

    def pause(self) -> None:
        raise NotImplementedError

    def resume(self) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def estop(self, who: str) -> None:
        """Zero assistance at the next control tick, ahead of anything queued."""
        raise NotImplementedError

    def protective(self, reason: str) -> None:
        """Ask the loop for a protective stop (it holds until the operator resumes or ends)."""
        raise NotImplementedError

    def change_setting(self, change_id: int, name: str, value: float) -> None:
        """Hand the loop a setting change for the trials to come (taken between trials)."""
        raise NotImplementedError
