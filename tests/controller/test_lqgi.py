"""LQGi closed loop on the default plants: the design targets of controllers.md section 3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from backend.controller.lqgi import (
    ELBOW_PLANT,
    SHOULDER_PLANT,
    LinearActuator,
    LQGiController,
    design_lqgi,
    discretize_plant,
)

TS = 1e-3
U_MAX = 30.0
PLANTS = {"elbow": ELBOW_PLANT, "shoulder": SHOULDER_PLANT}


def step_response(
    plant,
    gain: float,
    *,
    ref: float = 3.0,
    seconds: float = 1.0,
    noise: float = 0.02,
    seed: int = 0,
) -> np.ndarray:
    gains = design_lqgi(*plant, ts=TS)
    ctrl = LQGiController(gains, u_max=U_MAX)
    act = LinearActuator(discretize_plant(*plant, ts=TS), gain=gain)
    rng = np.random.default_rng(seed)
    ys = np.empty(round(seconds / TS))
    for k in range(ys.size):
        y = act.output
        ys[k] = y
        act.step(ctrl.step(ref, y + noise * rng.standard_normal()))
    return ys


def metrics(ys: np.ndarray, ref: float) -> tuple[float, float, float]:
    overshoot = max(0.0, (ys.max() - ref) / ref)
    outside = np.nonzero(np.abs(ys - ref) > 0.02 * ref)[0]
    settling = (outside[-1] + 1) * TS if outside.size else 0.0
    sse = abs(ys[-round(0.2 / TS) :].mean() - ref) / ref
    return overshoot, settling, sse


@pytest.mark.parametrize("joint", ["elbow", "shoulder"])
@pytest.mark.parametrize("gain", [0.7, 1.0, 1.3])
def test_step_targets(joint: str, gain: float) -> None:
    ys = step_response(PLANTS[joint], gain)
    assert np.all(np.isfinite(ys))
    overshoot, settling, sse = metrics(ys, 3.0)
    assert overshoot <= 0.10, f"overshoot {overshoot:.1%}"
    assert settling <= 0.5, f"2 % settling {settling:.3f} s"
    assert sse <= 0.005, f"steady-state error {sse:.3%}"


@pytest.mark.parametrize("joint", ["elbow", "shoulder"])
def test_closed_loop_stable_over_long_run(joint: str) -> None:
    ys = step_response(PLANTS[joint], 1.3, seconds=5.0, seed=3)
    assert np.abs(ys[-1000:] - 3.0).max() < 0.1


def test_discretisation_matches_scipy_zoh() -> None:
    plant = discretize_plant(*ELBOW_PLANT, ts=TS)
    num_d, den_d, _ = signal.cont2discrete(ELBOW_PLANT, TS, method="zoh")
    act = LinearActuator(plant)
    ys = [act.step(1.0) for _ in range(50)]
    _, ref = signal.dlsim((np.trim_zeros(np.ravel(num_d), "f"), den_d, TS), np.ones(50))
    assert_allclose(ys, np.ravel(ref), rtol=1e-9, atol=1e-12)
    assert_allclose(plant.dc_gain, 216.1 / 557.2, rtol=1e-9)


def test_gains_satisfy_riccati_closed_loop_stable() -> None:
    for plant in PLANTS.values():
        g = design_lqgi(*plant, ts=TS)
        a = np.array(g.plant.A)
        b = np.array(g.plant.B).reshape(-1, 1)
        c = np.array(g.plant.C).reshape(1, -1)
        n = a.shape[0]
        a_aug = np.block([[a, np.zeros((n, 1))], [-TS * c, np.ones((1, 1))]])
        b_aug = np.vstack([b, [[0.0]]])
        k = np.array([*g.K_x, g.K_i]).reshape(1, -1)
        assert np.max(np.abs(np.linalg.eigvals(a_aug - b_aug @ k))) < 1.0
        m = np.array(g.L).reshape(-1, 1)
        assert np.max(np.abs(np.linalg.eigvals(a @ (np.eye(n) - m @ c)))) < 1.0


def test_saturation_and_anti_windup() -> None:
    g = design_lqgi(*ELBOW_PLANT, ts=TS)
    ctrl = LQGiController(g, u_max=2.0)  # 2 * 0.388 Nm/unit: 3 Nm is out of reach
    act = LinearActuator(g.plant)
    for _ in range(2000):
        u = ctrl.step(3.0, act.output)
        assert abs(u) <= 2.0
        act.step(u)
    held = ctrl.integral
    assert held < 1.0  # without anti-windup it would reach ~2000 ms * 2.2 Nm = 4.4 Nm s
    # back in range: the loop recovers quickly instead of unwinding a huge integral
    ys = []
    for _ in range(500):
        y = act.output
        ys.append(y)
        act.step(ctrl.step(0.5, y))
    assert abs(ys[-1] - 0.5) < 0.01


def test_reset_and_bad_input() -> None:
    g = design_lqgi(*SHOULDER_PLANT, ts=TS)
    ctrl = LQGiController(g, u_max=U_MAX)
    ctrl.step(1.0, 0.0)
    assert ctrl.integral != 0.0
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.step(math.nan, 0.0)
    ctrl.reset()
    assert ctrl.integral == 0.0
    first = ctrl.step(1.0, 0.0)
    ctrl.reset()
    assert ctrl.step(1.0, 0.0) == first
    with pytest.raises(ValueError, match="u_max"):
        LQGiController(g, u_max=0.0)


def test_higher_order_plant_generic_path() -> None:
    # Table 2 "Red" shoulder model, third order (the generic, non-unrolled step)
    plant = ((659.3, 1240.0), (1.0, 0.96, 1399.0, 1140.0))
    ys = step_response(plant, 1.0, seconds=2.0)
    assert np.all(np.isfinite(ys))
    assert abs(ys[-200:].mean() - 3.0) / 3.0 < 0.01


def test_design_rejects_bad_weights() -> None:
    with pytest.raises(ValueError, match="q_integral"):
        design_lqgi(*ELBOW_PLANT, q_integral=0.0)
    with pytest.raises(ValueError, match="proper"):
        design_lqgi((1.0, 2.0, 3.0), (1.0, 2.0))


def _reference_lqgi(gains, u_max: float, refs, meas) -> list[float]:  # type: ignore[no-untyped-def]
    """Eqs. 13-17 with numpy matrices, written from the equations (a check of the float step)."""
    a, b, c = (np.array(m, dtype=float) for m in (gains.plant.A, gains.plant.B, gains.plant.C))
    kx, ki, gl = np.array(gains.K_x), gains.K_i, np.array(gains.L)
    x, xi, out = np.zeros(len(b)), 0.0, []
    for r, y in zip(refs, meas, strict=True):
        x = x + gl * (y - c @ x)  # eqs. 15-16
        u_free = -(kx @ x) - ki * xi  # eq. 13
        u = float(np.clip(u_free, -u_max, u_max))
        e = r - y
        if not ((u_free > u_max and -ki * e > 0) or (u_free < -u_max and -ki * e < 0)):
            xi += gains.ts * e  # eq. 14
        x = a @ x + b * u  # eq. 17
        out.append(u)
    return out


@pytest.mark.parametrize(
    "plant", [ELBOW_PLANT, SHOULDER_PLANT, ((659.3, 1240.0), (1.0, 0.96, 1399.0, 1140.0))]
)
def test_float_step_equals_the_matrix_equations(plant) -> None:  # type: ignore[no-untyped-def]
    # the second-order scalar path and the general path against the same numpy reference,
    # including saturation (a large reference) and sign changes
    gains = design_lqgi(*plant, ts=TS)
    rng = np.random.default_rng(4)
    refs = np.repeat(rng.uniform(-12.0, 12.0, 20), 50)
    meas = np.cumsum(rng.normal(0.0, 0.05, refs.size))
    ctrl = LQGiController(gains, u_max=U_MAX)
    got = [ctrl.step(float(r), float(y)) for r, y in zip(refs, meas, strict=True)]
    assert_allclose(got, _reference_lqgi(gains, U_MAX, refs, meas), rtol=1e-9, atol=1e-9)
    assert max(abs(u) for u in got) == pytest.approx(U_MAX)  # saturation was exercised
    # the actuator: y[k] = C x[k] + D u[k], x[k+1] = A x[k] + B u[k], against scipy
    dp = discretize_plant(*plant, ts=TS)
    act = LinearActuator(dp, gain=1.3)
    u = rng.uniform(-5.0, 5.0, 300)
    ys = [act.step(float(v)) for v in u]
    _, ref_y, _ = signal.dlsim(
        (
            np.array(dp.A),
            np.array(dp.B).reshape(-1, 1),
            np.array(dp.C).reshape(1, -1),
            np.array([[dp.D]]),
            TS,
        ),
        u,
    )
    assert_allclose(ys, 1.3 * ref_y.ravel(), rtol=1e-9, atol=1e-12)
