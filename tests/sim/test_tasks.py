"""Tasks and the quality of movement against the healthy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim.tasks import PHASE_SAMPLES, exo_task, healthy_phase_shape


def test_phases_and_targets() -> None:
    pap = exo_task("pick_and_place")
    assert [p.state for p in pap.phases] == ["Q1", "Q2", "Q3"]
    assert pap.joint == "shoulder"
    lam = pap.range_of_motion
    np.testing.assert_allclose(
        pap.phase_targets(0.0), [(0, lam / 2), (lam / 2, -lam / 2), (-lam / 2, lam / 2)]
    )
    ttm = exo_task("table_to_mouth", math.radians(80))
    assert [p.state for p in ttm.phases] == ["Q4", "Q5"] and ttm.joint == "elbow"
    with pytest.raises(ValueError, match="range_of_motion"):
        exo_task("table_to_mouth", 4.0)


def test_healthy_reference_scores_zero_and_stillness_about_half() -> None:
    task = exo_task("table_to_mouth")
    ref = task.reference(0.0)
    assert ref.shape == (2, PHASE_SAMPLES)
    assert task.q_rms([ref[0], ref[1]], 0.0) == pytest.approx(0.0, abs=1e-12)
    still = task.q_rms([np.zeros(50)], 0.0)  # never moved; the second phase never reached
    shape = healthy_phase_shape(1.5)
    assert still == pytest.approx(float(np.sqrt(np.mean(shape**2))), rel=1e-9)


def test_slower_same_shape_is_not_penalised_but_stopping_short_is() -> None:
    task = exo_task("table_to_mouth")
    ref = task.reference(0.0)
    slow = [np.interp(np.linspace(0, 1, 5000), np.linspace(0, 1, PHASE_SAMPLES), r) for r in ref]
    assert task.q_rms(slow, 0.0) < 0.01
    short = [0.6 * ref[0]]  # reached 60 % of the flexion and stopped
    assert task.q_rms(short, 0.0) > 0.3
