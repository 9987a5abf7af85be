"""Reports and exports through the real app on both databases: the session and patient PDFs
(parsed with pdftotext, rendered with pdftoppm, fonts checked with pdffonts), the trial CSV
(round-trips to the API's numbers, per device), the FHIR Bundle (validated; its values are the
API's, a lap's with its units), and the audit trail with each export's SHA-256. The exoskeleton
sessions play table to mouth; the end-effector session circle tracking."""

from __future__ import annotations

import csv
import hashlib
import io
import subprocess
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend.models import AuditEvent
from backend.reports import tables
from backend.reports.data import columns
from backend.reports.fhir import CODE_SYSTEM, validate_bundle
from backend.reports.tables import header
from tests.api.conftest import Ctx, app_context
from tests.api.helpers import PATIENT, body, wait_for
from tests.databases import fresh_database


def run(*cmd: str) -> str:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"{cmd[0]} failed: {r.stderr}"
    return r.stdout


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def shared(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Ctx]:
    """One app and database of each kind for the module's exports of finished sessions: the
    tests that use it only read, so their sessions are run once (each test ran its own: ~100 s
    of the suite). A test that stores something uses ``ctx``, its own app and database."""
    tmp = tmp_path_factory.mktemp("reports")
    with (
        fresh_database(request.param, tmp) as url,
        app_context(url, tmp, tmp_path_factory.getbasetemp()) as ctx,
    ):
        yield ctx


@pytest.fixture(scope="module")
def done(shared: Ctx) -> tuple[Ctx, list[int]]:
    """Two finished table-to-mouth sessions of the patient (the second is compared with the
    first) and one assessment."""
    ctx = shared
    c, h, pid = ctx
    sids = []
    for seed in (0, 1):
        sid = c.post(
            "/api/v1/sessions",
            json=body(pid, trials=3, seed=seed, sim_profile="P01"),
            headers=h["t1"],
        ).json()["id"]
        assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
        wait_for(c, h["t1"], sid, {"completed"})
        sids.append(sid)
    r = c.post(
        f"/api/v1/patients/{pid}/assessments",
        json={"instrument": "ARAT", "score": 33, "assessed_at": "2026-11-02T10:00:00Z"},
        headers=h["t1"],
    )
    assert r.status_code == 201, r.text
    return ctx, sids


