"""The quick variants of both studies, with the targets they cover checked (issue 4)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from backend.studies import seed1, seed2
from backend.studies.common import StudyOptions


@pytest.fixture(scope="module")
def seed1_quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("seed1")
    summary = seed1.run_study(out, StudyOptions(quick=True, workers=2, quiet=True))
    return out, summary


@pytest.fixture(scope="module")
def seed2_quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("seed2")
    summary = seed2.run_study(out, StudyOptions(quick=True, workers=2, quiet=True))
    return out, summary


def test_seed1_outputs(seed1_quick: tuple[Path, dict]) -> None:
    out, _summary = seed1_quick
    for name in (
        "report.md",
        "summary.json",
        "trials.csv",
        "fig_fa_vs_rating.png",
        "fig_fa_torque_across_trials_table_to_mouth.png",
        "fig_traces_pick_and_place.png",
    ):
        assert (out / name).stat().st_size > 0, name
    data = json.loads((out / "summary.json").read_text())
    for key in (
        "fa_within_one_level",
        "fa_spearman",
        "severe_torque_pct",
        "mild_torque_pct",
        "inverse_relation_fraction",
        "alternating_pairs_fraction",
    ):
        assert isinstance(data[key], float)
    # Table 8 beside the simulation: the quick study runs one severe and one mild case a task
    rows = data["table8"]
    assert {(r["task"], r["case"]) for r in rows} == {
        ("pick_and_place", "Severe 1"),
        ("pick_and_place", "Mild 1"),
        ("table_to_mouth", "Severe 1"),
        ("table_to_mouth", "Mild 1"),
    }
    for r in rows:
        for key in ("paper_fa", "sim_fa", "paper_torque_pct", "sim_torque_pct"):
            assert isinstance(r[key], float), (key, r)
        assert r["paper_time_s"] > 0 and r["sim_time_s"] > 0
    assert {"alternating_pairs_fraction", "table8_torque_pct", "table8_time_s"} <= set(
        data["targets_met"]
    )
    report = (out / "report.md").read_text()
    assert "75.14-97.14" in report and "2.96 / 0.78" in report
    assert "## Table 8: the case studies, paper beside simulation" in report
    assert "Severe 1 (C1-severe-1-T1)" in report and "Mild 1 (C2-mild-1-T2)" in report


def test_seed1_targets_covered(seed1_quick: tuple[Path, dict]) -> None:
    _, s = seed1_quick
    assert s["fa_within_one_level"] >= 0.90
    assert s["fa_spearman"] >= 0.85
    assert s["mild_torque_pct"] <= 30.0
    assert s["inverse_relation_fraction"] >= 0.80
    assert s["severe_torque_pct"] >= 70.0
    assert s["alternating_pairs_fraction"] <= 0.10


def test_seed2_outputs_and_targets(seed2_quick: tuple[Path, dict]) -> None:
    out, s = seed2_quick
    for name in (
        "report.md",
        "summary.json",
        "laps.csv",
        "fig_metrics_by_mode.png",
        "fig_traces.png",
        "fig_paths.png",
    ):
        assert (out / name).stat().st_size > 0, name
    data = json.loads((out / "summary.json").read_text())
    for key in ("mae_mm", "anaf_n", "ataf_n"):
        assert set(data[key]) == {"active", "poor", "slacking"}
    assert s["anaf_active_vs_poor_reduction_pct"] >= 85.0
    assert s["ataf_active_vs_slacking_reduction_pct"] >= 85.0
    assert s["fall_events"] > 0
    assert s["fall_to_zero_within_0_25s_fraction"] >= 0.90
    assert s["mae_mm"]["active"] < s["mae_mm"]["poor"]


def test_fall_event_detection_on_a_made_up_signal() -> None:
    import numpy as np

    dt = 0.008
    n = 400
    f_ha = np.where(np.arange(n) < 200, 3.0, -5.0)  # away for 1.6 s, then toward the path
    f_an = np.where(np.arange(n) < 210, 4.0, 0.0)  # the field falls 10 frames later
    d = np.full(n, 0.03)
    falls = seed2.normal_fall_events({"f_ha": f_ha, "f_an": f_an, "d": d}, dt=dt)
    assert falls == [pytest.approx(10 * dt)]
    assert seed2.normal_fall_events({"f_ha": f_ha, "f_an": f_an, "d": d * 0.1}, dt=dt) == []
