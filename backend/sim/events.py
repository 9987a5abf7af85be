"""A transition of the task's automaton, as the loop reports it and a trial's record keeps it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Event:
    """A transition of the task's automaton (seed 1, Table 5): time (s), states and the guard."""

    t: float
    trial: int
    from_state: str
    to_state: str
    eps: str
    tau_aan_nm: float | None = None  # set on the event that starts a trial
    #: on entering a phase: when assistance engages, s after the entry (None: it will not)
    assist_after_s: float | None = None
