"""Transition tables of the trial automaton (seed 1, Fig. 5, Tables 5-6)."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from backend.controller.automaton import AutomatonOutput, AutomatonParams, TaskAutomaton

DT = 0.01  # s; the automaton is time-driven, a coarse step keeps these tests quick
ROM = math.radians(60.0)


def run(
    auto: TaskAutomaton,
    velocity: Callable[[AutomatonOutput | None], float],
    seconds: float,
    *,
    t0: float = 0.0,
    q0: float = 0.0,
) -> list[AutomatonOutput]:
    """Drive the automaton with a joint whose speed (rad/s) depends on the last output."""
    outs: list[AutomatonOutput] = []
    q = q0
    last: AutomatonOutput | None = None
    for k in range(round(seconds / DT)):
        last = auto.update(t0 + k * DT, q)
        outs.append(last)
        if last.done:
            break
        q += velocity(last) * DT
    return outs


def mover(
    speed: float, *, only_when_assisted: bool = False
) -> Callable[[AutomatonOutput | None], float]:
    def v(out: AutomatonOutput | None) -> float:
        if out is None or out.phase is None:
            return 0.0
        if only_when_assisted and not out.assist:
            return 0.0
        return out.phase.direction * speed

    return v


def path(auto: TaskAutomaton) -> list[tuple[str, str, str]]:
    return [(e.from_state, e.to_state, e.eps) for e in auto.events]


def test_pick_and_place_completion_in_time() -> None:
    auto = TaskAutomaton("pick_and_place", AutomatonParams(range_of_motion=ROM, ntrials=1))
    outs = run(auto, mover(ROM / 4.0), 60.0)  # half range in 2 s, full in 4 s: 10 s a trial
    assert path(auto) == [
        ("Q0", "Q1", "eps1"),
        ("Q1", "Q2", "eps3"),
        ("Q2", "Q3", "eps5"),
        ("Q3", "Q0", "eps8"),
        ("Q0", "Q6", "eps9"),
    ]
    trial = auto.trials[0]
    assert trial.completed
    assert trial.time == pytest.approx(10.0, abs=3 * DT)
    assert [p.state for p in trial.phases] == ["Q1", "Q2", "Q3"]
    assert [p.duration for p in trial.phases] == pytest.approx([2.0, 4.0, 4.0], abs=2 * DT)
    assert all(p.assist_from is None for p in trial.phases)
    assert outs[-1].done
    assert not any(o.assist for o in outs)


def test_table_to_mouth_completion_in_time() -> None:
    auto = TaskAutomaton("table_to_mouth", AutomatonParams(range_of_motion=math.pi / 2, ntrials=1))
    run(auto, mover(math.pi / 2 / 3.0), 30.0)
    assert path(auto) == [
        ("Q0", "Q4", "eps10"),
        ("Q4", "Q5", "eps12"),
        ("Q5", "Q0", "eps14"),
        ("Q0", "Q6", "eps9"),
    ]
    assert auto.trials[0].time == pytest.approx(6.0, abs=3 * DT)


def test_guard_is_signed_in_the_phase_direction() -> None:
    auto = TaskAutomaton("table_to_mouth", AutomatonParams(range_of_motion=1.0, ntrials=1))
    # extending instead of flexing never completes Q4
    outs = run(auto, lambda o: -0.5, 20.0)
    assert all(o.state == "Q4" for o in outs)


def test_timeout_engages_assistance_then_completes() -> None:
    # trial 2 (after an evaluation trial) of a patient who only moves when assisted
    params = AutomatonParams(range_of_motion=1.0, ntrials=2, onset="after_timeout")
    auto = TaskAutomaton("table_to_mouth", params)
    outs = run(auto, mover(0.5, only_when_assisted=True), 600.0)
    trials = auto.trials
    assert len(trials) == 2
    evaluation, assisted = trials
    # evaluation trial: no assistance, so the phase fails at 2 beta = 120 s
    assert evaluation.evaluation
    assert not evaluation.completed
    assert evaluation.phases[0].duration == pytest.approx(120.0, abs=2 * DT)
    assert evaluation.phases[0].assist_from is None
    # assisted trial: intra-state jump at beta = 60 s, then 2 s of assisted movement per phase
    assert assisted.completed
    q4, q5 = assisted.phases
    assert q4.assist_from - q4.t_start == pytest.approx(60.0, abs=2 * DT)
    assert q4.duration == pytest.approx(62.0, abs=3 * DT)
    assert q5.duration == pytest.approx(62.0, abs=3 * DT)
    labels = [e.eps for e in auto.events]
    assert labels == ["eps10", "eps11", "fail", "eps10", "eps11", "eps12", "eps13", "eps14", "eps9"]
    jumps = [e for e in auto.events if e.eps in ("eps11", "eps13")]
    assert all(e.from_state == e.to_state for e in jumps)
    engaged = [o for o in outs if o.assist]
    assert engaged
    assert all(o.direction == o.phase.direction for o in engaged)
    assert outs[-1].done


def test_hard_limit_fails_phase_and_trial() -> None:
    params = AutomatonParams(
        range_of_motion=1.0, ntrials=1, beta=(10.0, 10.0), hard_limit_factor=1.5
    )
    auto = TaskAutomaton("table_to_mouth", params)
    outs = run(auto, lambda o: 0.0, 100.0)
    assert path(auto) == [
        ("Q0", "Q4", "eps10"),
        ("Q4", "Q4", "eps11"),
        ("Q4", "Q0", "fail"),
        ("Q0", "Q6", "eps9"),
    ]
    trial = auto.trials[0]
    assert not trial.completed
    assert trial.phases[0].duration == pytest.approx(15.0, abs=2 * DT)
    done = [o for o in outs if o.trial_completed is not None]
    assert len(done) == 1
    assert done[0].phase_completed is not None


def test_trial_counting_to_q6_with_rest() -> None:
    params = AutomatonParams(range_of_motion=1.0, ntrials=3, rest_s=1.0)
    auto = TaskAutomaton("table_to_mouth", params)
    outs = run(auto, mover(1.0), 100.0)
    assert [t.trial for t in auto.trials] == [1, 2, 3]
    assert [t.evaluation for t in auto.trials] == [True, False, False]
    assert outs[-1].state == "Q6"
    assert outs[-1].trial == 3
    starts = [e.t for e in auto.events if e.eps == "eps10"]
    ends = [e.t for e in auto.events if e.eps == "eps14"]
    assert starts[1] - ends[0] == pytest.approx(1.0, abs=2 * DT)
    # Q6 is absorbing
    assert auto.update(outs[-1].time_in_state + 1e3, 0.0).state == "Q6"


@pytest.mark.parametrize(
    ("onset", "previous_fa", "assist_at_start"),
    [
        ("immediate", None, True),
        ("after_timeout", 3.5, False),
        ("auto", 2.6, True),  # ranked level 3: mild, assisted from the start
        ("auto", 1.5, True),  # ranked level 2 (1.5 rounds half up)
        ("auto", 1.4, False),  # ranked level 1: severe, only after beta
        ("auto", None, False),  # no FA yet
    ],
)
def test_onset_policies(onset: str, previous_fa: float | None, assist_at_start: bool) -> None:
    params = AutomatonParams(
        range_of_motion=1.0,
        ntrials=2,
        onset=onset,  # type: ignore[arg-type]
        evaluation_trial=False,
    )
    auto = TaskAutomaton("table_to_mouth", params)
    if previous_fa is not None:
        auto.set_fa(previous_fa)
    out = auto.update(0.0, 0.0)
    assert out.state == "Q4"
    assert out.assist is assist_at_start
    assert out.direction == (1 if assist_at_start else 0)
    # whatever the policy, an incomplete phase is assisted after beta
    late = auto.update(60.5, 0.0)
    assert late.assist
    assert late.direction == 1


def test_evaluation_trial_is_never_assisted() -> None:
    auto = TaskAutomaton("pick_and_place", AutomatonParams(onset="immediate"))
    outs = run(auto, lambda o: 0.0, 70.0)  # Q1 fails at 2 beta = 60 s; trial 2 follows
    first = [o for o in outs if o.trial == 1]
    assert first
    assert not any(o.assist for o in first)
    assert any(o.assist for o in outs if o.trial == 2)


def test_immediate_onset_assists_every_phase_from_start() -> None:
    params = AutomatonParams(range_of_motion=ROM, ntrials=2, onset="immediate")
    auto = TaskAutomaton("pick_and_place", params)
    outs = run(auto, mover(ROM / 2), 100.0)
    second = [o for o in outs if o.trial == 2 and o.phase is not None]
    assert second
    assert all(o.assist for o in second)
    assert {o.direction for o in second} == {1, -1}  # adduction +, abduction -


def test_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="onset"):
        AutomatonParams(onset="sometimes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="range_of_motion"):
        AutomatonParams(range_of_motion=-1.0)
    with pytest.raises(ValueError, match="beta"):
        AutomatonParams(beta=(30.0, 0.0, 60.0))
    with pytest.raises(ValueError, match="phases"):
        TaskAutomaton("table_to_mouth", AutomatonParams(beta=(30.0, 60.0, 60.0)))
    with pytest.raises(ValueError, match="unknown task"):
        TaskAutomaton("juggling")
    with pytest.raises(ValueError, match="ntrials"):
        AutomatonParams(ntrials=0)
    with pytest.raises(ValueError, match="non-finite"):
        TaskAutomaton("table_to_mouth").update(0.0, math.nan)


def test_custom_beta_and_default_ranges() -> None:
    auto = TaskAutomaton("pick_and_place", AutomatonParams(beta=(5.0, 6.0, 7.0)))
    assert [p.beta for p in auto.phases] == [5.0, 6.0, 7.0]
    assert auto.range_of_motion == pytest.approx(math.radians(60))
    assert TaskAutomaton("table_to_mouth").joint == "elbow"
    assert auto.joint == "shoulder"
