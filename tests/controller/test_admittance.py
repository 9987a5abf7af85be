"""Admittance law of the end-effector robot (seed 2, eqs. 6-9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from backend.controller.admittance import AdmittanceModel, joint_velocities


def test_constant_force_reaches_f_over_d_with_time_constant_m_over_d() -> None:
    m = AdmittanceModel()  # M = 0.5 kg, D = 50 N s/m: tau = 10 ms
    f = (5.0, -2.0, 0.0)
    v = m.step(f, 0.010)
    assert_allclose(v, np.array(f) / 50.0 * (1 - math.exp(-1.0)), rtol=1e-12)
    for _ in range(100):
        v = m.step(f, 0.008)
    assert_allclose(v, np.array(f) / 50.0, rtol=1e-9)


def test_exact_discretisation_is_step_size_independent() -> None:
    a, b = AdmittanceModel(), AdmittanceModel()
    for _ in range(8):
        va = a.step((1.0, 2.0, 3.0), 0.001)
    vb = b.step((1.0, 2.0, 3.0), 0.008)
    assert_allclose(va, vb, rtol=1e-12)


def test_stable_for_long_steps_and_rejects_nan() -> None:
    m = AdmittanceModel()
    v = m.step((10.0, 0.0, 0.0), 10.0)  # far longer than M/D: no blow-up
    assert_allclose(v, (0.2, 0.0, 0.0), rtol=1e-12)
    with pytest.raises(ValueError, match="non-finite"):
        m.step((math.nan, 0.0, 0.0), 0.008)
    with pytest.raises(ValueError, match="mass"):
        AdmittanceModel(mass=0.0)


def test_orientation_guide_yields_to_the_hand_and_returns_to_target() -> None:
    m = AdmittanceModel()  # K_theta = 10, D_theta = 0.3
    rate = m.orientation_rate((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert_allclose(rate, (-10 * 0.1 / 0.3, 0.0, 0.0))  # back toward theta_d
    rate = m.orientation_rate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.6, 0.0))
    assert_allclose(rate, (0.0, 2.0, 0.0))  # turns with the human's torque


def test_joint_velocities_inverse_and_damped_near_singularity() -> None:
    rng = np.random.default_rng(0)
    j = rng.normal(size=(6, 6))
    twist = rng.normal(size=6)
    assert_allclose(joint_velocities(j, twist, damping=0.0), np.linalg.solve(j, twist), rtol=1e-8)
    assert_allclose(
        joint_velocities(j, twist, damping=1e-4), np.linalg.solve(j, twist), rtol=1e-5, atol=1e-6
    )
    singular = j.copy()
    singular[5] = singular[4]
    qd = joint_velocities(singular, twist, damping=0.01)
    assert np.all(np.isfinite(qd))
    assert np.linalg.norm(qd) < 1e4
