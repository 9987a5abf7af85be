"""The virtual patients respond to assistance gradually (issue 19, point 1).

A sweep of constant assistance, 0 to 3.5 N·m, for a patient of each impairment class on both
tasks, in the real simulator: completion time falls and FA rises with the torque, without the
jumps of a threshold (the largest step between neighbouring torques is bounded).
"""

from __future__ import annotations

import itertools
import math

import pytest

from backend.sim.response import assistance_sweep

TORQUES = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
#: one patient of each class, and the largest FA step from one torque to the next (0.5 N·m
#: more). The able classes respond gradually. For the weakest the device's own torque decides
#: whether the forearm rises at all (their strength is a third to a half of its weight), so
#: their result turns over within about 0.5 N·m of the torque that lifts it: bounded, and
#: below the earlier model's jumps (3.4-3.7 from failure to near-healthy).
MAX_FA_STEP = {"P01": 0.6, "P07": 0.6, "P02": 2.2, "P05": 3.0}
#: FA may dip this much where more torque than the patient can brake speeds a phase past the
#: healthy pace (the quality of movement counts a lead on the healthy movement as deviation)
FA_DIP = 0.6
#: completion time may rise this much (s) from one torque to the next (motor noise)
TIME_RISE_S = 1.0


@pytest.mark.parametrize("task", ["pick_and_place", "table_to_mouth"])
@pytest.mark.parametrize("patient", list(MAX_FA_STEP))
def test_completion_time_and_fa_change_smoothly_with_the_assistance(
    task: str, patient: str
) -> None:
    points = assistance_sweep(task, patient, TORQUES)
    # a trial that failed took forever: it ended at a phase's limit, it did not finish then
    times = [p.completion_time_s if p.completed else math.inf for p in points]
    fas = [p.fa for p in points]
    steps = [b - a for a, b in itertools.pairwise(fas)]
    assert max(abs(s) for s in steps) <= MAX_FA_STEP[patient], (patient, task, fas)
    assert min(steps) >= -FA_DIP, (patient, task, fas)
    rises = [b - a for a, b in itertools.pairwise(times) if math.isfinite(a)]
    assert not rises or max(rises) <= TIME_RISE_S, (patient, task, times)
    # and the help matters: full assistance beats none
    assert fas[-1] > fas[0] and times[-1] < times[0], (patient, task, fas, times)
