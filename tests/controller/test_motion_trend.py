"""The motion-trend controller in scripted scenarios (seed 2, section 3), and its trajectories."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from backend.controller.motion_trend import (
    CircleTrajectory,
    MotionTrendController,
    MotionTrendParams,
    PolylineTrajectory,
)

DT = 0.008
CENTER = (0.0, 0.5, -0.05)
R = 0.12


def controller() -> MotionTrendController:
    return MotionTrendController(CircleTrajectory(CENTER, R))


def radial_point(dist_out: float, angle: float = 0.0) -> tuple[float, float, float]:
    """A point at ``R + dist_out`` from the centre (outside the circle for dist_out > 0)."""
    r = R + dist_out
    return (CENTER[0] + r * math.cos(angle), CENTER[1] + r * math.sin(angle), CENTER[2])


def outward(angle: float = 0.0) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle), 0.0])


def _forces(step: tuple) -> tuple[np.ndarray, np.ndarray, object]:  # type: ignore[type-arg]
    """A step's normal and tangential forces (3-tuples of floats) as arrays, and its internals."""
    f_an, f_at, diag = step
    assert all(isinstance(c, float) for c in (*f_an, *f_at))
    return np.asarray(f_an), np.asarray(f_at), diag


def test_pushing_away_outside_rm_drives_k_ani_to_max() -> None:
    c = controller()
    p = radial_point(0.050)  # 50 mm off the path, beyond R_m
    f_away = tuple(12.0 * outward())  # |F_ha| >= F_ha_max, pointing away from the path
    k = []
    for _ in range(round(6.0 / DT)):
        f_an, _, diag = _forces(c.step(p, f_away, DT))
        k.append(diag.K_ani)
    assert k[0] < k[-1]
    assert k[-1] == pytest.approx(400.0, rel=1e-6)  # E_w -> 1, I_nmt -> 2, beta = 1
    assert np.all(np.diff(k) >= -1e-9)  # rises monotonically toward the max
    # the field points from the hand to the path
    assert_allclose(f_an / np.linalg.norm(f_an), -outward(), atol=1e-9)


def test_pushing_toward_path_halves_k_ani_within_0_2_s() -> None:
    c = controller()
    p = radial_point(0.050)
    for _ in range(round(6.0 / DT)):
        c.step(p, tuple(12.0 * outward()), DT)
    _, _, diag = c.step(p, tuple(12.0 * outward()), DT)
    k_before = diag.K_ani
    f_toward = tuple(-12.0 * outward())
    steps = round(0.2 / DT)
    for _ in range(steps):
        _, _, diag = c.step(p, f_toward, DT)
    assert diag.K_ani <= 0.5 * k_before, (diag.K_ani, k_before)
    assert diag.beta < 0.5
    # and keeps falling to zero while the trend lasts (beta -> 0 over the 0.4 s window)
    for _ in range(round(0.3 / DT)):
        f_an, _, diag = _forces(c.step(p, f_toward, DT))
    assert diag.K_ani < 1e-6
    assert np.linalg.norm(f_an) < 0.2


def test_hand_on_path_no_tangential_force_k_ati_rises_to_one() -> None:
    c = controller()
    p = radial_point(0.0, angle=0.3)
    k = []
    for _ in range(round(5.0 / DT)):
        f_an, f_at, diag = _forces(c.step(p, (0.0, 0.0, 0.0), DT))
        k.append(diag.K_ati)
    assert k[-1] == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(f_an) == 0.0  # inside R_s: no normal force
    assert np.linalg.norm(f_at) == pytest.approx(5.0)
    # tangential force is along the direction of travel (counter-clockwise about +z)
    tangent = np.array([-math.sin(0.3), math.cos(0.3), 0.0])
    assert_allclose(f_at / 5.0, tangent, atol=1e-9)


def test_rising_tangential_force_drives_k_ati_down_through_g() -> None:
    c = controller()
    p = radial_point(0.0, angle=0.0)
    for _ in range(round(4.0 / DT)):
        _, _, diag = c.step(p, (0.0, 0.0, 0.0), DT)
    k_rest = diag.K_ati
    tangent = np.array([0.0, 1.0, 0.0])
    g = []
    kati = []
    for i in range(round(0.4 / DT)):
        f = 30.0 * (i * DT)  # 30 N/s ramp, above F_htd_max = 25 N/s
        _, _, diag = c.step(p, tuple(f * tangent), DT)
        g.append(diag.g)
        kati.append(diag.K_ati)
    assert diag.F_htd > 0.0
    assert g[-1] < 0.3  # the trend coefficient collapses
    assert kati[-1] < 0.3 * k_rest
    assert np.all(np.diff(g[3:]) <= 1e-12)


