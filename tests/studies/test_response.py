"""The virtual patients respond to assistance gradually (issue 19, point 1).

A sweep of constant assistance, 0 to 3.5 N·m, for a patient of each impairment class on both
tasks, in the real simulator: completion time falls and FA rises with the torque, without the
jumps of a threshold (the largest step between neighbouring torques is bounded).
"""

from __future__ import annotations

import pytest

from backend.sim.cohort import by_id
from backend.studies.response import (
    FA_DIP,
    MAX_FA_STEP,
    SWEEP_TORQUES,
    TIME_RISE_S,
    ResponsePoint,
    assistance_sweep,
    check_sweep,
)

#: one patient of each class (the full seed-1 study sweeps all fifteen)
PATIENTS = ("P01", "P07", "P02", "P05")


@pytest.mark.parametrize("task", ["pick_and_place", "table_to_mouth"])
@pytest.mark.parametrize("patient", PATIENTS)
def test_completion_time_and_fa_change_smoothly_with_the_assistance(
    task: str, patient: str
) -> None:
    points = assistance_sweep(task, patient, SWEEP_TORQUES)
    rating = by_id(patient).clinical_rating
    assert rating is not None
    check = check_sweep(points, rating)
    shown = [(p.torque_nm, round(p.completion_time_s), round(p.fa, 2)) for p in points]
    assert check.max_fa_step <= MAX_FA_STEP[rating], (patient, task, shown)
    assert check.max_fa_dip <= FA_DIP, (patient, task, shown)
    assert check.max_time_rise_s <= TIME_RISE_S, (patient, task, shown)
    assert check.graded, (patient, task, shown)  # and full assistance beats none


def test_the_check_catches_a_threshold() -> None:
    """The earlier model's jump of a severe patient from failure to near-healthy within
    0.5 N·m (P05 on table-to-mouth: FA 0.01 at 2.0 N·m, 3.66 at 2.5) fails the check."""
    jump = [
        ResponsePoint(0.5 * i, i >= 5, 120.0 if i < 5 else 2.5, 0.9, 0.01 if i < 5 else 3.66)
        for i in range(8)
    ]
    assert not check_sweep(jump, 0).graded
    assert check_sweep(jump, 0).max_fa_step == pytest.approx(3.65)
