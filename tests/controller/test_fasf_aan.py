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


def _score(fa: float) -> FAScore:
    return FAScore(theta_t=fa / 4, theta_p=fa / 4, fa=fa, t=10.0, q_rms=0.1)


def test_eq7_on_the_last_fa_by_default_and_a_weighted_fa_as_the_extension() -> None:
    """fa_weight 1 (default) is the paper: eq. 7 on the last trial's FA alone. Below 1 (this
    project's extension) eq. 7 is fed an exponentially weighted FA, and so is the auto onset."""
    paper = FasfAanController("table_to_mouth", FasfAanParams())
    weighted = FasfAanController("table_to_mouth", FasfAanParams(fa_weight=0.5))
    series = (0.0, 3.0, 0.0, 3.0)
    fed = []
    for fa in series:
        paper.end_trial(_score(fa))
        weighted.end_trial(_score(fa))
        fed.append(weighted.fa_fed)
    assert paper.tau_aan == pytest.approx(3.5 * (1 - 3.0 / 4))  # the last FA alone
    # 0 -> 0.5*3 + 0.5*0 = 1.5 -> 0.75 -> 1.875
    assert fed == pytest.approx([0.0, 1.5, 0.75, 1.875])
    assert weighted.tau_aan == pytest.approx(3.5 * (1 - 1.875 / 4))
    # a new maximum between trials applies eq. 7 to the same (weighted) FA
    assert weighted.set_tau0(2.0) == pytest.approx(2.0 * (1 - 1.875 / 4))
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="fa_weight"):
            FasfAanParams(fa_weight=bad)
