"""The virtual patients respond to assistance gradually (issue 19, point 1), and the sweep is a
study of its own (issue 34, point 5: ``reachassist study response``).

``study response --quick``: a sweep of constant assistance, 0 to 3.5 N·m, for a patient of each
impairment class on both tasks, in the real simulator: completion time falls and FA rises with
the torque, without the jumps of a threshold (the largest step between neighbouring torques is
bounded); its report, figures, CSV and summary are written.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from backend.studies import response_study
from backend.studies.response import (
    FA_DIP,
    MAX_FA_STEP,
    SWEEP_TORQUES,
    TIME_RISE_S,
    ResponsePoint,
    check_sweep,
)
from backend.studies.seed1_analysis import TASKS

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """``reachassist study response --quick``, run as a clinic's researcher runs it."""
    out = tmp_path_factory.mktemp("response")
    cmd = [sys.executable, "-m", "backend.cli", "study", "response", "--quick", "--quiet"]
    done = subprocess.run(
        [*cmd, "--workers", "2", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "met" in done.stdout and "response_graded_fraction" in done.stdout
    return out, json.loads((out / "summary.json").read_text())


def test_the_quick_study_sweeps_a_patient_of_each_class_on_both_tasks(
    quick: tuple[Path, dict[str, Any]],
) -> None:
    out, s = quick
    swept = {(r["task"], r["patient"]) for r in s["response_sweep"]}
    assert swept == {(t, p) for t in TASKS for p in response_study.QUICK_PATIENTS}
    assert {r["rating"] for r in s["response_sweep"]} == {0, 1, 2, 3}
    with (out / "sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(swept) * len(SWEEP_TORQUES)
    assert {float(r["torque_nm"]) for r in rows} == set(SWEEP_TORQUES)
    report = (out / "report.md").read_text()
    for task in TASKS:
        name = f"response_{task}.png"
        assert (out / name).stat().st_size > 10_000 and f"]({name})" in report
    assert f"{len(swept)} of {len(swept)} sweeps graded" in report
    assert s["targets_met"] == {"response_graded_fraction": True}


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("patient", response_study.QUICK_PATIENTS)
def test_completion_time_and_fa_change_smoothly_with_the_assistance(
    quick: tuple[Path, dict[str, Any]], task: str, patient: str
) -> None:
    (r,) = [r for r in quick[1]["response_sweep"] if (r["task"], r["patient"]) == (task, patient)]
    points = [ResponsePoint(tau, done, time_s, 0.0, fa) for tau, done, time_s, fa in r["points"]]
    check = check_sweep(points, r["rating"])
    shown = [(p.torque_nm, round(p.completion_time_s), round(p.fa, 2)) for p in points]
    assert [p.torque_nm for p in points] == list(SWEEP_TORQUES)
    assert check.max_fa_step <= MAX_FA_STEP[r["rating"]], (patient, task, shown)
    assert check.max_fa_dip <= FA_DIP, (patient, task, shown)
    assert check.max_time_rise_s <= TIME_RISE_S, (patient, task, shown)
    assert check.graded and r["graded"], (patient, task, shown)  # and full assistance beats none


def test_the_check_catches_a_threshold() -> None:
    """The earlier model's jump of a severe patient from failure to near-healthy within
    0.5 N·m (P05 on table-to-mouth: FA 0.01 at 2.0 N·m, 3.66 at 2.5) fails the check."""
    jump = [
        ResponsePoint(0.5 * i, i >= 5, 120.0 if i < 5 else 2.5, 0.9, 0.01 if i < 5 else 3.66)
        for i in range(8)
    ]
    assert not check_sweep(jump, 0).graded
    assert check_sweep(jump, 0).max_fa_step == pytest.approx(3.65)
