"""Every reference value of controllers.md, exactly (rtol 1e-6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from backend.controller.fasf import (
    FASFParams,
    arat_qom_level,
    arat_time_level,
    functional_ability,
    ranked_level,
    zmf,
)
from backend.controller.motion_trend import WeightedMovingMean, normal_field_magnitude
from backend.controller.torque_map import FrictionModel, assist_torque

RTOL = 1e-6
# the spec prints 6 decimals: half a unit of the last digit is the rounding it carries
ATOL = 5e-7


@pytest.mark.parametrize(
    ("x", "a", "b", "expected"),
    [
        (30.0, 5.0, 120.0, 0.905482),
        (62.5, 5.0, 120.0, 0.5),
        (90.0, 5.0, 120.0, 0.136106),
        (0.25, 0.1, 1.0, 0.944444),
    ],
)
def test_zmf_reference(x: float, a: float, b: float, expected: float) -> None:
    assert_allclose(zmf(x, a, b), expected, rtol=RTOL, atol=ATOL)


def test_zmf_hand_computed_exact() -> None:
    # (30 - 5) / 115 = 5/23 -> 1 - 2 (5/23)^2 = 479/529
    assert_allclose(zmf(30.0, 5.0, 120.0), 479 / 529, rtol=1e-12)
    assert_allclose(zmf(0.25, 0.1, 1.0), 1 - 2 * (0.15 / 0.9) ** 2, rtol=1e-12)


def test_zmf_array_matches_scalar() -> None:
    xs = np.array([-1.0, 5.0, 30.0, 62.5, 90.0, 120.0, 500.0])
    out = zmf(xs, 5.0, 120.0)
    assert isinstance(out, np.ndarray)
    assert out.shape == xs.shape
    assert_allclose(out, [zmf(float(x), 5.0, 120.0) for x in xs], rtol=1e-12)
    assert_allclose(out[[0, 1, 5, 6]], [1.0, 1.0, 0.0, 0.0])


def test_zmf_2d_array_keeps_shape() -> None:
    xs = np.linspace(0, 130, 12).reshape(3, 4)
    assert zmf(xs, 5.0, 120.0).shape == (3, 4)


@pytest.mark.parametrize(("a", "b"), [(5.0, 5.0), (120.0, 5.0), (math.nan, 1.0)])
def test_zmf_rejects_bad_band(a: float, b: float) -> None:
    with pytest.raises(ValueError, match=r"a < b|finite"):
        zmf(1.0, a, b)


@pytest.mark.parametrize(
    ("t", "q", "fa"),
    [(30.0, 0.25, 3.699853), (62.5, 0.55, 2.0), (150.0, 1.2, 0.0)],
)
def test_functional_ability_reference(t: float, q: float, fa: float) -> None:
    score = functional_ability(t, q)
    assert_allclose(score.fa, fa, rtol=RTOL, atol=ATOL)
    assert_allclose(score.fa, 2.0 * (score.theta_t + score.theta_p), rtol=1e-12)


def test_functional_ability_fields() -> None:
    s = functional_ability(30.0, 0.25)
    assert_allclose(s.theta_t, 0.905482, rtol=RTOL, atol=ATOL)
    assert_allclose(s.theta_p, 0.944444, rtol=RTOL, atol=ATOL)
    assert s.t == 30.0
    assert s.q_rms == 0.25


def test_incomplete_task_scored_at_t_limit() -> None:
    s = functional_ability(40.0, 0.05, completed=False)
    assert s.theta_t == 0.0
    assert s.t == 120.0
    assert_allclose(s.fa, 2.0)


def test_moderate_patient_fa_runs_above_rating_scale() -> None:
    # controllers.md section 7: t = 30 s, q_rms = 0.3 gives FA 3.6 on the 0-4 scale
    assert_allclose(functional_ability(30.0, 0.3).fa, 3.6, atol=0.02)


def test_fasf_params_defaults_and_validation() -> None:
    p = FASFParams()
    assert (p.t_healthy, p.t_limit, p.q_healthy, p.q_limit, p.n_levels) == (5.0, 120.0, 0.1, 1.0, 4)
    with pytest.raises(ValueError, match="t_healthy"):
        FASFParams(t_healthy=130.0)
    with pytest.raises(ValueError, match="q_healthy"):
        FASFParams(q_healthy=1.0)
    with pytest.raises(ValueError, match="n_levels"):
        FASFParams(n_levels=0)
    with pytest.raises(ValueError, match="t_limit"):
        FASFParams(t_limit=math.inf)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_functional_ability_rejects_bad_input(bad: float) -> None:
    with pytest.raises(ValueError, match="t must be"):
        functional_ability(bad, 0.2)
    with pytest.raises(ValueError, match="q_rms must be"):
        functional_ability(10.0, bad)


@pytest.mark.parametrize(
    ("t", "level"),
    [(0.0, 3), (5.0, 3), (5.01, 2), (60.0, 2), (60.01, 1), (119.99, 1), (120.0, 0), (300.0, 0)],
)
def test_arat_time_level(t: float, level: int) -> None:
    assert arat_time_level(t) == level


@pytest.mark.parametrize(
    ("q", "level"),
    [(0.0, 3), (0.0999, 3), (0.1, 2), (0.3999, 2), (0.4, 1), (0.6999, 1), (0.7, 0), (2.0, 0)],
)
def test_arat_qom_level(q: float, level: int) -> None:
    assert arat_qom_level(q) == level


@pytest.mark.parametrize(
    ("fa", "level"),
    [(0.0, 0), (0.49, 0), (0.5, 1), (1.8, 2), (2.1, 2), (2.5, 3), (3.2, 3), (4.0, 3)],
)
def test_ranked_level(fa: float, level: int) -> None:
    assert ranked_level(fa) == level


@pytest.mark.parametrize(
    ("fa", "k", "tau"),
    [
        (3.699853, 1, 0.262629),
        (3.699853, 2, -2.974743),
        (2.0, 1, 1.75),
        (2.0, 2, 0.0),
        (0.0, 1, 3.5),
        (0.0, 2, 3.5),
    ],
)
def test_assist_torque_reference(fa: float, k: int, tau: float) -> None:
    assert_allclose(assist_torque(fa, tau0=3.5, k=k, n_levels=4), tau, rtol=RTOL, atol=ATOL)


def test_assist_torque_from_fa_reference_chain() -> None:
    fa = functional_ability(30.0, 0.25).fa
    assert_allclose(assist_torque(fa), 0.262629, rtol=RTOL, atol=ATOL)
    assert_allclose(assist_torque(fa, k=2), -2.974743, rtol=RTOL, atol=ATOL)


def test_assist_torque_adds_friction_and_rejects_bad_input() -> None:
    assert_allclose(assist_torque(2.0, friction=0.27), 2.02)
    with pytest.raises(ValueError, match="fa must lie"):
        assist_torque(4.5)
    with pytest.raises(ValueError, match="fa must lie"):
        assist_torque(math.nan)
    with pytest.raises(ValueError, match="tau0"):
        assist_torque(1.0, tau0=0.0)
    with pytest.raises(ValueError, match="k must be"):
        assist_torque(1.0, k=-1)


def test_friction_table1_values() -> None:
    deg = math.pi / 180
    e, s = FrictionModel.elbow(), FrictionModel.shoulder()
    assert (e.b0, e.b1, s.b0, s.b1) == (0.27, 0.27, 0.21, 0.21)
    assert_allclose(e.ks * deg, 0.00018, rtol=1e-12)
    assert_allclose(e.b2 * deg, 0.00044, rtol=1e-12)
    assert_allclose(s.ks * deg, 0.00011, rtol=1e-12)
    assert_allclose(s.b2 * deg, 0.00031, rtol=1e-12)
    assert e.c_stiff == e.c_dyn == 0.0  # the offsets read as a unit error


def test_friction_torque_regimes() -> None:
    e = FrictionModel.elbow()
    deg = math.pi / 180
    # moving at 10 deg/s: Coulomb 0.27 + viscous 0.0044 Nm
    assert_allclose(e.torque(0.3, 10 * deg), 0.27 + 0.0044, rtol=1e-9)
    assert_allclose(e.torque(0.3, -10 * deg), -(0.27 + 0.0044), rtol=1e-9)
    # still at 30 deg: stiffness 0.0054 Nm
    assert_allclose(e.torque(30 * deg, 0.0), 0.0054, rtol=1e-9)
    # still far out: capped at the static friction b0
    assert e.torque(1e4, 0.0) == pytest.approx(0.27)
    assert math.isnan(e.torque(math.nan, 0.0))


@pytest.mark.parametrize(("d", "force"), [(0.010, 0.0), (0.030, 6.0), (0.040, 10.0), (0.060, 36.0)])
def test_normal_field_reference(d: float, force: float) -> None:
    assert_allclose(normal_field_magnitude(d, 400.0), force, rtol=RTOL, atol=ATOL)


def test_weighted_moving_mean_reference() -> None:
    f = WeightedMovingMean(4)
    out = [f.push(x) for x in (0.0, 0.0, 1.0, 1.0)]
    assert_allclose(out[-1], 0.596774, rtol=RTOL, atol=ATOL)
    # weights [0.55, 0.70, 0.85, 1.00]: (0.85 + 1.00) / 3.1
    assert_allclose(out[-1], 1.85 / 3.1, rtol=1e-12)


def test_weighted_moving_mean_first_frame_alone() -> None:
    f = WeightedMovingMean(375)
    assert f.push(0.7) == pytest.approx(0.7)
    assert math.isnan(WeightedMovingMean(3).value)
