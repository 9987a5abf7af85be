"""The pure report builders on hand-made rows: the summary's words per device, FHIR validation
that can fail and a lap's Observations with units, CSV columns per device, and PDFs of both
devices (a circle-tracking session in its own words)."""

from __future__ import annotations

import copy
import math
import subprocess
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from zoneinfo import ZoneInfo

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
from backend.services.glance import session_point

PATIENT = PatientInfo(1, "MRN-1", "E. F.", 1950, "male", 80.0, 175.0, "left", "stroke", 8, "T")
WHEN = datetime(2026, 12, 1, 9, 0, tzinfo=UTC)


def info(**kw: object) -> SessionInfo:
    base = SessionInfo(
        id=7, device="exoskeleton", device_model_version="exo-1", task="table_to_mouth",
        controller="fasf_aan", controller_version="1", params={"tau0": 3.5}, params_hash="h",
        trials_planned=4, status="completed", status_reason=None, sim_profile="P07", seed=0,
        therapist="T", created_at=WHEN, started_at=WHEN, ended_at=WHEN, torque_limit=3.5,
        torque_unit="N·m",
    )  # fmt: skip
    return replace(base, **kw)  # type: ignore[arg-type]


def trial(i: int, fa: float | None, kind: str = "assisted", level: int | None = 2) -> TrialRow:
    return TrialRow(
        id=100 + i, index=i, device="exoskeleton", kind=kind, completed=True, t_start_s=5.0 * i,
        measures=dict(
            index=i, kind=kind, completed=True, completion_time_s=10.0 + i, q_rms=0.3,
            theta_t=0.9, theta_p=0.8, fa=fa, time_level=2, qom_level=2, ranked_level=level,
            tau_aan_nm=0.5, mean_torque_nm=0.6, peak_torque_nm=0.9, torque_pct=17.0,
            assistance_pct=11.3, assistance_nm=0.4,
            mean_torque_trial_nm=0.4, assisted_time_s=8.0, assisted_time_pct=12.0,
        ),
    )  # fmt: skip


def lap(i: int, mae: float, kind: str = "assisted", mode: str = "active") -> TrialRow:
    return TrialRow(
        id=200 + i, index=i, device="end_effector", kind=kind, completed=True, t_start_s=9.0 * i,
        measures=dict(
            index=i, kind=kind, completed=True, lap_time_s=8.5, subject_mode=mode, mae_mm=mae,
            max_deviation_mm=2 * mae, anaf_n=3.25, ataf_n=1.5, mse_mm2=mae * mae, anaf_sq_n2=11.0,
            ataf_sq_n2=2.5, mean_k_ani=400.0, mean_k_ati=0.4, assisted_time_s=8.0,
        ),
    )  # fmt: skip


TRIALS = [trial(1, 2.0, "evaluation", 1), trial(2, 2.5), trial(3, 3.0), trial(4, 3.5, level=3)]
LAPS = [lap(1, 12.0, "unassisted"), lap(2, 9.0), lap(3, 6.0, mode="poor"), lap(4, 5.0)]
EE = info(device="end_effector", task="circle_tracking", controller="motion_trend",
          params={"force_limit_n": 40.0}, torque_limit=40.0, torque_unit="N")  # fmt: skip


