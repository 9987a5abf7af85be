"""The composed FASF-AAN controller (automaton + torque map + friction), with LQGi servos."""

from __future__ import annotations

import pytest

from backend.controller.automaton import AutomatonParams
from backend.controller.fasf import FAScore, functional_ability
from backend.controller.fasf_aan import FasfAanController, FasfAanParams
from backend.controller.lqgi import ELBOW_PLANT, LinearActuator, LQGiController, design_lqgi


def test_assistance_follows_previous_fa_and_servo_tracks_it() -> None:
    params = FasfAanParams(
        automaton=AutomatonParams(range_of_motion=1.0, ntrials=2, onset="immediate"),
        friction_feedforward=False,
    )
    ctrl = FasfAanController("table_to_mouth", params)
    gains = design_lqgi(*ELBOW_PLANT)
    servo, elbow = LQGiController(gains, 30.0), LinearActuator(gains.plant)
    # trial 1 (evaluation): no reference at all, and the phase fails after 2 beta = 120 s
    cmd = ctrl.step(0.0, 0.0, 0.0, 0.0)
    assert cmd.tau_ref_elbow == 0.0 and cmd.automaton.state == "Q4"
    assert not ctrl.step(100.0, 0.0, 0.0, 0.0).automaton.assist
    done = ctrl.step(120.0, 0.0, 0.0, 0.0).automaton.trial_completed
    assert done is not None and not done.completed
    assert ctrl.end_trial(functional_ability(62.5, 0.55)) == pytest.approx(1.75)  # FA 2.0
    t = 120.0
    for _ in range(1000):
        t += 1e-3
        cmd = ctrl.step(t, 0.0, 0.0, 0.0)
        elbow.step(servo.step(cmd.tau_ref_elbow, elbow.output))
    assert cmd.automaton.trial == 2 and cmd.automaton.assist
    assert cmd.tau_ref_elbow == pytest.approx(1.75)
    assert elbow.output == pytest.approx(1.75, rel=0.01)
    assert cmd.tau_ref_shoulder == 0.0


def test_friction_feedforward_added_while_assisting() -> None:
    params = FasfAanParams(
        automaton=AutomatonParams(ntrials=2, onset="immediate", evaluation_trial=False)
    )
    ctrl = FasfAanController("pick_and_place", params)
    cmd = ctrl.step(0.0, 0.0, 0.0, 0.5)  # shoulder moving at 0.5 rad/s
    assert cmd.tau_ref_shoulder == pytest.approx(
        3.5 + 0.21 + 0.00031 * 180 / 3.141592653589793 * 0.5
    )
    assert cmd.tau_ref_elbow == 0.0


def test_ranked_method_gives_18_and_21_the_same_torque() -> None:
    ranked = FasfAanController("pick_and_place", FasfAanParams(method="ranked"))
    fasf = FasfAanController("pick_and_place", FasfAanParams(method="fasf"))
    torques = {}
    for fa in (1.8, 2.1):
        score = FAScore(theta_t=0.45, theta_p=0.45, fa=fa, t=10.0, q_rms=0.1)
        torques[("ranked", fa)] = ranked.end_trial(score)
        torques[("fasf", fa)] = fasf.end_trial(score)
    assert torques[("ranked", 1.8)] == torques[("ranked", 2.1)] == pytest.approx(1.75)
    assert torques[("fasf", 1.8)] > torques[("fasf", 2.1)]
    assert torques[("fasf", 1.8)] == pytest.approx(3.5 * (1 - 1.8 / 4))
