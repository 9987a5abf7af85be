"""The composed FASF-AAN controller on linear actuators (no simulator)."""

from __future__ import annotations

import pytest

from backend.controller.automaton import AutomatonParams
from backend.controller.fasf import functional_ability
from backend.controller.fasf_aan import FasfAanController, FasfAanParams
from backend.controller.lqgi import ELBOW_PLANT, LinearActuator, discretize_plant


def test_assistance_follows_previous_fa_and_tracks_reference() -> None:
    params = FasfAanParams(
        automaton=AutomatonParams(range_of_motion=1.0, ntrials=2, onset="immediate"),
        friction_feedforward=False,
    )
    ctrl = FasfAanController("table_to_mouth", params)
    elbow = LinearActuator(discretize_plant(*ELBOW_PLANT))
    # trial 1 (evaluation): no reference at all
    cmd = ctrl.step(0.0, 0.0, 0.0, 0.0, 0.0, elbow.output)
    assert cmd.tau_ref_elbow == 0.0
    assert cmd.automaton.state == "Q4"
    score = functional_ability(62.5, 0.55)  # FA 2.0
    assert ctrl.end_trial(score) == pytest.approx(1.75)
    ctrl.automaton.reset()
    ctrl.automaton.set_fa(score.fa)
    ctrl.automaton.update(0.0, 0.0)  # trial 1 again (evaluation) ...
    ctrl.automaton.update(200.0, 0.0)  # ... fails after 2 beta; trial 2 starts, assisted
    t = 200.0
    for _ in range(1000):
        t += 1e-3
        cmd = ctrl.step(t, 0.0, 0.0, 0.0, 0.0, elbow.output)
        elbow.step(cmd.u_elbow)
    assert cmd.automaton.trial == 2
    assert cmd.automaton.assist
    assert cmd.tau_ref_elbow == pytest.approx(1.75)
    assert elbow.output == pytest.approx(1.75, rel=0.01)
    assert cmd.tau_ref_shoulder == 0.0


def test_ranked_method_gives_18_and_21_the_same_torque() -> None:
    ranked = FasfAanController("pick_and_place", FasfAanParams(method="ranked"))
    fasf = FasfAanController("pick_and_place", FasfAanParams(method="fasf"))
    torques = {}
    for fa in (1.8, 2.1):
        score = functional_ability(10.0, 0.1)
        score = type(score)(theta_t=score.theta_t, theta_p=score.theta_p, fa=fa, t=10.0, q_rms=0.1)
        torques[("ranked", fa)] = ranked.end_trial(score)
        torques[("fasf", fa)] = fasf.end_trial(score)
    assert torques[("ranked", 1.8)] == torques[("ranked", 2.1)] == pytest.approx(1.75)
    assert torques[("fasf", 1.8)] > torques[("fasf", 2.1)]