def test_summary_in_words() -> None:
    s = summarise(SessionData(PATIENT, info(), TRIALS, previous_mean=2.0, previous_session_id=3))
    assert s.headline is not None and s.headline.name == "fa"
    assert s.mean == pytest.approx(2.75)
    assert s.trend_per_trial == pytest.approx(0.5)
    assert s.mean_share_pct == pytest.approx(11.3)  # the whole trials' help
    assert s.level == 2  # the most frequent ranked level of the assisted trials
    assert s.change_since_previous == pytest.approx(0.75)
    text = " ".join(s.sentences)
    assert "2.75 of 4, rising (better)" in text and "11.3 % of its maximum (3.5 N·m)" in text
    # how long it helped beside how much (a therapist read 70 % of the maximum for a second of
    # a two-and-a-half-minute trial as a lot of help)
    # issue 32: the help over the whole trial first, then how long and how much while it did
    assert (
        "Over each trial as a whole, the device gave on average 11.3 % of its maximum "
        "(3.5 N·m), over 3 assisted trials. It assisted for 12 % of each trial's time on "
        "average, at 17.0 % of the maximum while it did." in text
    ), text
    assert "session 3" in text and "+0.75: an improvement" in text
    # a session that ended early is not compared with the previous one (other trials)
    early = summarise(
        SessionData(PATIENT, info(status="stopped"), TRIALS[:2], previous_mean=2.0,
                    previous_session_id=3)
    )  # fmt: skip
    assert early.change_since_previous is None
    assert "not compared with the previous session of this task (session 3)" in " ".join(
        early.sentences
    )
    flat = summarise(SessionData(PATIENT, info(status="e_stopped"), TRIALS[:1]))
    assert "first scored session" in " ".join(flat.sentences)
    assert "was emergency-stopped after 1 of the 4 planned trials" in " ".join(flat.sentences)
    # stopped while trial 3 was under way: it is the trial the session ended in, not a finished
    # one, and no sentence counts it as finished or as failed
    cut = TrialRow(103, 3, "exoskeleton", "in_progress", None, 15.0, {"index": 3})
    why = "emergency stop by Demo Therapist"  # said as "emergency-stopped by Demo Therapist"
    s = summarise(
        SessionData(PATIENT, info(status="e_stopped", status_reason=why, trials_planned=3),
                    [_done(TRIALS[0], False), TRIALS[1], cut])
    )  # fmt: skip
    text = " ".join(s.sentences)
    assert "1 of 2 trials was not completed (trial 1)." in text, text
    assert (
        "The session was emergency-stopped by Demo Therapist during trial 3 of 3, which was cut "
        "short and not scored: 2 of the 3 planned trials were finished." in text
    ), text
    assert "3 of 3" not in text.replace("trial 3 of 3", "")


def _done(t: TrialRow, completed: bool) -> TrialRow:
    return replace(t, completed=completed, measures={**t.measures, "completed": completed})


def test_failed_trials_and_a_fail_complete_cycle_are_named_in_words() -> None:
    """Seed 1's severe pattern (DEMO-P12): FA 1.44, 0.0, 1.44, 0.0 ... with the assistance
    alternating. The summary says which trials failed and that the results alternate."""
    fas = [0.0, 1.44, 0.0, 1.44, 0.0, 1.44]
    rows = [
        _done(trial(i, fa, "evaluation" if i == 1 else "assisted"), fa > 0)
        for i, fa in enumerate(fas, start=1)
    ]
    s = summarise(SessionData(PATIENT, info(trials_planned=6), rows))
    assert s.failed == (1, 3, 5) and s.alternating
    text = " ".join(s.sentences)
    assert "3 of 6 trials were not completed (trials 1, 3 and 5)." in text
    assert "The assisted trials failed and completed by turns (4 changes over 5" in text
    assert "functional ability 1.44, 0.00, 1.44, 0.00, 1.44" in text
    assert "did not settle" in text
    # a score that swings by more than a quarter of its scale, every trial completed
    swing = [trial(i, fa) for i, fa in enumerate([2.2, 3.7, 0.4, 2.3, 3.8, 0.3], start=1)]
    s = summarise(SessionData(PATIENT, info(trials_planned=6), swing))
    assert s.alternating and s.failed == ()
    assert "swung up and down from one trial to the next" in " ".join(s.sentences)
    # progress that settles is not a pattern, one failure is only named
    steady = [trial(i, fa) for i, fa in enumerate([1.0, 1.8, 2.5, 3.1, 3.4, 3.5], start=1)]
    steady[2] = _done(steady[2], False)
    s = summarise(SessionData(PATIENT, info(trials_planned=6), steady))
    assert not s.alternating and s.failed == (3,)
    text = " ".join(s.sentences)
    assert "1 of 6 trials was not completed (trial 3)." in text and "settle" not in text
    # the patient page and the list flag the same sessions (the glance's session point)
    for trials, flagged in ((rows, True), (swing, True), (steady, False)):
        assert session_point(_head(), trials).swinging is flagged


