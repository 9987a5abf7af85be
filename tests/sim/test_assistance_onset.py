"""When assistance starts (issue 16, point 5): each phase's entry says when its assistance will
engage (seed 1 Table 5: after beta without the movement, or from the phase's start), the live
status counts it down, and the session form's presets carry the paper's onset by severity."""

from __future__ import annotations

import math

import pytest

from backend.controller.automaton import TASKS
from backend.devices.play import run_protocol
from backend.devices.registry import device_of_task
from backend.runtime.manager import LiveStatus, follow
from backend.sim.events import Event
from backend.sim.loop import LoopHooks
from backend.sim.params import ExoParams


def _phase_entries(onset: str, patient: str = "P12") -> list[Event]:
    events: list[Event] = []
    run_protocol(
        "table_to_mouth",
        patient,
        "fasf_aan",
        trials=2,
        hooks=LoopHooks(on_event=events.append),
        onset=onset,
    )
    return [e for e in events if e.to_state not in ("Q0", "Q6") and e.to_state != e.from_state]


def test_each_phase_says_when_its_assistance_starts() -> None:
    betas = [p.beta for p in TASKS["table_to_mouth"]]
    late = _phase_entries("after_timeout")
    first = [e for e in late if e.trial == 1]
    second = [e for e in late if e.trial == 2]
    assert first and second
    # trial 1 of FASF-AAN is the unassisted evaluation: no assistance to wait for
    assert all(e.assist_after_s is None for e in first)
    # then after each phase's own time limit
    assert [e.assist_after_s for e in second] == betas[: len(second)]
    # immediate onset: from the phase's start
    now = _phase_entries("immediate")
    assert all(e.assist_after_s == 0.0 for e in now if e.trial == 2)


def test_the_live_status_counts_down_to_the_onset_and_stops_counting_when_assisting() -> None:
    spec = device_of_task("table_to_mouth")
    live = LiveStatus()
    follow(live, spec, Event(100.0, 2, "Q0", "Q4", "eps9", 2.1, 60.0))
    assert live.snapshot()["assist_starts_in_s"] == pytest.approx(60.0)
    live.t_s = 137.5
    assert live.snapshot()["assist_starts_in_s"] == pytest.approx(22.5)
    live.t_s = 170.0  # past the limit, before the jump is seen: 0, never negative
    assert live.snapshot()["assist_starts_in_s"] == 0.0
    # the onset (Table 5's jump within the state), before a block has shown the assistance:
    # the count does not start again, and the state keeps its time
    follow(live, spec, Event(170.0, 2, "Q4", "Q4", "eps10"))
    assert live.snapshot()["assist_starts_in_s"] is None
    assert live.snapshot()["time_in_state_s"] == pytest.approx(70.0)
    live.assist = True  # assisting now: nothing to count
    assert live.snapshot()["assist_starts_in_s"] is None
    live.assist = False
    follow(live, spec, Event(171.0, 2, "Q4", "Q0", "eps12"))  # the rest: no onset
    assert live.snapshot()["assist_starts_in_s"] is None
    follow(live, spec, Event(180.0, 3, "Q0", "Q4", "eps9", 2.0, 0.0))  # immediate
    assert live.snapshot()["assist_starts_in_s"] is None
    live.status = "completed"
    assert live.snapshot()["assist_starts_in_s"] is None


def test_the_presets_are_the_papers_onset_by_severity() -> None:
    presets = {p.severity: dict(p.values) for p in ExoParams.presets("table_to_mouth")}
    assert presets == {
        "severe": {"tau0": 3.5, "k": 1.0, "onset": "after_timeout"},
        "moderate": {"tau0": 3.5, "k": 1.0, "onset": "auto"},
        "mild": {"tau0": 3.5, "k": 1.0, "onset": "immediate"},
    }
    # each preset is a valid protocol, as the API checks it
    for p in ExoParams.presets("pick_and_place"):
        ExoParams.parse("pick_and_place", dict(p.values))
    assert math.isclose(3.5, ExoParams().tau0)
