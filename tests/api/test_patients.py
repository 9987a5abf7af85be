"""Patients through the real app on both databases: CRUD, validation, visibility, audit."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend.core.config import Settings
from backend.main import create_app
from backend.models import AuditEvent, Patient, Session, Trial
from backend.services.users import create_user

SECRET = "p" * 40
GOOD: dict[str, Any] = {
    "mrn": "MRN-0001",
    "display_name": "A. B.",
    "birth_year": 1958,
    "sex": "male",
    "weight_kg": 70.0,
    "height_cm": 164.0,
    "affected_side": "right",
    "diagnosis": "ischaemic stroke, right hemiplegia",
    "onset_months": 11,
}


@pytest.fixture
def app_client(database_url: str) -> Iterator[tuple[TestClient, dict[str, dict[str, str]]]]:
    app = create_app(Settings(DATABASE_URL=database_url, SECRET_KEY=SECRET))
    with TestClient(app) as c:
        with app.state.sessionmaker() as db:
            for email, role in (
                ("t1@c.example", "therapist"),
                ("t2@c.example", "therapist"),
                ("admin@c.example", "admin"),
            ):
                create_user(db, email, "a-good-password-1", role)
            db.commit()
        headers = {}
        for name in ("t1", "t2", "admin"):
            r = c.post(
                "/api/v1/auth/token",
                data={"username": f"{name}@c.example", "password": "a-good-password-1"},
            )
            headers[name] = {"Authorization": f"Bearer {r.json()['access_token']}"}
        yield c, headers


def test_create_read_update_archive(app_client: tuple[TestClient, dict]) -> None:
    c, h = app_client
    r = c.post("/api/v1/patients", json=GOOD, headers=h["t1"])
    assert r.status_code == 201, r.text
    p = r.json()
    assert {k: p[k] for k in GOOD} == GOOD and p["archived"] is False
    pid = p["id"]
    assert c.get(f"/api/v1/patients/{pid}", headers=h["t1"]).json()["mrn"] == "MRN-0001"
    r = c.patch(f"/api/v1/patients/{pid}", json={"weight_kg": 72.5}, headers=h["t1"])
    assert r.status_code == 200 and r.json()["weight_kg"] == 72.5
    r = c.delete(f"/api/v1/patients/{pid}", headers=h["t1"])
    assert r.status_code == 200 and r.json()["archived"] is True
    listed = c.get("/api/v1/patients", headers=h["t1"]).json()
    assert listed["total"] == 0
    assert c.get("/api/v1/patients?include_archived=true", headers=h["t1"]).json()["total"] == 1


@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("mrn", "x", "mrn"),
        ("birth_year", 2999, "birth_year"),
        ("sex", "robot", "sex"),
        ("weight_kg", 5, "weight_kg"),
        ("height_cm", 400, "height_cm"),
        ("affected_side", "up", "affected_side"),
        ("onset_months", -1, "onset_months"),
        ("nickname", "Bob", "nickname"),
        ("sim_profile", "P99", "sim_profile"),
        ("sim_profile", "P0<script>", "sim_profile"),
    ],
)
def test_bad_input_is_a_422_with_the_field_named(
    app_client: tuple[TestClient, dict], field: str, value: Any, where: str
) -> None:
    c, h = app_client
    r = c.post("/api/v1/patients", json={**GOOD, field: value}, headers=h["t1"])
    assert r.status_code == 422
    assert any(where in err["loc"] for err in r.json()["detail"])
    assert c.get("/api/v1/patients", headers=h["t1"]).json()["total"] == 0  # nothing stored


def test_the_simulated_profile_is_kept_preselected_by_a_session_and_can_be_cleared(
    app_client: tuple[TestClient, dict],
) -> None:
    c, h = app_client
    r = c.post("/api/v1/patients", json={**GOOD, "sim_profile": "P05"}, headers=h["t1"])
    assert r.status_code == 201 and r.json()["sim_profile"] == "P05"
    pid = r.json()["id"]
    base = {"patient_id": pid, "device": "exoskeleton", "task": "table_to_mouth"}
    r = c.post("/api/v1/sessions", json={**base, "controller": "fasf_aan"}, headers=h["t1"])
    assert r.status_code == 201, r.text
    assert (r.json()["sim_profile"], r.json()["patient_sim_profile"]) == ("P05", "P05")
    other = {**base, "controller": "fasf_aan", "sim_profile": "P07"}
    r = c.post("/api/v1/sessions", json=other, headers=h["t1"])
    assert (r.json()["sim_profile"], r.json()["patient_sim_profile"]) == ("P07", "P05")
    # the end effector does not offer P05: its session must name one
    ee = {"patient_id": pid, "device": "end_effector", "task": "circle_tracking"}
    r = c.post("/api/v1/sessions", json={**ee, "controller": "motion_trend"}, headers=h["t1"])
    assert r.status_code == 422 and "P05 is not one of the end effector's" in r.json()["detail"]
    r = c.patch(f"/api/v1/patients/{pid}", json={"sim_profile": None}, headers=h["t1"])
    assert r.status_code == 200 and r.json()["sim_profile"] is None
    r = c.post("/api/v1/sessions", json={**base, "controller": "fasf_aan"}, headers=h["t1"])
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "patient MRN-0001 has no simulated profile: choose a virtual patient (sim_profile)"
    )
    r = c.patch(f"/api/v1/patients/{pid}", json={"sim_profile": "S02"}, headers=h["t1"])
    assert r.status_code == 200 and r.json()["sim_profile"] == "S02"


def test_duplicate_mrn_is_a_409(app_client: tuple[TestClient, dict]) -> None:
    c, h = app_client
    assert c.post("/api/v1/patients", json=GOOD, headers=h["t1"]).status_code == 201
    r = c.post("/api/v1/patients", json=GOOD, headers=h["t1"])
    assert r.status_code == 409 and "exists already" in r.json()["detail"]


def test_another_therapists_patient_is_404_and_admin_sees_all(
    app_client: tuple[TestClient, dict],
) -> None:
    c, h = app_client
    pid = c.post("/api/v1/patients", json=GOOD, headers=h["t1"]).json()["id"]
    for method in ("get", "delete"):
        r = getattr(c, method)(f"/api/v1/patients/{pid}", headers=h["t2"])
        assert r.status_code == 404
        assert r.json() == {"detail": f"patient {pid} not found, or not one of yours"}
    assert (
        c.patch(f"/api/v1/patients/{pid}", json={"weight_kg": 80}, headers=h["t2"]).status_code
        == 404
    )
    assert c.get("/api/v1/patients", headers=h["t2"]).json()["total"] == 0
    assert c.get("/api/v1/patients", headers=h["admin"]).json()["total"] == 1
    assert c.get(f"/api/v1/patients/{pid}", headers=h["admin"]).status_code == 200


def test_search_and_paging(app_client: tuple[TestClient, dict]) -> None:
    c, h = app_client
    for i in range(7):
        body = {**GOOD, "mrn": f"MRN-{i:04d}", "display_name": f"Patient {i}"}
        assert c.post("/api/v1/patients", json=body, headers=h["t1"]).status_code == 201
    page = c.get("/api/v1/patients?limit=3&offset=3", headers=h["t1"]).json()
    assert page["total"] == 7 and len(page["items"]) == 3 and page["offset"] == 3
    found = c.get("/api/v1/patients?q=mrn-0005", headers=h["t1"]).json()
    assert [p["mrn"] for p in found["items"]] == ["MRN-0005"]
    assert c.get("/api/v1/patients?limit=0", headers=h["t1"]).status_code == 422


def test_no_token_is_401_and_every_access_is_audited(app_client: tuple[TestClient, dict]) -> None:
    c, h = app_client
    assert c.get("/api/v1/patients").status_code == 401
    pid = c.post("/api/v1/patients", json=GOOD, headers=h["t1"]).json()["id"]
    c.get(f"/api/v1/patients/{pid}", headers=h["t1"])
    c.get("/api/v1/patients", headers=h["t1"])
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        actions = db.scalars(
            select(AuditEvent.action)
            .where(AuditEvent.resource_type == "patient")
            .order_by(AuditEvent.id)
        ).all()
    assert actions == ["create", "read", "list"]


def test_archiving_a_patient_with_a_running_session_is_refused(
    app_client: tuple[TestClient, dict],
) -> None:
    c, h = app_client
    pid = c.post("/api/v1/patients", json=GOOD, headers=h["t1"]).json()["id"]
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        p = db.get(Patient, pid)
        assert p is not None
        db.add(
            Session(
                patient_id=pid,
                therapist_id=p.therapist_id,
                device="exoskeleton",
                task="table_to_mouth",
                controller="fasf_aan",
                params={},
                trials=2,
                speed="realtime",
                status="running",
                controller_version="1",
                params_hash="x",
                sim_model_version="exo-1",
            )
        )
        db.commit()
    r = c.delete(f"/api/v1/patients/{pid}", headers=h["t1"])
    assert r.status_code == 409 and "running session" in r.json()["detail"]


def test_assessments(app_client: tuple[TestClient, dict]) -> None:
    c, h = app_client
    pid = c.post("/api/v1/patients", json=GOOD, headers=h["t1"]).json()["id"]
    url = f"/api/v1/patients/{pid}/assessments"
    r = c.post(
        url,
        json={"instrument": "ARAT", "score": 21, "assessed_at": "2026-11-30T10:00:00Z"},
        headers=h["t1"],
    )
    assert r.status_code == 201, r.text
    assert r.json()["max_score"] == 57 and r.json()["assessor_id"]
    bad = [
        {"instrument": "ARAT", "score": 58, "assessed_at": "2026-11-30T10:00:00Z"},
        {"instrument": "FMA", "score": 10, "assessed_at": "2026-11-30T10:00:00Z"},
        {"instrument": "WMFT", "score": 10, "assessed_at": "2999-01-01T00:00:00Z"},
        {"instrument": "WMFT", "score": 41.5, "assessed_on": "2026-11-30"},  # whole points
        {"instrument": "WMFT", "score": 76, "assessed_on": "2026-11-30"},
        {"instrument": "ARAT", "score": 20},  # no date
        {"instrument": "ARAT", "score": 20, "assessed_on": "2999-01-01"},
        # a typing slip of the year (its report then answered 500)
        {"instrument": "ARAT", "score": 20, "assessed_on": "0001-01-01"},
        {"instrument": "ARAT", "score": 20, "assessed_at": "1899-12-31T23:59:59Z"},
    ]
    for body in bad:
        r = c.post(url, json=body, headers=h["t1"])
        assert r.status_code == 422, body
        assert r.json()["detail"]
    early = c.post(url, json=bad[-2], headers=h["t1"]).json()["detail"]
    assert "before 1900" in str(early), early
    listed = c.get(url, headers=h["t1"]).json()
    assert [a["score"] for a in listed] == [21]
    assert c.get(url, headers=h["t2"]).status_code == 404


def test_the_list_shows_each_patient_at_a_glance_and_the_progress_is_by_session_date(
    app_client: tuple[TestClient, dict],
) -> None:
    """Severity from the latest ARAT, else from the latest session's mean FA; one progress
    point per session, a stopped one as such, trials completed of those done."""
    from tests.api.helpers import wait_for

    c, h = app_client
    pid = c.post("/api/v1/patients", json={**GOOD, "sim_profile": "P12"}, headers=h["t1"]).json()[
        "id"
    ]
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    assert glance["severity"] is None and glance["latest_session"] is None
    base = {"patient_id": pid, "device": "exoskeleton", "task": "table_to_mouth"}
    base |= {"controller": "fasf_aan", "trials": 3, "speed": "as_fast_as_possible"}
    sid = c.post("/api/v1/sessions", json=base, headers=h["t1"]).json()["id"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    wait_for(c, h["t1"], sid, {"completed"}, timeout=180)
    trials = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    fa = sum(t["fa"] for t in trials) / len(trials)
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    point = glance["latest_session"]
    assert point["session_id"] == sid and point["headline"] == "Functional ability"
    assert point["headline_mean"] == pytest.approx(fa) and point["headline_unit"] == "0-4"
    assert point["trials_done"] == 3
    assert point["trials_completed"] == sum(1 for t in trials if t["completed"])
    pct = [t["assistance_pct"] for t in trials if t["kind"] == "assisted"]  # the whole trial
    assert point["assistance_pct"] == pytest.approx(sum(pct) / len(pct))
    want = "severe" if fa < 1.5 else "moderate" if fa < 3 else "mild"
    assert glance["severity"] == want
    assert (
        glance["severity_basis"] == f"mean functional ability {fa:.2f} of 4 in the latest session"
    )
    # an ARAT entered takes precedence: 33 of 57 is moderate
    r = c.post(
        f"/api/v1/patients/{pid}/assessments",
        json={"instrument": "ARAT", "score": 33, "assessed_at": "2026-11-02T10:00:00Z"},
        headers=h["t1"],
    )
    assert r.status_code == 201
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    assert (glance["severity"], glance["severity_basis"]) == (
        "moderate",
        "ARAT 33 of 57 on 2 Nov 2026 (moderate: 22-42)",  # the band named, with the day
    )
    assert (glance["latest_arat"], glance["latest_arat_date"]) == (33, "2026-11-02")
    # the list's glance (its ARAT from the page's own query) is the patient page's (a query)
    prog = c.get(f"/api/v1/patients/{pid}/progress", headers=h["t1"]).json()
    assert prog["glance"] == glance
    # a second session, stopped before its end: a point of its own, marked stopped
    second = c.post("/api/v1/sessions", json={**base, "speed": "realtime"}, headers=h["t1"])
    sid2 = second.json()["id"]
    c.post(f"/api/v1/sessions/{sid2}/start", headers=h["t1"])
    c.post(f"/api/v1/sessions/{sid2}/stop", headers=h["t1"])
    wait_for(c, h["t1"], sid2, {"stopped"}, timeout=60)
    prog = c.get(f"/api/v1/patients/{pid}/progress", headers=h["t1"]).json()
    assert [p["session_id"] for p in prog["sessions"]] == [sid, sid2]
    assert [p["status"] for p in prog["sessions"]] == ["completed", "stopped"]
    assert prog["sessions"][1]["trials_planned"] == 3
    assert prog["glance"]["latest_session_date"] is not None
    # the stopped session scored nothing (its trial cut short): the list's latest result is
    # still the completed session's, not "none yet" (a therapist's walk-through found it hidden)
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    assert glance["latest_session"]["session_id"] == sid, glance
    assert glance["latest_session"]["headline_mean"] == pytest.approx(fa)
    assert c.get(f"/api/v1/patients/{pid}/progress").status_code == 401
    assert c.get(f"/api/v1/patients/{pid}/progress", headers=h["t2"]).status_code == 404


def test_an_assessment_is_corrected_or_voided_keeping_the_original_and_who_changed_it(
    app_client: tuple[TestClient, dict],
) -> None:
    c, h = app_client
    pid = c.post("/api/v1/patients", json=GOOD, headers=h["t1"]).json()["id"]
    url = f"/api/v1/patients/{pid}/assessments"
    first = c.post(
        url, json={"instrument": "WMFT", "score": 41, "assessed_on": "2026-11-30"}, headers=h["t1"]
    ).json()
    assert (first["assessed_on"], first["status"]) == ("2026-11-30", "current")
    fix = {"score": 14, "reason": "typed 41 for 14"}
    r = c.post(f"/api/v1/assessments/{first['id']}/corrections", json=fix, headers=h["t1"])
    assert r.status_code == 201, r.text
    new = r.json()
    assert (new["score"], new["replaces_id"], new["assessed_on"]) == (14, first["id"], "2026-11-30")
    listed = {a["id"]: a for a in c.get(url, headers=h["t1"]).json()}
    old = listed[first["id"]]
    assert (old["score"], old["status"]) == (41, "corrected")  # the original is kept
    assert old["superseded_by_id"] is not None and old["superseded_at"] is not None
    # a corrected entry is not corrected twice; another therapist's entry is not found
    again = c.post(f"/api/v1/assessments/{first['id']}/corrections", json=fix, headers=h["t1"])
    assert again.status_code == 409 and "current entry" in again.json()["detail"]
    other = c.post(f"/api/v1/assessments/{new['id']}/void", json=fix | {}, headers=h["t2"])
    assert other.status_code in (404, 422)
    r = c.post(
        f"/api/v1/assessments/{new['id']}/void", json={"reason": "wrong patient"}, headers=h["t2"]
    )
    assert r.status_code == 404
    # an ARAT cannot be corrected above 57
    arat = c.post(
        url, json={"instrument": "ARAT", "score": 30, "assessed_on": "2026-12-01"}, headers=h["t1"]
    ).json()
    r = c.post(
        f"/api/v1/assessments/{arat['id']}/corrections",
        json={"score": 60, "reason": "x" * 5},
        headers=h["t1"],
    )
    assert r.status_code == 422 and "0 to 57" in r.json()["detail"]
    # voided: kept, marked, and no longer the latest ARAT of the patient
    r = c.post(
        f"/api/v1/assessments/{arat['id']}/void", json={"reason": "wrong patient"}, headers=h["t1"]
    )
    assert r.status_code == 200 and r.json()["status"] == "voided"
    assert r.json()["void_reason"] == "wrong patient" and r.json()["score"] == 30
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    assert glance["latest_arat"] is None
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        events = db.scalars(
            select(AuditEvent)
            .where(AuditEvent.resource_type == "clinical_assessment")
            .where(AuditEvent.action.in_(("correct", "void")))
            .order_by(AuditEvent.id)
        ).all()
    assert [(e.action, e.outcome) for e in events] == [("correct", "ok"), ("void", "ok")]
    assert events[0].detail["score"] == [41, 14] and events[0].detail["reason"] == fix["reason"]


def _stored_trials(
    c: TestClient, sid: int, status: str, created: datetime, measures: list[dict[str, Any]]
) -> None:
    """Trials written into a configured session as a played one would have them."""
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        s = db.get(Session, sid)
        assert s is not None
        s.status, s.created_at, s.started_at = status, created, created
        for i, m in enumerate(measures):
            db.add(
                Trial(
                    session_id=sid,
                    index=i,
                    device=s.device,
                    kind="assisted" if m else "in_progress",
                    completed=bool(m) or None,
                    measures=m,
                    t_start_s=10.0 * i,
                    controller=s.controller,
                    controller_version=s.controller_version,
                    params_hash=s.params_hash,
                    sim_model_version=s.sim_model_version,
                    seed=s.seed,
                )
            )
        db.commit()


def test_the_list_reads_the_newest_sessions_and_older_ones_only_when_those_say_nothing(
    app_client: tuple[TestClient, dict],
) -> None:
    """The glance reads the two newest sessions of each patient; a patient whose newest
    sessions have no score (stopped before their first) gets the latest scored one from
    further back, as the patient page does from the whole history."""
    c, h = app_client
    pid = c.post("/api/v1/patients", json={**GOOD, "sim_profile": "P12"}, headers=h["t1"]).json()[
        "id"
    ]
    base = {"patient_id": pid, "device": "exoskeleton", "task": "table_to_mouth"}
    base |= {"controller": "fasf_aan", "trials": 3, "speed": "as_fast_as_possible"}
    made = [c.post("/api/v1/sessions", json=base, headers=h["t1"]) for _ in range(4)]
    assert all(r.status_code == 201 for r in made), [r.text for r in made]
    sids = [r.json()["id"] for r in made]
    day = datetime(2026, 11, 1, 9, tzinfo=UTC)
    scored = [{"fa": 2.0, "assistance_pct": 40.0}, {"fa": 3.0, "assistance_pct": 20.0}]
    _stored_trials(c, sids[0], "completed", day, scored)  # the oldest: scored
    _stored_trials(c, sids[1], "e_stopped", day + timedelta(days=1), [{}])  # no score
    _stored_trials(c, sids[2], "stopped", day + timedelta(days=2), [{}])  # no score
    _stored_trials(c, sids[3], "configured", day + timedelta(days=3), [])  # not played
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    assert glance["latest_session"]["session_id"] == sids[0], glance
    assert glance["latest_session"]["headline_mean"] == pytest.approx(2.5)
    assert glance["latest_session_date"].startswith("2026-11-04"), glance
    assert (glance["severity"], glance["severity_basis"]) == (
        "moderate",
        "mean functional ability 2.50 of 4 in the latest session",
    )
    prog = c.get(f"/api/v1/patients/{pid}/progress", headers=h["t1"]).json()
    assert prog["glance"] == glance
    # an e-stopped session's one trial was cut short: none finished, not "0 of 1" (issue 32)
    points = {p["session_id"]: p for p in prog["sessions"]}
    cut = points[sids[1]]
    assert (cut["trials_done"], cut["trials_completed"], cut["trials_cut_short"]) == (0, 0, 1)
    assert points[sids[0]]["trials_done"] == 2 and points[sids[0]]["trials_cut_short"] == 0
    # a newer scored session: found among the newest, the older ones not needed
    _stored_trials(c, sids[2], "completed", day + timedelta(days=2), [])
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        t = db.scalars(select(Trial).where(Trial.session_id == sids[2])).one()
        t.measures, t.kind, t.completed = {"fa": 3.5, "assistance_pct": 10.0}, "assisted", True
        db.commit()
    glance = c.get("/api/v1/patients", headers=h["t1"]).json()["items"][0]["glance"]
    assert glance["latest_session"]["session_id"] == sids[2], glance
    assert glance["severity"] == "mild"