def _head() -> Any:
    return SimpleNamespace(
        id=1, patient_id=1, device="exoskeleton", task="table_to_mouth", status="completed",
        trials=6, started_at=WHEN, created_at=WHEN,
    )  # fmt: skip


def test_summary_of_laps_in_their_own_words() -> None:
    s = summarise(SessionData(PATIENT, EE, LAPS, previous_mean=12.0, previous_session_id=5))
    assert s.headline is not None and s.headline.name == "mae_mm"
    assert s.mean == pytest.approx(8.0) and s.mean_share_pct is None and s.level is None
    text = " ".join(s.sentences)
    assert "Mean mean distance from the path" not in text
    assert "over 4 scored laps was 8.0 mm, falling (better)" in text
    assert "mean guiding force 3.25 N" in text and "mean pushing force 1.50 N" in text
    assert "-4.00 mm: an improvement" in text  # a smaller distance from the path is better
    assert "By kind: 6.7 mm (assisted); 12.0 mm (unassisted)." in text
    assert (
        "By how the simulated patient moved: 8.7 mm (moved well); 6.0 mm (strayed from the path)."
        in text
    ), text
    for word in ("FA", "functional ability", "ARAT", "evaluation", "trial"):
        assert word not in text, word


def _fa_observation(bundle: dict[str, Any]) -> dict[str, Any]:
    return next(
        e["resource"]
        for e in bundle["entry"]
        if e["resource"].get("valueQuantity", {}).get("unit") == "{score}"
    )


def test_every_declared_measure_unit_has_its_ucum_unit() -> None:
    """A measure added with a unit FHIR cannot say fails here, not as a 500 on an export."""
    from backend.devices.registry import devices
    from backend.reports.fhir import ucum

    for spec in devices():
        for m in spec.measures:
            if m.type in ("float", "int"):
                assert ucum(m.info.unit), (spec.kind, m.name, m.info.unit)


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


def test_fhir_lap_observations_carry_ucum_units() -> None:
    bundle = fhir.patient_bundle(PatientProgress(PATIENT, [SessionData(PATIENT, EE, LAPS)]))
    fhir.validate_bundle(bundle)
    obs = [
        e["resource"]
        for e in bundle["entry"]
        if e["resource"]["resourceType"] == "Observation"
        and e["resource"]["code"]["coding"][0]["system"] == fhir.CODE_SYSTEM
    ]
    assert len(obs) == 4
    o = obs[1]
    assert o["code"]["coding"][0]["code"] == "mae-mm"
    assert o["code"]["text"] == "Mean distance from the path of lap 2 (assisted)"
    assert o["valueQuantity"] == {
        "value": 9.0, "unit": "mm", "system": "http://unitsofmeasure.org", "code": "mm"
    }  # fmt: skip
    comp = {c["code"]["coding"][0]["code"]: c for c in o["component"]}
    assert comp["anaf-n"]["valueQuantity"]["value"] == 3.25
    assert comp["anaf-n"]["valueQuantity"]["code"] == "N"
    assert comp["ataf-n"]["valueQuantity"]["code"] == "N"
    assert comp["max-deviation-mm"]["valueQuantity"]["code"] == "mm"
    assert comp["mse-mm2"]["valueQuantity"]["code"] == "mm2"
    assert comp["lap-time-s"]["valueQuantity"]["code"] == "s"
    assert not {"fa-score", "theta-t", "tau-aan", "q-rms"} & set(comp)
    (cs,) = [
        e["resource"] for e in bundle["entry"] if e["resource"]["resourceType"] == "CodeSystem"
    ]
    known = {c["code"] for c in cs["concept"]}
    assert set(comp) | {"mae-mm"} <= known


