"""What the closed loop hands to whoever runs it, as typed messages (no tuples, no string tags).

The loop's hooks receive :class:`Chunk` (new samples), :class:`~backend.sim.events.Event` (an
automaton transition), a :class:`~backend.sim.results.TrialRecord` (a finished trial) and
:class:`SettingApplied` (a therapist's change taken between trials); the session runtime puts
them, with :class:`TrialDone`, :class:`StatusChange` and :class:`End`, on its writer's queue and
the writer dispatches them with ``match``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.sim.events import Event
from backend.sim.results import TrialRecord


@dataclass(frozen=True, slots=True)
class Chunk:
    """About ``sink_period_s`` of new full-rate samples of trial (or lap) ``trial``: one float64
    column per signal of the device (its ``SignalSpec`` names); ``data``, once encoded, their
    stored form (``backend.sim.signal_codec``)."""

    trial: int
    block: dict[str, NDArray[np.float64]]
    data: bytes | None = None


@dataclass(frozen=True, slots=True)
class TrialDone:
    """A finished trial or lap, with its device's result."""

    record: TrialRecord


@dataclass(frozen=True, slots=True)
class StatusChange:
    """The session's status changed while it runs (a protective stop holds it: ``paused``)."""

    status: str
    reason: str | None


@dataclass(frozen=True, slots=True)
class End:
    """The loop has ended: the session's final status and why."""

    status: str
    reason: str | None


@dataclass(frozen=True, slots=True)
class SettingApplied:
    """A setting the therapist changed during the session, as the loop took it between trials:
    the change asked for (``change_id``), its value before and after, the first trial it holds
    for, and the simulated time (s). ``refused``: why the loop did not take it (nothing changed)."""

    change_id: int
    name: str
    old: float | None
    new: float
    from_trial: int
    t: float
    refused: str | None = None


Message = Chunk | Event | TrialDone | SettingApplied | StatusChange | End
