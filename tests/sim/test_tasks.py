"""Tasks and the quality of movement against the healthy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.sim.tasks import (
    PHASE_SAMPLES,
    exo_task,
    healthy_crossing_time,
    healthy_phase_shape,
    healthy_progress,
)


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


def test_normalised_time_base() -> None:
    task = exo_task("table_to_mouth")
    ref = task.reference(0.0)
    assert ref.shape == (2, PHASE_SAMPLES)
    nt = "normalised"
    assert task.q_rms([ref[0], ref[1]], time_base=nt) == pytest.approx(0.0, abs=1e-12)
    still = task.q_rms([np.zeros(50)], time_base=nt)  # never moved; phase 2 never reached
    shape = healthy_phase_shape(1.5)
    assert still == pytest.approx(float(np.sqrt(np.mean(shape**2))), rel=1e-9)
    # a slower movement of the same shape is not penalised, stopping short is
    slow = [np.interp(np.linspace(0, 1, 5000), np.linspace(0, 1, PHASE_SAMPLES), r) for r in ref]
    assert task.q_rms(slow, time_base=nt) < 0.01
    assert task.q_rms([0.6 * ref[0]], time_base=nt) > 0.3


def healthy_trajectory(lam: float, direction: int, slow: float = 1.0) -> np.ndarray:
    t_end = healthy_crossing_time(1.5 * slow, 0.25 * slow)
    t = np.arange(0.0, t_end, 0.001)
    return direction * lam * healthy_progress(t, 1.5 * slow, 0.25 * slow)


def test_absolute_time_base() -> None:
    task = exo_task("table_to_mouth")
    lam = task.range_of_motion
    up = healthy_trajectory(lam, +1)
    down = lam + healthy_trajectory(lam, -1)
    assert task.q_rms([up, down]) == pytest.approx(0.0, abs=0.01)  # absolute is the default
    # ten times slower: a large error on absolute time (the paper's reading)
    slow_up = healthy_trajectory(lam, +1, slow=10.0)
    slow_down = lam + healthy_trajectory(lam, -1, slow=10.0)
    assert task.q_rms([slow_up, slow_down]) > 0.5
    # a phase never reached counts as the whole range missed
    assert task.q_rms([up]) == pytest.approx(math.sqrt(0.5), abs=0.01)
    with pytest.raises(ValueError, match="qom_time_base"):
        task.q_rms([up], time_base="weekly")