@pytest.fixture(scope="module")
def laps(shared: Ctx) -> tuple[Ctx, int]:
    """A finished circle-tracking session (three laps of the motion-trend field) of a patient
    of its own, so that ``done``'s patient keeps exactly its two sessions."""
    c, h, _ = shared
    r = c.post("/api/v1/patients", json={**PATIENT, "mrn": "LAPS-0001"}, headers=h["t1"])
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    ctx = (c, h, pid)
    sid = c.post(
        "/api/v1/sessions",
        json=body(
            pid,
            device="end_effector",
            task="circle_tracking",
            controller="motion_trend",
            trials=3,
            sim_profile="S01",
        ),
        headers=h["t1"],
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    wait_for(c, h["t1"], sid, {"completed"})
    return ctx, sid


def audited_sha(c: TestClient, resource_type: str, resource_id: str, fmt: str) -> str:
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        rows = db.scalars(
            select(AuditEvent)
            .where(
                AuditEvent.action == "export",
                AuditEvent.resource_type == resource_type,
                AuditEvent.resource_id == resource_id,
            )
            .order_by(AuditEvent.id)
        ).all()
    mine = [r for r in rows if (r.detail or {}).get("format") == fmt]
    assert mine, f"no audit row for the {fmt} export of {resource_type} {resource_id}"
    assert mine[-1].outcome == "ok" and mine[-1].user_id is not None
    return str(mine[-1].detail["sha256"])


def check_sha(c: TestClient, r: Any, resource_type: str, resource_id: str, fmt: str) -> None:
    digest = hashlib.sha256(r.content).hexdigest()
    assert r.headers["x-content-sha256"] == digest
    assert audited_sha(c, resource_type, resource_id, fmt) == digest


def test_session_report_pdf(done: tuple[Ctx, list[int]], tmp_path: Path) -> None:
    (c, h, _), sids = done
    sid = sids[1]
    r = c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t1"])
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf"
    assert r.content.startswith(b"%PDF-")
    check_sha(c, r, "session", str(sid), "pdf")
    path = tmp_path / "report.pdf"
    path.write_bytes(r.content)
    text = run("pdftotext", "-layout", str(path), "-")
    trials = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    assert str(PATIENT["mrn"]) in text and str(PATIENT["display_name"]) in text
    for t in trials:
        assert f"{t['fa']:.2f}" in text, f"trial {t['index']}'s FA {t['fa']:.2f} not in the PDF"
    settings = "Maximum assistance: 3.5 N·m"  # the settings in words, not their names
    for words in ("FASF-AAN", "Table to mouth", "Exoskeleton", settings, "signature", "Summary"):
        assert words in text, words
    assert "tau0" not in text and "0.698131700798" not in text
    assert "Mean functional ability" in text and "Since the previous session" in text
    assert "A representative trial" in text
    pages = int(
        next(
            line for line in run("pdfinfo", str(path)).splitlines() if line.startswith("Pages:")
        ).split()[1]
    )
    assert f"Page 1 of {pages}" in text and f"Page {pages} of {pages}" in text
    info = run("pdfinfo", str(path))
    assert "(A4)" in info, info
    fonts = run("pdffonts", str(path)).splitlines()[2:]
    assert fonts and all(line.split()[-5] == "yes" for line in fonts), "a font is not embedded"
    run("pdftoppm", "-png", "-r", "60", str(path), str(tmp_path / "page"))
    pngs = sorted(tmp_path.glob("page-*.png"))
    assert len(pngs) == pages and all(p.stat().st_size > 5_000 for p in pngs)


def test_the_summary_in_words_is_the_pdfs_and_its_reading_is_audited(
    done: tuple[Ctx, list[int]], tmp_path: Path
) -> None:
    (c, h, _), sids = done
    sid = sids[1]
    r = c.get(f"/api/v1/sessions/{sid}/summary", headers=h["t1"])
    assert r.status_code == 200, r.text
    sm = r.json()
    assert sm["session_id"] == sid and sm["headline"] == "Functional ability"
    assert sm["failed_trials"] == [] and sm["alternating"] is False
    first = "Mean functional ability over 3 scored trials"
    assert any(x.startswith(first) for x in sm["sentences"])
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        ev = db.scalars(
            select(AuditEvent)
            .where(AuditEvent.resource_type == "session", AuditEvent.resource_id == str(sid))
            .order_by(AuditEvent.id.desc())
        ).first()
    assert ev is not None and ev.action == "read"
    pdf_path = tmp_path / "r.pdf"
    pdf_path.write_bytes(c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t1"]).content)
    text = " ".join(run("pdftotext", str(pdf_path), "-").split())
    for sentence in sm["sentences"]:
        assert sentence in text, sentence  # the same words on the web page and in the PDF
    assert c.get(f"/api/v1/sessions/{sid}/summary").status_code == 401
    assert c.get(f"/api/v1/sessions/{sid}/summary", headers=h["t2"]).status_code == 404


def test_patient_report_pdf(done: tuple[Ctx, list[int]], tmp_path: Path) -> None:
    (c, h, pid), sids = done
    r = c.get(f"/api/v1/patients/{pid}/report.pdf", headers=h["t1"])
    assert r.status_code == 200 and r.content.startswith(b"%PDF-")
    check_sha(c, r, "patient", str(pid), "pdf")
    path = tmp_path / "progress.pdf"
    path.write_bytes(r.content)
    text = run("pdftotext", "-layout", str(path), "-")
    assert str(PATIENT["mrn"]) in text and "Progress" in text
    assert "ARAT" in text and "33" in text
    for sid in sids:
        assert str(sid) in text
    run("pdftoppm", "-png", "-r", "50", str(path), str(tmp_path / "p"))
    assert list(tmp_path.glob("p-*.png"))


def test_trials_csv_round_trips_to_the_api(done: tuple[Ctx, list[int]]) -> None:
    (c, h, _), sids = done
    sid = sids[0]
    r = c.get(f"/api/v1/sessions/{sid}/trials.csv", headers=h["t1"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    check_sha(c, r, "session", str(sid), "csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    api = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    assert len(rows) == len(api) == 3
    # the API's field names, each with its unit
    assert {"completion_time_s [s]", "tau_aan_nm [N.m]", "fa [0-4]", "kind"} <= set(rows[0])
    assert_rows_are_the_apis(rows, api, "exoskeleton")


def assert_rows_are_the_apis(
    rows: list[dict[str, str]], api: list[dict[str, Any]], device: str
) -> None:
    """Every column of the device's result class, each cell the API's value: exactly, to the
    measure's declared precision and EXTRA_DECIMALS more (issue 32: no float noise)."""
    cols = columns(device)
    assert list(rows[0]) == ["session_id", "trial_id", *(header(c.name, c.unit) for c in cols)]
    for row, t in zip(rows, api, strict=True):
        assert int(row["trial_id"]) == t["id"]
        for col in cols:
            cell, want = row[header(col.name, col.unit)], t[col.name]
            if want is None:
                assert cell == ""
            elif isinstance(want, bool):
                assert cell == ("true" if want else "false")
            elif isinstance(want, float):
                shown = tables._decimals(col.fmt)
                kept = want if shown is None else round(want, shown + tables.EXTRA_DECIMALS)
                assert float(cell) == kept, (col.name, cell, want)
                assert abs(float(cell) - want) <= 10.0 ** -(shown or 0) / 1000, (col.name, cell)
            else:
                assert cell == str(want)


def test_trials_csv_of_a_circle_session_has_the_laps_columns(laps: tuple[Ctx, int]) -> None:
    (c, h, _), sid = laps
    r = c.get(f"/api/v1/sessions/{sid}/trials.csv", headers=h["t1"])
    assert r.status_code == 200
    rows = list(csv.DictReader(io.StringIO(r.text)))
    api = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    assert len(rows) == len(api) == 3 and {t["device"] for t in api} == {"end_effector"}
    want = {"lap_time_s [s]", "subject_mode", "mae_mm [mm]", "anaf_n [N]", "ataf_n [N]"}
    assert want <= set(rows[0])
    assert not {"fa [0-4]", "completion_time_s [s]", "q_rms", "tau_aan_nm [N.m]"} & set(rows[0])
    assert_rows_are_the_apis(rows, api, "end_effector")


def test_session_report_pdf_of_a_circle_session(laps: tuple[Ctx, int], tmp_path: Path) -> None:
    (c, h, _), sid = laps
    r = c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t1"])
    assert r.status_code == 200 and r.content.startswith(b"%PDF-")
    path = tmp_path / "laps.pdf"
    path.write_bytes(r.content)
    text = run("pdftotext", "-layout", str(path), "-")
    flat = " ".join(text.split())
    for words in ("Circle tracking", "End effector", "Laps", "Lap time", "How the simulated"):
        assert words in flat, words
    assert "Mean distance from the path" in flat and "Mean guiding force" in flat
    assert "A representative lap" in flat and "Across laps" in flat
    for words in ("evaluation", "Functional ability", "tau_AAN", "Trial 1", " FA "):
        assert words not in flat, words
    for t in c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json():
        assert f"{t['mae_mm']:.1f}" in text, t
    run("pdftoppm", "-png", "-r", "60", str(path), str(tmp_path / "lap"))
    assert all(p.stat().st_size > 5_000 for p in tmp_path.glob("lap-*.png"))


def test_fhir_of_a_circle_session_has_lap_observations_with_units(laps: tuple[Ctx, int]) -> None:
    (c, h, pid), sid = laps
    bundle = c.get(f"/api/v1/patients/{pid}/fhir", headers=h["t1"]).json()
    validate_bundle(bundle)
    obs = {
        o["identifier"][0]["value"]: o
        for o in (e["resource"] for e in bundle["entry"])
        if o["resourceType"] == "Observation" and o["code"]["coding"][0]["system"] == CODE_SYSTEM
    }
    api = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    assert len(obs) == len(api) == 3
    ucum = "http://unitsofmeasure.org"
    for t in api:
        o = obs[str(t["id"])]
        assert o["code"]["coding"][0]["code"] == "mae-mm"
        assert o["valueQuantity"] == {
            "value": t["mae_mm"],
            "unit": "mm",
            "system": ucum,
            "code": "mm",
        }
        comp = {x["code"]["coding"][0]["code"]: x["valueQuantity"] for x in o["component"]}
        assert comp["anaf-n"] == {"value": t["anaf_n"], "unit": "N", "system": ucum, "code": "N"}
        assert comp["ataf-n"] == {"value": t["ataf_n"], "unit": "N", "system": ucum, "code": "N"}
        assert comp["max-deviation-mm"]["code"] == "mm" and comp["lap-time-s"]["code"] == "s"
        assert "fa-score" not in comp and "theta-t" not in comp


def test_signal_exports_are_audited_with_their_sha256(done: tuple[Ctx, list[int]]) -> None:
    (c, h, _), sids = done
    tid = c.get(f"/api/v1/sessions/{sids[0]}/trials", headers=h["t1"]).json()[0]["id"]
    for fmt in ("json", "csv", "parquet"):
        r = c.get(f"/api/v1/trials/{tid}/signals", params={"format": fmt}, headers=h["t1"])
        assert r.status_code == 200
        check_sha(c, r, "signals", str(tid), fmt)
    r = c.get(f"/api/v1/trials/{tid}/signals", params={"format": "csv"}, headers=h["t1"])
    assert r.text.splitlines()[0].startswith("t [s],")


def test_fhir_bundle_validates_and_holds_the_apis_values(done: tuple[Ctx, list[int]]) -> None:
    (c, h, pid), sids = done
    r = c.get(f"/api/v1/patients/{pid}/fhir", headers=h["t1"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/fhir+json")
    check_sha(c, r, "patient", str(pid), "fhir")
    bundle = r.json()
    validate_bundle(bundle)
    assert bundle["resourceType"] == "Bundle" and bundle["type"] == "collection"
    by_type: dict[str, list[dict[str, Any]]] = {}
    for e in bundle["entry"]:
        assert e["fullUrl"].startswith("urn:uuid:")
        by_type.setdefault(e["resource"]["resourceType"], []).append(e["resource"])
    (patient,) = by_type["Patient"]
    assert patient["identifier"][0]["value"] == PATIENT["mrn"] and patient["gender"] == "female"
    assert len(by_type["Device"]) == 1 and len(by_type["Procedure"]) == 2
    assert {p["status"] for p in by_type["Procedure"]} == {"completed"}
    (cs,) = by_type["CodeSystem"]
    assert cs["url"] == CODE_SYSTEM
    codes = {cc["code"] for cc in cs["concept"]}
    trial_obs = {
        o["identifier"][0]["value"]: o
        for o in by_type["Observation"]
        if o.get("identifier", [{}])[0].get("system") == f"{CODE_SYSTEM}/trial"
    }
    # the therapist's ARAT (33 on 2026-11-02, the fixture's) as an Observation of its own
    (arat,) = [
        o
        for o in by_type["Observation"]
        if o.get("identifier", [{}])[0].get("system") == f"{CODE_SYSTEM}/assessment"
    ]
    assert arat["code"]["coding"][0] == {
        "system": CODE_SYSTEM,
        "code": "arat-total",
        "display": "Action Research Arm Test (ARAT) total score",
    }
    assert arat["valueQuantity"]["value"] == 33 and arat["status"] == "final"
    assert arat["effectiveDateTime"].startswith("2026-11-02")
    assert arat["referenceRange"][0]["high"]["value"] == 57
    assert {"arat-total", "wmft-fas"} <= {cc["code"] for cc in by_type["CodeSystem"][0]["concept"]}
    n = 0
    starts = []
    for sid in sids:
        # each trial dated by the clock, within its session (the sessions ran faster than
        # real time: their simulated seconds would date trials after the session ended)
        sess = c.get(f"/api/v1/sessions/{sid}", headers=h["t1"]).json()
        began, ended = _instant(sess["started_at"]), _instant(sess["ended_at"])
        starts.append(began)
        for t in c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json():
            o = trial_obs[str(t["id"])]
            assert began <= _instant(o["effectiveDateTime"]) <= ended, (o, sess)
            n += 1
            assert o["code"]["coding"][0]["code"] == "fa-score"
            assert o["valueQuantity"]["value"] == t["fa"]
            assert o["valueQuantity"]["system"] == "http://unitsofmeasure.org"
            comp = {x["code"]["coding"][0]["code"]: x for x in o["component"]}
            assert set(comp) <= codes
            assert comp["theta-t"]["valueQuantity"]["value"] == t["theta_t"]
            assert comp["theta-p"]["valueQuantity"]["value"] == t["theta_p"]
            assert comp["q-rms"]["valueQuantity"]["value"] == t["q_rms"]
            assert comp["completion-time"]["valueQuantity"] == {
                "value": t["completion_time_s"],
                "unit": "s",
                "system": "http://unitsofmeasure.org",
                "code": "s",
            }
            assert comp["time-level"]["valueInteger"] == t["time_level"]
            assert comp["qom-level"]["valueInteger"] == t["qom_level"]
            assert comp["ranked-level"]["valueInteger"] == t["ranked_level"]
    assert n == len(trial_obs) == 6
    # the body weight and height as the record holds them, dated when it was written (before
    # the sessions), not at the export
    vitals = [
        o for o in by_type["Observation"] if o["category"][0]["coding"][0]["code"] == "vital-signs"
    ]
    assert len(vitals) == 2
    assert all(_instant(o["effectiveDateTime"]) <= min(starts) for o in vitals), vitals


def _instant(text: str) -> datetime:
    at = datetime.fromisoformat(text.replace("Z", "+00:00"))
    return at if at.tzinfo else at.replace(tzinfo=UTC)


def test_exports_of_another_therapists_patient_are_404_and_need_a_token(
    done: tuple[Ctx, list[int]],
) -> None:
    (c, h, pid), sids = done
    paths = [
        f"/api/v1/sessions/{sids[0]}/report.pdf",
        f"/api/v1/sessions/{sids[0]}/trials.csv",
        f"/api/v1/patients/{pid}/report.pdf",
        f"/api/v1/patients/{pid}/fhir",
    ]
    for p in paths:
        assert c.get(p).status_code == 401, p
        r = c.get(p, headers=h["t2"])
        assert r.status_code == 404 and r.json()["detail"], p
    assert c.get("/api/v1/sessions/999999/report.pdf", headers=h["t1"]).status_code == 404


def test_reports_of_a_session_without_trials(ctx: Ctx, tmp_path: Path) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    r = c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t1"])
    assert r.status_code == 200
    (tmp_path / "e.pdf").write_bytes(r.content)
    text = run("pdftotext", str(tmp_path / "e.pdf"), "-")
    assert "No trial was stored" in text and "No trial was scored" in text
    csv_text = c.get(f"/api/v1/sessions/{sid}/trials.csv", headers=h["t1"]).text
    assert len(csv_text.splitlines()) == 1  # the header alone
    validate_bundle(c.get(f"/api/v1/patients/{pid}/fhir", headers=h["t1"]).json())


def test_a_stored_date_no_axis_can_place_never_breaks_a_report(ctx: Ctx, tmp_path: Path) -> None:
    """Assessments dated 0001-01-01 and 9999-12-31, stored before the API refused such dates
    (or behind its back): every output of the patient still answers; the PDF lists them marked,
    says why they are not on its chart, and charts the rest."""
    from datetime import datetime

    from backend.models import ClinicalAssessment

    c, h, pid = ctx
    r = c.post(
        f"/api/v1/patients/{pid}/assessments",
        json={"instrument": "ARAT", "score": 33, "assessed_at": "2026-11-02T10:00:00Z"},
        headers=h["t1"],
    )
    assert r.status_code == 201, r.text
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        for when in (datetime(1, 1, 1), datetime(9999, 12, 31, 23, 59)):
            db.add(
                ClinicalAssessment(
                    patient_id=pid,
                    instrument="ARAT",
                    score=10,
                    assessed_at=when,
                    assessor_id=r.json()["assessor_id"],
                )
            )
        db.commit()
    for path in ("report.pdf", "fhir", "progress", "assessments", ""):
        got = c.get(f"/api/v1/patients/{pid}/{path}".rstrip("/"), headers=h["t1"])
        assert got.status_code == 200, (path, got.text[:300])
    pdf = c.get(f"/api/v1/patients/{pid}/report.pdf", headers=h["t1"]).content
    (tmp_path / "odd.pdf").write_bytes(pdf)
    text = " ".join(run("pdftotext", "-layout", str(tmp_path / "odd.pdf"), "-").split())
    assert "1 Jan 0001 *" in text and "31 Dec 9999 *" in text and "2 Nov 2026 ARAT" in text
    assert "2 assessment(s) carry a date outside 1900 to today and are not on the chart" in text


def test_a_stopped_session_has_the_same_trials_on_the_page_and_in_its_pdf(
    ctx: Ctx, tmp_path: Path
) -> None:
    """Issue 16, point 8: whatever state a session ended in, its PDF lists exactly the trials
    the API (and so the results page) lists, the one cut short included, in words."""
    import re
    import time

    c, h, pid = ctx
    sid = c.post(
        "/api/v1/sessions",
        json=body(pid, trials=10, speed=20.0, sim_profile="P01"),
        headers=h["t1"],
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    end = time.monotonic() + 120
    while len(c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()) < 2:
        assert time.monotonic() < end, "no trial in 120 s"
        time.sleep(0.2)
    assert c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"]).status_code == 202
    wait_for(c, h["t1"], sid, {"stopped"})
    trials = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    assert 2 <= len(trials) < 10
    pdf = tmp_path / "stopped.pdf"
    pdf.write_bytes(c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t1"]).content)
    text = run("pdftotext", "-layout", str(pdf), "-")
    # each trial's row begins with its number and its kind, in words
    found = re.findall(r"^\s*(\d+)\s+(?:evaluation|assisted|not finished)\b", text, re.M)
    assert sorted(int(x) for x in found) == sorted(t["index"] for t in trials), text
    assert "in_progress" not in text
