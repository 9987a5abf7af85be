"""Actuators, sensors, fault injection and the two plants."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim.actuators import Fault, FaultInjector, FaultKind, NoiseSource
from backend.sim.cohort import healthy, seed2
from backend.sim.plant import EndEffectorPlant, ExoskeletonPlant


def test_noise_is_seeded() -> None:
    a = NoiseSource(np.random.default_rng(3), 0.02)
    b = NoiseSource(np.random.default_rng(3), 0.02)
    xs, ys = [a() for _ in range(5000)], [b() for _ in range(5000)]
    assert xs == ys
    assert np.std(xs) == pytest.approx(0.02, rel=0.05)


def test_fault_injector() -> None:
    f = FaultInjector(
        [
            Fault(FaultKind.NAN, "a", 1.0, 2.0),
            Fault(FaultKind.SPIKE, "b", 0.0, magnitude=5.0),
            Fault(FaultKind.FROZEN, "c", 1.0),
            Fault(FaultKind.DROPOUT, "x", 3.0, 4.0),
        ]
    )
    assert f.apply(0.5, "a", 1.0) == 1.0
    assert math.isnan(f.apply(1.5, "a", 1.0))
    assert f.apply(0.5, "b", 1.0) == 6.0
    assert f.apply(1.0, "c", 7.0) == 7.0
    assert f.apply(1.5, "c", 9.0) == 7.0  # frozen at the value it had when the fault began
    assert not f.dropped(2.0) and f.dropped(3.5)


def test_exoskeleton_torque_servo_realises_the_reference() -> None:
    plant = ExoskeletonPlant(healthy(), "elbow", seed=1)
    for _ in range(600):
        plant.measure()
        plant.apply((0.0, 1.5))
        plant.advance(plant.dt)
    assert plant.applied[1] == pytest.approx(1.5, abs=0.05)
    meas = plant.measure()
    assert meas.effort[1] == pytest.approx(1.5, abs=0.1)  # the torque sensor sees it (with noise)
    assert meas.t == pytest.approx(0.6, abs=1e-6)


def test_exoskeleton_measurement_dropout_keeps_old_stamp() -> None:
    faults = FaultInjector([Fault(FaultKind.DROPOUT, "all", 0.05, 1.0)])
    plant = ExoskeletonPlant(healthy(), "elbow", seed=1, faults=faults)
    for _ in range(100):
        meas = plant.measure()
        plant.apply((0.0, 0.0))
        plant.advance(plant.dt)
    assert meas.t - meas.stamp > 0.04


def test_end_effector_starts_on_the_circle_and_measures_the_hand_force() -> None:
    plant = EndEffectorPlant(seed2()[0], force_noise_n=0.0)
    np.testing.assert_allclose(plant.hand_position(), (0.12, 0.5, -0.05), atol=1e-5)

    class Push:
        def force(self, t, p, v, dt):  # type: ignore[no-untyped-def]
            return (3.0, 0.0, 0.0)

    plant.human = Push()  # type: ignore[assignment]
    for _ in range(60):
        meas = plant.measure()
        plant.apply((0.0, 0.0, 0.0))
        plant.advance(0.008)
    # admittance: v = F / D_L = 3 / 50 m/s along x once settled; the sensor reads the push
    assert meas.effort[0] == pytest.approx(3.0, abs=0.3)
    assert meas.velocity[0] == pytest.approx(0.06, abs=0.01)


def test_the_plants_clock_is_mujocos_to_the_last_bit() -> None:
    """The plants keep MuJoCo's time themselves (reading ``MjData.time`` costs a binding call
    a tick): the same sum, so the same float, after a reset and over a long run."""
    for plant, period in (
        (ExoskeletonPlant(healthy(), "elbow"), 0.001),
        (EndEffectorPlant(seed2()[0]), 0.008),
    ):
        for _ in range(2):
            for _ in range(3000):
                plant.apply((0.0,) * (2 if period == 0.001 else 3))
                plant.advance(period)
                assert plant.measure().t == plant.data.time
            assert plant.data.time > 2.9
            plant.reset()
            assert plant.measure().t == plant.data.time == 0.0