def test_trials_csv_headers_carry_units() -> None:
    head = tables.trials_csv(TRIALS, 7, "exoskeleton").decode().splitlines()[0].split(",")
    assert head[:4] == ["session_id", "trial_id", "index", "kind"]
    assert "completion_time_s [s]" in head and "torque_pct [% of max]" in head
    assert "fa [0-4]" in head and "tau_aan_nm [N.m]" in head


def test_trials_csv_values_carry_no_float_noise() -> None:
    """Issue 32: each measure to its declared precision and three decimals more (a trial's
    tiny torque of 2.297e-18 N·m is 0; 46.37099999998263 % is 46.371), a whole number as it is."""
    noisy = replace(
        TRIALS[0],
        measures={
            **TRIALS[0].measures,
            "mean_torque_trial_nm": 2.297e-18,  # ".2f"
            "assisted_time_pct": 46.37099999998263,  # ".0f"
            "q_rms": -1e-12,  # ".3f": not "-0.0"
            "completion_time_s": 12.345678901,  # ".1f"
        },
    )
    head, row = tables.trials_csv([noisy], 7, "exoskeleton").decode().splitlines()
    values = dict(zip(head.split(","), row.split(","), strict=True))
    assert values["mean_torque_trial_nm [N.m]"] == "0.0"
    assert values["assisted_time_pct [% of trial]"] == "46.371"
    assert values["q_rms"] == "0.0"
    assert values["completion_time_s [s]"] == "12.3457"
    assert values["index"] == "1" and values["completed"] == "true"
    numbers = [v for v in values.values() if v.replace(".", "").replace("-", "").isdigit()]
    assert len(numbers) > 10
    for v in numbers:
        assert len(v.split(".")[-1]) <= 6, v  # no digits beyond the declared ones and 3 more
    assert not any("e-" in v for v in values.values() if v[:1].isdigit())


def test_trials_csv_of_laps_has_the_laps_columns() -> None:
    rows = tables.trials_csv(LAPS, 8, "end_effector").decode().splitlines()
    head = rows[0].split(",")
    assert head[:5] == ["session_id", "trial_id", "index", "kind", "completed"]
    for h in ("lap_time_s [s]", "subject_mode", "mae_mm [mm]", "max_deviation_mm [mm]"):
        assert h in head, h
    assert "anaf_n [N]" in head and "ataf_n [N]" in head and "mse_mm2 [mm^2]" in head
    assert not {"fa [0-4]", "completion_time_s [s]", "tau_aan_nm [N.m]"} & set(head)
    assert rows[1].split(",")[:5] == ["8", "201", "1", "unassisted", "true"]
    assert len(rows) == 5


def _pdf_text(tmp_path: Path, body: bytes, name: str) -> str:
    """The PDF's text, its words separated by single spaces (a line's wrap is not a word's)."""
    (tmp_path / name).write_bytes(body)
    text = subprocess.run(
        ["pdftotext", str(tmp_path / name), "-"], capture_output=True, text=True, check=True
    ).stdout
    return " ".join(text.split())


def test_end_effector_session_pdf(tmp_path: Path) -> None:
    text = _pdf_text(tmp_path, pdf.session_report(SessionData(PATIENT, EE, LAPS), UTC), "ee.pdf")
    assert "MRN-1" in text and "Circle tracking" in text and "End effector" in text
    assert "circle_tracking" not in text and "motion_trend" not in text  # words, not codes
    for words in ("Laps", "Lap time", "How the simulated patient moved", "Mean distance from"):
        assert words in text, words
    assert "Mean guiding force" in text and "Across laps" in text
    assert "Subject behaviour" not in text and "slacking" not in text  # a clinician's words
    for words in ("evaluation", "FA", "Functional ability", "tau_AAN", "Trial 1"):
        assert words not in text, words
    assert "A representative lap" not in text  # no signals were given


