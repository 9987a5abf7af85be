"""The audit trail answers "who saw patient X", through the real app on both databases: refused
reads and bad tokens are audited as ``denied`` (never with the token), lists and searches keep
the ids of the patients shown and the search's hash (not its text), and the chain verifies."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import jwt
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend.models import AuditEvent
from backend.models.audit_chain import verify
from tests.api.helpers import PATIENT, SECRET, body


def _rows(c: TestClient, **where: Any) -> list[AuditEvent]:
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        stmt = select(AuditEvent).order_by(AuditEvent.id)
        for k, v in where.items():
            stmt = stmt.where(getattr(AuditEvent, k) == v)
        return list(db.scalars(stmt))


def _text(r: AuditEvent) -> str:
    """Every stored column of the row as one string."""
    cols = [c.name for c in AuditEvent.__table__.columns]
    return json.dumps({k: getattr(r, k) for k in cols}, default=str)


def _intact(c: TestClient) -> None:
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        v = verify(db)
    assert v.broken is None and v.rows > 0


def _me(c: TestClient, h: dict[str, str]) -> int:
    return int(c.get("/api/v1/auth/me", headers=h).json()["id"])


def test_a_denied_read_of_another_therapists_records_names_the_user_and_the_record(
    ctx: tuple,
) -> None:
    c, h, pid = ctx
    t2 = _me(c, h["t2"])
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    assert c.get(f"/api/v1/patients/{pid}", headers=h["t2"]).status_code == 404
    assert c.get(f"/api/v1/sessions/{sid}", headers=h["t2"]).status_code == 404
    assert c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t2"]).status_code == 404
    assert c.post("/api/v1/sessions", json=body(pid), headers=h["t2"]).status_code == 404
    assert c.get("/api/v1/patients/999999", headers=h["t2"]).status_code == 404

    denied = _rows(c, outcome="denied")
    got = [(r.user_id, r.action, r.resource_type, r.resource_id, r.detail["route"]) for r in denied]
    assert got == [
        (t2, "read", "patient", str(pid), "/api/v1/patients/{patient_id}"),
        (t2, "read", "session", str(sid), "/api/v1/sessions/{session_id}"),
        (t2, "read", "session", str(sid), "/api/v1/sessions/{session_id}/report.pdf"),
        (t2, "write", "patient", str(pid), "/api/v1/sessions"),
        (t2, "read", "patient", "999999", "/api/v1/patients/{patient_id}"),
    ]
    # every attempt at the patient's data is found by the patient's id
    assert [r.detail.get("patient_id") for r in denied] == [pid, pid, pid, pid, 999999]
    assert [r.detail["exists"] for r in denied] == [True, True, True, True, False]
    assert {r.detail["method"] for r in denied} == {"GET", "POST"}
    assert all(r.client_addr for r in denied)
    # the owner's reads are not denied
    assert c.get(f"/api/v1/patients/{pid}", headers=h["t1"]).status_code == 200
    assert len(_rows(c, outcome="denied")) == len(denied)
    _intact(c)


def test_a_bad_or_forged_token_is_audited_without_the_token(ctx: tuple) -> None:
    c, _h, _pid = ctx
    forged = jwt.encode({"sub": "1", "exp": 4102444800}, "not-the-key-" * 4, algorithm="HS256")
    expired = jwt.encode({"sub": "1", "exp": 1000}, SECRET, algorithm="HS256")
    tokens = [forged, expired, "garbage.token.text"]
    for tok in tokens:
        r = c.get("/api/v1/patients?q=SecretName", headers={"Authorization": f"Bearer {tok}"})
        assert r.status_code == 401
    with c.websocket_connect("/api/v1/sessions/1/live") as ws:
        ws.send_json({"token": forged})
        assert ws.receive_json()["code"] == 4401

    rows = _rows(c, action="authenticate")
    assert [(r.user_id, r.resource_type, r.outcome) for r in rows] == [(None, "user", "denied")] * 4
    assert [r.detail["route"] for r in rows] == ["/api/v1/patients"] * 3 + [
        "/api/v1/sessions/{session_id}/live"
    ]
    assert [r.detail["method"] for r in rows] == ["GET"] * 3 + ["WEBSOCKET"]
    for r in rows:
        stored = _text(r)
        for tok in tokens:
            for part in tok.split("."):
                assert part not in stored
        assert "SecretName" not in stored and "Bearer" not in stored
    _intact(c)


def test_list_and_search_rows_keep_the_patients_shown_and_the_searchs_hash(ctx: tuple) -> None:
    c, h, pid = ctx
    other = c.post(
        "/api/v1/patients",
        json={**PATIENT, "mrn": "MRN-8", "display_name": "E. F."},
        headers=h["t1"],
    ).json()["id"]
    assert c.get("/api/v1/patients", headers=h["t1"]).json()["total"] == 2
    found = c.get("/api/v1/patients", params={"q": "  mrn-8 "}, headers=h["t1"]).json()
    assert [p["id"] for p in found["items"]] == [other]
    assert c.get("/api/v1/patients", headers=h["t2"]).json()["total"] == 0

    lists = _rows(c, action="list", resource_type="patient")
    assert [r.detail for r in lists] == [
        {"count": 2, "patient_ids": sorted([pid, other])},
        {
            "count": 1,
            "patient_ids": [other],
            "q_sha256": hashlib.sha256(b"mrn-8").hexdigest(),
        },
        {"count": 0, "patient_ids": []},
    ]
    assert all("mrn-8" not in _text(r).lower() for r in lists)

    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    assert [s["id"] for s in c.get("/api/v1/sessions", headers=h["t1"]).json()] == [sid]
    assert c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).status_code == 200
    assert c.get(f"/api/v1/patients/{other}/trials", headers=h["t1"]).status_code == 200
    (sessions,) = _rows(c, action="list", resource_type="session")
    assert sessions.detail == {"patient_id": None, "count": 1, "patient_ids": [pid]}
    trials = _rows(c, action="list", resource_type="trial")
    assert [r.detail["patient_ids"] for r in trials] == [[pid], [other]]

    # "who saw patient X": every row naming X, as its resource or among the patients shown
    def saw(x: int) -> set[int | None]:
        return {
            r.user_id
            for r in _rows(c, outcome="ok")
            if (r.resource_type == "patient" and r.resource_id == str(x))
            or x in r.detail.get("patient_ids", [])
        }

    assert saw(other) == {_me(c, h["t1"])}
    _intact(c)
