"""What the service and a device worker say to each other over their local channel.

One ``multiprocessing`` pipe per session, typed messages both ways (no tuples, no string tags):

- service -> worker: :class:`Heartbeat` (>= 10 Hz; it also says how many of the worker's
  messages the service has stored), :class:`Pause`, :class:`Resume`, :class:`Stop`,
  :class:`ProtectiveStop`, :class:`ChangeSetting`. The e-stop does not travel here: it is a
  word of shared memory the loop reads every tick (``backend.runtime.pacing.SharedEstop``), so
  no queued message is ahead of it.
- worker -> service: :class:`Delivery` (one of the loop's messages, ``backend.sim.messages``,
  numbered from 1) and :class:`WorkerBeat` (every 50 ms: pacing and e-stop figures).

Nothing here touches the database; the worker imports this module, never ``backend.models``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from backend.sim.messages import Message

#: the worker expects a heartbeat at least this often (s): the service sends one every 50 ms
HEARTBEAT_PERIOD_S = 0.05
#: the worker holds the arm (a protective stop) when it has heard nothing from the service for
#: this long; it gives the session up (spools and exits) only after ``WorkerArgs.hold_s`` more
HEARTBEAT_TIMEOUT_S = 0.25
#: how long a worker holds the arm for a silent service before it gives the session up
WORKER_HOLD_S = 30.0
#: the service ends a worker it has heard nothing from for this long (hung, e.g. SIGSTOP)
WORKER_SILENCE_S = 0.4
#: a silent peer whose threads are runnable (working, or waiting for a CPU the machine gave to
#: others) is not hung: each watchdog allows it this long in all before it acts
#: (``backend.runtime.procstate``). A stopped or sleeping silent peer gets no grace.
SERVICE_BUSY_GRACE_S = 1.0
WORKER_BUSY_GRACE_S = 2.0
#: a new worker's first word may take this long: the process is forked, re-imports the
#: service's main module (``multiprocessing``'s spawn preparation) and starts its threads, and
#: no assistance is given before its loop runs. The silence watchdog starts at its first word.
WORKER_START_TIMEOUT_S = 15.0
#: the scheduling priority (nice) asked for the device workers and the supervisors' threads,
#: ahead of a browser or a report on the same machine; refused without CAP_SYS_NICE, then
#: they run at the service's own priority (docs/operations.md)
LOOP_NICE = -10


def raise_priority(what: str) -> bool:
    """Lower the calling thread's nice value to LOOP_NICE (Linux: per thread); True if granted."""
    import logging
    import os
    import threading

    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), LOOP_NICE)
        return True
    except (PermissionError, OSError, AttributeError):
        logging.getLogger(__name__).info("%s runs at normal priority (no CAP_SYS_NICE)", what)
        return False


@dataclass(frozen=True)
class SessionConfig:
    """What a session runs with, read once from its row when it starts."""

    task: str
    controller: str
    trials: int
    seed: int
    speed: str
    device: str
    params: dict[str, Any]  # the stored JSON; the device's ParamSet checks it again on play
    sim_profile: str  # the virtual patient's cohort id
    controller_version: str
    params_hash: str
    sim_model_version: str


@dataclass(frozen=True)
class WorkerArgs:
    """Everything a device worker is started with."""

    session_id: int
    unit: int  # which unit of the device kind (1..SIM_DEVICE_UNITS)
    config: SessionConfig
    window: int  # messages the worker may have out that the service has not stored yet
    spool_dir: str  # DATA_DIR/spool: where an orphaned worker writes what was not stored
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S
    service_pid: int = 0  # whose threads the watchdog looks at when silent (0: silence alone)
    hold_s: float = WORKER_HOLD_S  # a silent service: the arm held this long, then given up


# -- service -> worker ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The service is alive, and has stored the worker's messages up to number ``stored``."""

    stored: int


@dataclass(frozen=True, slots=True)
class Pause:
    """Hold the loop (simulated time stands still)."""


@dataclass(frozen=True, slots=True)
class Resume:
    """Go on after a pause or a protective stop."""


@dataclass(frozen=True, slots=True)
class Stop:
    """End the session at the next tick; its data so far is kept."""


@dataclass(frozen=True, slots=True)
class ProtectiveStop:
    """The service asks for a protective stop (e.g. its database failed)."""

    reason: str


@dataclass(frozen=True, slots=True)
class ChangeSetting:
    """The therapist changed a setting for the trials to come (``change_id``: the stored
    request); the loop takes it between trials and says so with a ``SettingApplied``."""

    change_id: int
    name: str
    value: float


Command = Heartbeat | Pause | Resume | Stop | ProtectiveStop | ChangeSetting


# -- worker -> service ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Delivery:
    """One message of the loop, numbered in the order it was made (from 1)."""

    seq: int
    message: Message


@dataclass(frozen=True, slots=True)
class WorkerBeat:
    """The worker is alive: its pacing figures and, after an e-stop, when it zeroed assistance
    (``time.monotonic()``: one clock for every process of the machine)."""

    misses: int
    windows: int
    max_lag_s: float
    paused: bool
    estop_zeroed_at: float | None


Report = Delivery | WorkerBeat
