"""User administration (issue 16, point 7): an admin creates, changes, deactivates and
reactivates users, resets passwords (changed by the user at their next log-in) and hands
patients over; the last active admin stays; a therapist may do none of it. On both databases."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend.core.config import Settings
from backend.main import create_app
from backend.models import AuditEvent
from backend.services.users import create_user
from tests.api.helpers import PASSWORD, PATIENT, SECRET

U = "/api/v1/users"
TEMP = "temporary-pass-9"


@pytest.fixture
def app_client(database_url: str, tmp_path: Path) -> Iterator[tuple[TestClient, dict[str, dict]]]:
    app = create_app(Settings(DATABASE_URL=database_url, SECRET_KEY=SECRET, DATA_DIR=tmp_path))
    with TestClient(app) as c:
        with app.state.sessionmaker() as db:
            create_user(db, "admin@c.example", PASSWORD, "admin", "Ada Admin")
            create_user(db, "t1@c.example", PASSWORD, "therapist", "Tom One")
            db.commit()
        c.app_state = app.state  # type: ignore[attr-defined]
        yield c, {"admin": login(c, "admin@c.example"), "t1": login(c, "t1@c.example")}


def login(c: TestClient, email: str, password: str = PASSWORD) -> dict[str, str]:
    r = c.post("/api/v1/auth/token", data={"username": email, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def _id(c: TestClient, h: dict[str, str], email: str) -> int:
    return next(u["id"] for u in c.get(U, headers=h).json() if u["email"] == email)


def test_an_admin_creates_a_therapist_who_must_choose_a_password(app_client) -> None:
    c, h = app_client
    r = c.post(
        U,
        json={"email": "New@C.example", "full_name": "Nia New", "password": TEMP},
        headers=h["admin"],
    )
    assert r.status_code == 201, r.text
    new = r.json()
    assert new["email"] == "new@c.example" and new["role"] == "therapist"
    assert new["must_change_password"] is True and new["is_active"] is True
    assert "password" not in new and "hashed_password" not in new
    # the same address again: 409; a weak temporary password: 422, each in words
    again = c.post(
        U, json={"email": "new@c.example", "full_name": "x", "password": TEMP}, headers=h["admin"]
    )
    assert again.status_code == 409 and "exists" in again.json()["detail"]
    weak = c.post(
        U, json={"email": "w@c.example", "full_name": "x", "password": "a" * 12}, headers=h["admin"]
    )
    assert weak.status_code == 422 and "mix letters" in weak.text

    nh = login(c, "new@c.example", TEMP)
    me = c.get("/api/v1/auth/me", headers=nh).json()
    assert me["must_change_password"] is True
    # until they choose their own password only who-am-I, the change, e-stop and log-out answer
    blocked = c.get("/api/v1/patients", headers=nh)
    assert blocked.status_code == 403 and "password" in blocked.json()["detail"]
    assert c.get("/api/v1/sessions", headers=nh).status_code == 403
    assert c.get("/api/v1/sessions?active=true", headers=nh).status_code == 200
    # the e-stop answers (404: no such session of theirs), never 403
    assert c.post("/api/v1/sessions/999999/estop", headers=nh).status_code == 404

    wrong = c.post(
        "/api/v1/auth/password",
        json={"current_password": "not-it-at-all-1", "new_password": "my-own-pass-42"},
        headers=nh,
    )
    assert wrong.status_code == 422 and "not right" in wrong.json()["detail"]
    same = c.post(
        "/api/v1/auth/password",
        json={"current_password": TEMP, "new_password": TEMP},
        headers=nh,
    )
    assert same.status_code == 422 and "differ" in same.json()["detail"]
    ok = c.post(
        "/api/v1/auth/password",
        json={"current_password": TEMP, "new_password": "my-own-pass-42"},
        headers=nh,
    )
    assert ok.status_code == 200, ok.text
    # the old token ended with the change; the new one works everywhere
    assert c.get("/api/v1/auth/me", headers=nh).status_code == 401
    fresh = {"Authorization": f"Bearer {ok.json()['access_token']}"}
    assert c.get("/api/v1/patients", headers=fresh).status_code == 200
    assert c.get("/api/v1/auth/me", headers=fresh).json()["must_change_password"] is False
    assert login(c, "new@c.example", "my-own-pass-42")


def test_deactivate_reactivate_and_reset_a_password(app_client) -> None:
    c, h = app_client
    tid = _id(c, h["admin"], "t1@c.example")
    off = c.patch(f"{U}/{tid}", json={"is_active": False}, headers=h["admin"])
    assert off.status_code == 200 and off.json()["is_active"] is False
    # their token ended at once, and they cannot log in
    assert c.get("/api/v1/patients", headers=h["t1"]).status_code == 401
    r = c.post("/api/v1/auth/token", data={"username": "t1@c.example", "password": PASSWORD})
    assert r.status_code == 401
    on = c.patch(f"{U}/{tid}", json={"is_active": True}, headers=h["admin"])
    assert on.json()["is_active"] is True
    t1 = login(c, "t1@c.example")

    reset = c.patch(f"{U}/{tid}", json={"password": TEMP}, headers=h["admin"])
    assert reset.status_code == 200 and reset.json()["must_change_password"] is True
    assert c.get("/api/v1/auth/me", headers=t1).status_code == 401  # the reset ended it
    r = c.post("/api/v1/auth/token", data={"username": "t1@c.example", "password": PASSWORD})
    assert r.status_code == 401  # the old password is gone
    t1 = login(c, "t1@c.example", TEMP)
    assert c.get("/api/v1/patients", headers=t1).status_code == 403

    renamed = c.patch(f"{U}/{tid}", json={"full_name": "Tom Uno"}, headers=h["admin"])
    assert renamed.json()["full_name"] == "Tom Uno"
    promoted = c.patch(f"{U}/{tid}", json={"role": "admin"}, headers=h["admin"])
    assert promoted.json()["role"] == "admin"

    # every change is in the audit trail, and no password is
    with c.app_state.sessionmaker() as db:  # type: ignore[attr-defined]
        rows = db.scalars(
            select(AuditEvent).where(
                AuditEvent.resource_type == "user", AuditEvent.action == "update"
            )
        ).all()
    assert len(rows) == 5
    assert all(TEMP not in str(r.detail) for r in rows)
    assert {"password": "(reset)"} in [r.detail for r in rows]


def test_the_last_active_admin_stays(app_client) -> None:
    c, h = app_client
    aid = _id(c, h["admin"], "admin@c.example")
    for change, words in (({"is_active": False}, "deactivated"), ({"role": "therapist"}, "made")):
        r = c.patch(f"{U}/{aid}", json=change, headers=h["admin"])
        assert r.status_code == 409, r.text
        assert "last active admin" in r.json()["detail"] and words in r.json()["detail"]
    # with a second admin, one still cannot change one's own role, state or password here
    c.post(
        U,
        json={"email": "a2@c.example", "full_name": "Second", "role": "admin", "password": TEMP},
        headers=h["admin"],
    )
    r = c.patch(f"{U}/{aid}", json={"is_active": False}, headers=h["admin"])
    assert r.status_code == 409 and "another admin" in r.json()["detail"]
    # the service rule holds on its own too (the command line uses it)
    from backend.services.users import LastAdminError, get_user_by_email, set_active

    with c.app_state.sessionmaker() as db:  # type: ignore[attr-defined]
        a2 = get_user_by_email(db, "a2@c.example")
        set_active(db, a2, False)
        with pytest.raises(LastAdminError):
            set_active(db, get_user_by_email(db, "admin@c.example"), False)
        db.rollback()
    assert c.get("/api/v1/auth/me", headers=h["admin"]).json()["is_active"] is True


def test_patients_are_handed_to_another_user(app_client) -> None:
    c, h = app_client
    pids = [
        c.post("/api/v1/patients", json={**PATIENT, "mrn": f"R-{i}"}, headers=h["t1"]).json()["id"]
        for i in range(3)
    ]
    c.delete(f"/api/v1/patients/{pids[2]}", headers=h["t1"])  # archived ones go too
    r = c.post(
        U,
        json={"email": "t2@c.example", "full_name": "Two", "password": TEMP},
        headers=h["admin"],
    )
    t2 = r.json()["id"]
    t1 = _id(c, h["admin"], "t1@c.example")
    moved = c.post(f"{U}/{t1}/patients/reassign", json={"to_user_id": t2}, headers=h["admin"])
    assert moved.status_code == 200 and moved.json() == {"moved": 3}
    users = {u["email"]: u for u in c.get(U, headers=h["admin"]).json()}
    assert users["t1@c.example"]["patients"] == 0 and users["t2@c.example"]["patients"] == 3
    # t1 sees them no more (404, as a record that does not exist)
    assert c.get(f"/api/v1/patients/{pids[0]}", headers=h["t1"]).status_code == 404
    # to oneself, to a deactivated user, to nobody: refused in words
    same = c.post(f"{U}/{t2}/patients/reassign", json={"to_user_id": t2}, headers=h["admin"])
    assert same.status_code == 409
    c.patch(f"{U}/{t1}", json={"is_active": False}, headers=h["admin"])
    off = c.post(f"{U}/{t2}/patients/reassign", json={"to_user_id": t1}, headers=h["admin"])
    assert off.status_code == 409 and "deactivated" in off.json()["detail"]
    none = c.post(f"{U}/{t2}/patients/reassign", json={"to_user_id": 10**9}, headers=h["admin"])
    assert none.status_code == 404


def test_a_therapist_may_not_manage_users(app_client) -> None:
    c, h = app_client
    tid = _id(c, h["admin"], "t1@c.example")
    for method, url, body in (
        ("GET", U, None),
        ("POST", U, {"email": "x@c.example", "full_name": "x", "password": TEMP}),
        ("GET", f"{U}/{tid}", None),
        ("PATCH", f"{U}/{tid}", {"role": "admin"}),
        ("PATCH", f"{U}/999999", {"role": "admin"}),  # the same answer for any id
        ("POST", f"{U}/{tid}/patients/reassign", {"to_user_id": tid}),
    ):
        r = c.request(method, url, json=body, headers=h["t1"])
        assert r.status_code == 403, (method, url, r.status_code)
        assert c.request(method, url, json=body).status_code == 401
    assert c.get("/api/v1/auth/me", headers=h["t1"]).json()["role"] == "therapist"


def test_bad_input_is_refused_in_words(app_client) -> None:
    c, h = app_client
    tid = _id(c, h["admin"], "t1@c.example")
    for body in (
        {"role": "superuser"},
        {"is_active": "yes please"},
        {"password": "short1"},
        {"password": "x" * 10_000},
        {"full_name": ""},
        {"unknown": 1},
    ):
        r = c.patch(f"{U}/{tid}", json=body, headers=h["admin"])
        assert r.status_code == 422, (body, r.text)
        assert len(r.content) < 2000
    r = c.post(
        U, json={"email": "not-an-address", "full_name": "x", "password": TEMP}, headers=h["admin"]
    )
    assert r.status_code == 422


def test_the_policy_said_in_the_api_and_the_dashboard_is_the_servers() -> None:
    """The number is backend.core.security's; the schema's text and the dashboard's check say
    it too (neither may import it), so a change of the rule fails here until both follow."""
    import re as _re

    from backend.core.security import MIN_PASSWORD_LENGTH
    from backend.schemas.user import _POLICY

    assert f"at least {MIN_PASSWORD_LENGTH} characters" in _POLICY
    page = Path(__file__).parents[2] / "frontend" / "src" / "pages" / "ChangePassword.tsx"
    found = _re.search(r"MIN_PASSWORD_LENGTH = (\d+);", page.read_text())
    assert found and int(found.group(1)) == MIN_PASSWORD_LENGTH


def test_nothing_logs_a_therapist_out_of_a_running_sessions_emergency_stop(app_client) -> None:
    """Deactivating, a role change, a password reset (they end the user's tokens) and handing
    their patients over (they lose access) are refused while a session of theirs runs: their
    dashboard is where its emergency stop is. Once it has ended, each goes through."""
    from tests.api.helpers import body, wait_for

    c, h = app_client
    pid = c.post("/api/v1/patients", json=PATIENT, headers=h["t1"]).json()["id"]
    sid = c.post(
        "/api/v1/sessions", json=body(pid, trials=10, speed="realtime"), headers=h["t1"]
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    tid = _id(c, h["admin"], "t1@c.example")
    aid = _id(c, h["admin"], "admin@c.example")
    for change in ({"is_active": False}, {"password": TEMP}, {"role": "admin"}):
        r = c.patch(f"{U}/{tid}", json=change, headers=h["admin"])
        assert r.status_code == 409, (change, r.text)
        assert f"session {sid} running" in r.json()["detail"]
    r = c.post(f"{U}/{tid}/patients/reassign", json={"to_user_id": aid}, headers=h["admin"])
    assert r.status_code == 409 and "emergency stop" in r.json()["detail"]
    # nor the one patient alone (found by an attacker's probe: the admin's PATCH of the
    # patient moved the session away from the therapist at the arm, and their e-stop was 404)
    r = c.patch(f"/api/v1/patients/{pid}", json={"therapist_id": aid}, headers=h["admin"])
    assert r.status_code == 409 and "emergency stop" in r.json()["detail"], r.text
    assert c.get(f"/api/v1/patients/{pid}", headers=h["t1"]).json()["therapist_id"] == tid
    # a change of something else on the patient's record is harmless
    r = c.patch(f"/api/v1/patients/{pid}", json={"diagnosis": "stroke"}, headers=h["admin"])
    assert r.status_code == 200, r.text
    # a rename is harmless, and the therapist still has the session and its e-stop
    assert c.patch(f"{U}/{tid}", json={"full_name": "T"}, headers=h["admin"]).status_code == 200
    r = c.post(f"/api/v1/sessions/{sid}/estop", headers=h["t1"])
    # the answer says the stop is in force, whether or not the loop has stored its end yet
    assert r.status_code == 202 and r.json()["status"] == "e_stopped", r.text
    assert r.json()["status_reason"] == "emergency stop by T"
    # pressed again, at once and after the session has ended: a harmless repeat, never an error
    assert c.post(f"/api/v1/sessions/{sid}/estop", headers=h["t1"]).status_code == 202
    wait_for(c, h["t1"], sid, {"e_stopped"})
    r = c.post(f"/api/v1/sessions/{sid}/estop", headers=h["t1"])
    assert r.status_code == 202 and r.json()["status"] == "e_stopped", r.text
    r = c.patch(f"/api/v1/patients/{pid}", json={"therapist_id": aid}, headers=h["admin"])
    assert r.status_code == 200, r.text  # the session has ended: the patient may be handed over
    assert c.patch(f"{U}/{tid}", json={"is_active": False}, headers=h["admin"]).status_code == 200
