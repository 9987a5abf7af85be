"""Invariants of the controller math, checked with hypothesis."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from backend.controller.fasf import FASFParams, functional_ability, zmf
from backend.controller.motion_trend import (
    CircleTrajectory,
    MotionTrendController,
    WeightedMovingMean,
    normal_field_magnitude,
)
from backend.controller.torque_map import assist_torque

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
times = st.floats(min_value=0.0, max_value=1e4, allow_nan=False)
qoms = st.floats(min_value=0.0, max_value=100.0, allow_nan=False)


@st.composite
def bands(draw: st.DrawFn) -> tuple[float, float]:
    a = draw(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False))
    width = draw(st.floats(min_value=1e-3, max_value=1e3, allow_nan=False))
    return a, a + width


@given(bands(), finite, finite)
def test_zmf_non_increasing(band: tuple[float, float], x1: float, x2: float) -> None:
    a, b = band
    lo, hi = min(x1, x2), max(x1, x2)
    assert zmf(hi, a, b) <= zmf(lo, a, b) + 1e-12


@given(bands(), finite)
def test_zmf_in_unit_interval(band: tuple[float, float], x: float) -> None:
    assert 0.0 <= zmf(x, *band) <= 1.0


@given(bands(), st.floats(min_value=0.0, max_value=1.0))
def test_zmf_continuous(band: tuple[float, float], u: float) -> None:
    # Lipschitz bound of eq. 6: |dzmf/dx| <= 2 / (b - a); check a small step anywhere in the band
    a, b = band
    x = a + u * (b - a)
    h = (b - a) * 1e-6
    assert abs(zmf(x + h, a, b) - zmf(x, a, b)) <= 2.0 * h / (b - a) * (1 + 1e-6) + 1e-12


@given(bands())
def test_zmf_continuous_at_breakpoints(band: tuple[float, float]) -> None:
    a, b = band
    mid = 0.5 * (a + b)
    eps = (b - a) * 1e-9
    for x in (a, mid, b):
        assert abs(zmf(x - eps, a, b) - zmf(x + eps, a, b)) < 1e-6


@given(st.lists(finite, min_size=1, max_size=50), bands())
def test_zmf_array_equals_scalar(xs: list[float], band: tuple[float, float]) -> None:
    out = zmf(np.array(xs), *band)
    assert_allclose(out, [zmf(x, *band) for x in xs], rtol=1e-12, atol=1e-15)


@given(times, qoms, st.integers(min_value=1, max_value=10))
def test_fa_in_range(t: float, q: float, n: int) -> None:
    fa = functional_ability(t, q, FASFParams(n_levels=n)).fa
    assert 0.0 <= fa <= n


@given(times, times, qoms)
def test_fa_non_increasing_in_time(t1: float, t2: float, q: float) -> None:
    lo, hi = sorted((t1, t2))
    assert functional_ability(hi, q).fa <= functional_ability(lo, q).fa + 1e-12


@given(times, qoms, qoms)
def test_fa_non_increasing_in_qom(t: float, q1: float, q2: float) -> None:
    lo, hi = sorted((q1, q2))
    assert functional_ability(t, hi).fa <= functional_ability(t, lo).fa + 1e-12


fas = st.floats(min_value=0.0, max_value=4.0)
tau0s = st.floats(min_value=0.1, max_value=10.0)


@given(fas, tau0s, st.sampled_from([1, 2]))
def test_assist_torque_bounds(fa: float, tau0: float, k: int) -> None:
    tau = assist_torque(fa, tau0=tau0, k=k)
    assert -tau0 - 1e-12 <= tau <= tau0 + 1e-12
    if k == 1:
        assert tau >= -1e-12


@given(fas, fas, tau0s, st.sampled_from([1, 2]))
def test_assist_torque_non_increasing(fa1: float, fa2: float, tau0: float, k: int) -> None:
    lo, hi = sorted((fa1, fa2))
    assert assist_torque(hi, tau0=tau0, k=k) <= assist_torque(lo, tau0=tau0, k=k) + 1e-12


def _naive_wmean(xs: list[float], w: int, w_min: float, w_max: float) -> float:
    window = xs[-w:]
    n = len(window)
    # age j (0 newest) has weight K_w^(w - j)
    weights = [w_min + (w_max - w_min) * (w - (n - 1 - i)) / w for i in range(n)]
    return sum(wi * x for wi, x in zip(weights, window, strict=True)) / sum(weights)


@given(
    st.lists(st.floats(min_value=-1e3, max_value=1e3), min_size=1, max_size=400),
    st.integers(min_value=1, max_value=60),
    st.floats(min_value=0.0, max_value=1.0),
)
def test_weighted_moving_mean_equals_naive(xs: list[float], w: int, w_min: float) -> None:
    f = WeightedMovingMean(w, w_min=w_min, w_max=1.0)
    for i, x in enumerate(xs):
        got = f.push(x)
        want = _naive_wmean(xs[: i + 1], w, w_min, 1.0)
        assert abs(got - want) <= 1e-9 * max(1.0, max(abs(v) for v in xs[: i + 1]))


def test_weighted_moving_mean_long_run_no_drift() -> None:
    rng = np.random.default_rng(1)
    xs = rng.uniform(0.0, 2.0, size=200_000).tolist()
    f = WeightedMovingMean(375)
    for x in xs:
        got = f.push(x)
    assert abs(got - _naive_wmean(xs, 375, 0.4, 1.0)) < 1e-9


@given(
    st.floats(min_value=0.0, allow_nan=False, allow_infinity=True),
    st.floats(min_value=0.0, max_value=1e12, allow_nan=False),
)
def test_normal_field_finite_for_any_distance(d: float, k: float) -> None:
    f = normal_field_magnitude(d, k)
    assert math.isfinite(f)
    assert f >= 0.0


@given(st.floats(min_value=0.0, max_value=5.0), st.floats(min_value=0.0, max_value=5.0))
def test_normal_field_non_decreasing_in_distance(d1: float, d2: float) -> None:
    lo, hi = sorted((d1, d2))
    assert normal_field_magnitude(lo, 400.0) <= normal_field_magnitude(hi, 400.0) + 1e-9


big = st.floats(min_value=-1e12, max_value=1e12, allow_nan=False)


@given(st.lists(st.tuples(big, big, big, big, big, big), min_size=1, max_size=20))
def test_motion_trend_outputs_finite_for_huge_inputs(seq: list[tuple[float, ...]]) -> None:
    c = MotionTrendController(CircleTrajectory((0.0, 0.5, -0.05), 0.12))
    for x, y, z, fx, fy, fz in seq:
        f_an, f_at, diag = c.step((x, y, z), (fx, fy, fz), 0.008)
        assert np.all(np.isfinite(f_an))
        assert np.all(np.isfinite(f_at))
        assert 0.0 <= diag.K_ati <= 1.0
        assert 0.0 <= diag.K_ani <= 400.0 + 1e-9
        assert np.linalg.norm(f_at) <= 5.0 + 1e-9


@given(st.floats(min_value=-50, max_value=50), st.floats(min_value=-50, max_value=50))
def test_motion_trend_finite_on_the_path_and_at_centre(fx: float, fy: float) -> None:
    traj = CircleTrajectory((0.0, 0.5, -0.05), 0.12)
    c = MotionTrendController(traj)
    for p in ((0.12, 0.5, -0.05), (0.0, 0.5, -0.05), (0.12, 0.5, -0.05)):  # d = 0, centre, d = 0
        f_an, f_at, diag = c.step(p, (fx, fy, 0.0), 0.008)
        assert np.all(np.isfinite(f_an))
        assert np.all(np.isfinite(f_at))
        assert diag.d >= 0.0