def test_exoskeleton_session_pdf(tmp_path: Path) -> None:
    text = _pdf_text(
        tmp_path, pdf.session_report(SessionData(PATIENT, info(), TRIALS), UTC), "x.pdf"
    )
    assert "Functional ability" in text and "Across trials" in text and "2.50" in text
    assert "Lap" not in text and "How the simulated patient moved" not in text
    # the research detail is an appendix after the signed report, not on its first page
    (tmp_path / "x.pdf").write_bytes(pdf.session_report(SessionData(PATIENT, info(), TRIALS), UTC))
    first = subprocess.run(
        ["pdftotext", "-l", "1", str(tmp_path / "x.pdf"), "-"], capture_output=True, text=True
    ).stdout
    assert "Research settings" not in first and "Movement error" not in first
    appendix = text.split("Appendix: research detail", 1)
    assert len(appendix) == 2 and "Movement error" in appendix[1]
    assert "Research settings" in appendix[1] and "signature" not in appendix[1]


def test_the_pdfs_times_are_the_clinics_in_its_time_zone(tmp_path: Path) -> None:
    paris, honolulu = ZoneInfo("Europe/Paris"), ZoneInfo("Pacific/Honolulu")
    # 09:00 UTC on 1 Dec 2026: 10:00 in Paris; 23:00 the day before in Honolulu
    text = _pdf_text(tmp_path, pdf.session_report(SessionData(PATIENT, info(), TRIALS), paris), "p")
    assert "Session date 1 Dec 2026, 10:00 CET" in text and "UTC" not in text
    text = _pdf_text(
        tmp_path, pdf.session_report(SessionData(PATIENT, info(), TRIALS), honolulu), "h"
    )
    assert "Session date 30 Nov 2026, 23:00 HST" in text
    body = pdf.patient_report(
        PatientProgress(PATIENT, [SessionData(PATIENT, info(), TRIALS)]), paris
    )
    assert "1 Dec 2026, 10:00 CET" in _pdf_text(tmp_path, body, "q")


def test_patient_pdf_of_both_devices(tmp_path: Path) -> None:
    sessions = [SessionData(PATIENT, info(), TRIALS), SessionData(PATIENT, replace(EE, id=8), LAPS)]
    body = pdf.patient_report(PatientProgress(PATIENT, sessions), UTC)
    text = " ".join(_pdf_text(tmp_path, body, "p.pdf").split())  # a cell wraps its words
    assert "Functional ability: 2.75 of 4" in text and "Mean distance from the path: 8.0 mm" in text
    assert "of 4 finished laps" in text and "of 4 finished trials" in text


def test_a_lap_plot_shows_a_hand_under_the_circle_as_off_the_path() -> None:
    """Issue 32, point 6: a hand on the circle seen from above but 60 mm under its plane is 60
    mm from the path; the lap plot has what it needs to show it (the hand's height and its
    distance), and draws it."""
    from backend.devices.registry import device
    from backend.reports.data import TrialSignals
    from backend.reports.profiles import report_of
    from backend.sim.tasks import CIRCLE_CENTER, CIRCLE_RADIUS

    assert {"z", "d"} <= set(device("end_effector").report.signals)
    cx, cy, cz = CIRCLE_CENTER
    angles = [2 * 3.14159 * i / 200 for i in range(201)]
    sig = TrialSignals(
        trial_index=5,
        kind="assisted",
        columns={
            "t": [i * 0.03 for i in range(201)],
            "x": [cx + CIRCLE_RADIUS * math.cos(a) for a in angles],
            "y": [cy + CIRCLE_RADIUS * math.sin(a) for a in angles],
            "z": [cz - 0.060] * 201,
            "d": [0.060] * 201,
            "f_an": [15.0] * 201,
            "f_at": [0.0] * 201,
        },
        units={"f_an": "N", "f_at": "N"},
        why="",
    )
    plot = report_of("end_effector").trial_plot
    assert plot is not None
    png = plot(sig)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