def test_damping_opposes_normal_motion_and_never_pushes_away() -> None:
    damped = MotionTrendController(CircleTrajectory(CENTER, R), MotionTrendParams())
    undamped = MotionTrendController(CircleTrajectory(CENTER, R), MotionTrendParams(k_d=0.0))
    for i in range(50):  # leaving the path at 25 mm/s
        p = radial_point(0.020 + 0.0002 * i)
        f_d, _, diag = damped.step(p, (0.0, 0.0, 0.0), DT)
        f_0, _, _ = undamped.step(p, (0.0, 0.0, 0.0), DT)
    assert diag.d_dot == pytest.approx(0.025, rel=0.05)
    # eq. 13 with the damping sign: the extra pull is K_D * d_dot along n
    assert np.linalg.norm(f_d) - np.linalg.norm(f_0) == pytest.approx(15.0 * diag.d_dot, rel=1e-6)
    back = MotionTrendController(CircleTrajectory(CENTER, R), MotionTrendParams())
    for i in range(60):  # returning fast: damping eases the pull but never pushes away
        f_back, _, _ = back.step(radial_point(0.060 - 0.0008 * i), (0.0, 0.0, 0.0), DT)
        assert np.dot(f_back, outward()) <= 1e-12


def test_parameters_validated() -> None:
    with pytest.raises(ValueError, match="r_s"):
        MotionTrendParams(r_s=0.05)
    with pytest.raises(ValueError, match="window_m"):
        MotionTrendParams(window_m=0)
    with pytest.raises(ValueError, match="f_ha_max"):
        MotionTrendParams(f_ha_max=0.0)
    assert MotionTrendParams().f_htd_max_rate == pytest.approx(25.0)
    c = controller()
    with pytest.raises(ValueError, match="non-finite"):
        c.step((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    with pytest.raises(ValueError, match="dt"):
        c.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)


def test_diagnostics_fields() -> None:
    _, _, diag = controller().step(radial_point(0.02), (1.0, 0.0, 0.0), DT)
    for key in ("d", "K_ani", "K_ati", "E_w", "I_nmt", "I_ncm", "beta", "I_tcm", "g"):
        assert diag[key] == getattr(diag, key)
        assert math.isfinite(diag[key])
    assert diag.d == pytest.approx(0.02)


def test_circle_closest_point() -> None:
    traj = CircleTrajectory(CENTER, R)
    p_n, v_n = traj.closest((0.3, 0.5, 0.2))  # off the plane too
    assert_allclose(p_n, (0.12, 0.5, -0.05), atol=1e-12)
    assert_allclose(v_n, (0.0, 1.0, 0.0), atol=1e-12)
    p_n, v_n = traj.closest(CENTER)  # degenerate: any point of the circle, finite
    assert np.linalg.norm(p_n - np.array(CENTER)) == pytest.approx(R)
    assert np.linalg.norm(v_n) == pytest.approx(1.0)
    tilted = CircleTrajectory((0, 0, 0), 1.0, normal=(1.0, 0.0, 0.0))
    p_n, _ = tilted.closest((5.0, 0.0, 2.0))
    assert_allclose(p_n, (0.0, 0.0, 1.0), atol=1e-12)


def _brute(points: np.ndarray, p: np.ndarray) -> float:
    best = math.inf
    for a, b in itertools.pairwise(points):
        ab = b - a
        u = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0, 1)
        best = min(best, float(np.linalg.norm(p - (a + u * ab))))
    return best


def test_polyline_tracks_like_a_full_scan() -> None:
    s = np.linspace(0, 2 * math.pi, 801)
    pts = np.stack([0.12 * np.cos(s), 0.5 + 0.12 * np.sin(s), 0.02 * np.sin(3 * s)], axis=1)
    traj = PolylineTrajectory(pts)
    rng = np.random.default_rng(7)
    for ang in np.linspace(0.05, 6.2, 150):  # a hand that travels the path with noise
        p = np.array([0.13 * math.cos(ang), 0.5 + 0.13 * math.sin(ang), 0.0])
        p += rng.normal(0, 0.005, 3)
        p_n, v_n = traj.closest(p)
        assert np.linalg.norm(p - p_n) == pytest.approx(_brute(pts, p), abs=1e-9)
        assert np.linalg.norm(v_n) == pytest.approx(1.0)
    # a jump across the path is re-acquired
    p = np.array([-0.12, 0.5, 0.0])
    p_n, _ = traj.closest(p)
    assert np.linalg.norm(p - p_n) == pytest.approx(_brute(pts, p), abs=1e-9)


def test_polyline_direction_and_validation() -> None:
    traj = PolylineTrajectory([(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    p_n, v_n = traj.closest((0.5, -0.2, 0.0))
    assert_allclose(p_n, (0.5, 0.0, 0.0))
    assert_allclose(v_n, (1.0, 0.0, 0.0))
    assert traj.length == pytest.approx(2.0)
    with pytest.raises(ValueError, match="shape"):
        PolylineTrajectory([(0, 0, 0)])
    with pytest.raises(ValueError, match="zero length"):
        PolylineTrajectory([(0, 0, 0), (0, 0, 0)])
