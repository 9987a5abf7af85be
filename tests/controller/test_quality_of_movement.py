"""q_rms, the quality-of-movement input of the FA score (controllers.md section 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.controller.fasf import quality_of_movement


def min_jerk(n: int, amplitude: float) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return amplitude * (10 * s**3 - 15 * s**4 + 6 * s**5)


def test_identical_movement_scores_zero() -> None:
    ref = min_jerk(300, 1.2)
    assert quality_of_movement(ref, ref, 1.2) == pytest.approx(0.0, abs=1e-12)


def test_slowness_is_not_counted_twice() -> None:
    # the same path taken three times slower (three times the samples) is the same shape
    ref = min_jerk(301, 1.2)
    slow = min_jerk(901, 1.2)
    assert quality_of_movement(slow, ref, 1.2) < 1e-4


def test_constant_offset_normalised_by_range() -> None:
    ref = min_jerk(200, 1.0)
    assert quality_of_movement(ref + 0.25, ref, 1.0) == pytest.approx(0.25, rel=1e-9)
    assert quality_of_movement(ref + 0.25, ref, 0.5) == pytest.approx(0.5, rel=1e-9)


def test_incomplete_movement_counts_the_missing_part() -> None:
    ref = min_jerk(200, 1.0)
    stopped = np.minimum(ref, 0.5)  # the patient stops half way and stays there
    q = quality_of_movement(stopped, ref, 1.0)
    exact = math.sqrt(np.mean((np.minimum(min_jerk(201, 1.0), 0.5) - min_jerk(201, 1.0)) ** 2))
    assert q == pytest.approx(exact, rel=1e-3)
    assert q > 0.15


def test_bad_input_refused() -> None:
    with pytest.raises(ValueError, match="range_of_motion"):
        quality_of_movement([0.0, 1.0], [0.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="finite"):
        quality_of_movement([0.0, math.nan], [0.0, 1.0], 1.0)
    with pytest.raises(ValueError, match="reference"):
        quality_of_movement([0.0], [0.0], 1.0)
