"""The pure report builders on hand-made rows: the summary's words, FHIR validation that can
fail, CSV units, and a PDF of an end-effector session (no torque trial)."""

from __future__ import annotations

import copy
import subprocess
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from backend.reports import fhir, pdf, tables
from backend.reports.data import (
    PatientInfo,
    PatientProgress,
    SessionData,
    SessionInfo,
    TrialRow,
)
from backend.reports.summary import summarise

PATIENT = PatientInfo(1, "MRN-1", "E. F.", 1950, "male", 80.0, 175.0, "left", "stroke", 8, "T")
WHEN = datetime(2026, 12, 1, 9, 0, tzinfo=UTC)


def info(**kw: object) -> SessionInfo:
    base = SessionInfo(
        id=7, device="exoskeleton", device_model_version="exo-1", task="table_to_mouth",
        controller="fasf_aan", controller_version="1", params={"tau0": 3.5}, params_hash="h",
        trials_planned=4, status="completed", status_reason=None, sim_profile="P07", seed=0,
        therapist="T", created_at=WHEN, started_at=WHEN, ended_at=WHEN, torque_limit=3.5,
        torque_unit="N.m",
    )  # fmt: skip
    return replace(base, **kw)  # type: ignore[arg-type]


def trial(i: int, fa: float | None, kind: str = "assisted", level: int | None = 2) -> TrialRow:
    return TrialRow(
        id=100 + i, index=i, kind=kind, completed=True, completion_time_s=10.0 + i, q_rms=0.3,
        theta_t=0.9, theta_p=0.8, fa=fa, time_level=2, qom_level=2, ranked_level=level,
        tau_aan_nm=0.5, mean_torque_nm=0.6, peak_torque_nm=0.9, torque_pct=17.0,
        t_start_s=5.0 * i,
    )  # fmt: skip


TRIALS = [trial(1, 2.0, "evaluation", 1), trial(2, 2.5), trial(3, 3.0), trial(4, 3.5, level=3)]


def test_summary_in_words() -> None:
    s = summarise(SessionData(PATIENT, info(), TRIALS, previous_mean_fa=2.0, previous_session_id=3))
    assert s.mean_fa == pytest.approx(2.75)
    assert s.fa_trend_per_trial == pytest.approx(0.5)
    assert s.mean_torque_pct == pytest.approx(17.0)
    assert s.level == 2  # the most frequent ranked level of the assisted trials
    assert s.change_since_previous == pytest.approx(0.75)
    text = " ".join(s.sentences)
    assert "2.75 of 4, rising" in text and "17.0 % of its maximum (3.5 N.m)" in text
    assert "session 3" in text and "+0.75: an improvement" in text
    flat = summarise(SessionData(PATIENT, info(status="e_stopped"), TRIALS[:1]))
    assert "first scored session" in " ".join(flat.sentences)
    assert "ended e-stopped after 1 of 4 trials" in " ".join(flat.sentences)


def _fa_observation(bundle: dict[str, Any]) -> dict[str, Any]:
    return next(
        e["resource"]
        for e in bundle["entry"]
        if e["resource"].get("valueQuantity", {}).get("unit") == "{score}"
    )


def test_fhir_validation_is_real() -> None:
    bundle = fhir.patient_bundle(PatientProgress(PATIENT, [SessionData(PATIENT, info(), TRIALS)]))
    fhir.validate_bundle(bundle)
    bad = copy.deepcopy(bundle)
    bad["entry"][0]["resource"]["gender"] = "robot"  # not in the AdministrativeGender codes
    with pytest.raises(ValueError, match=r"Patient\.gender"):
        fhir.validate_bundle(bad)
    bad = copy.deepcopy(bundle)
    _fa_observation(bad)["status"] = "finished"  # not an ObservationStatus
    with pytest.raises(ValueError, match=r"Observation\.status"):
        fhir.validate_bundle(bad)
    bad = copy.deepcopy(bundle)
    _fa_observation(bad).pop("status")  # required 1..1: fhir.resources refuses it
    with pytest.raises(ValidationError):
        fhir.validate_bundle(bad)
    bad = copy.deepcopy(bundle)
    _fa_observation(bad)["valueQuantity"]["value"] = "high"  # not a decimal
    with pytest.raises(ValidationError):
        fhir.validate_bundle(bad)
    # a trial without FA (not scored) has no Observation
    unscored = fhir.patient_bundle(
        PatientProgress(PATIENT, [SessionData(PATIENT, info(), [trial(1, None)])])
    )
    kinds = [e["resource"]["resourceType"] for e in unscored["entry"]]
    assert kinds.count("Observation") == 2  # weight and height only


def test_trials_csv_headers_carry_units() -> None:
    head = tables.trials_csv(TRIALS, 7).decode().splitlines()[0].split(",")
    assert head[:4] == ["session_id", "trial_id", "index", "kind"]
    assert "completion_time_s [s]" in head and "torque_pct [% of max]" in head


def test_end_effector_session_pdf(tmp_path: Path) -> None:
    ee = info(device="end_effector", task="circle_tracking", controller="motion_trend",
              torque_limit=40.0, torque_unit="N")  # fmt: skip
    body = pdf.session_report(SessionData(PATIENT, ee, TRIALS))
    (tmp_path / "ee.pdf").write_bytes(body)
    text = subprocess.run(
        ["pdftotext", str(tmp_path / "ee.pdf"), "-"], capture_output=True, text=True, check=True
    ).stdout
    assert "MRN-1" in text and "circle_tracking" in text and "40 N" in text
    assert "A representative trial" not in text  # no torque trial on the end effector
