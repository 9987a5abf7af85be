"""The authorization suite, generated from the app's route table: every route with an id in its
path (HTTP and WebSocket), for each role, against the real server.

    no token          -> 401 (the socket: closed with 4401)
    another therapist -> 404, exactly as a record that does not exist (the socket: 4404)
    the owner         -> access granted: the route's own answer (2xx, or 409/403 where the
                         record's state or the role forbids the action; never 401/404/5xx)
    an admin          -> access granted, as the owner

The administration's routes (``/users``, ADMIN_ONLY) answer 403 to every therapist, for any
id, and only an admin is granted access.

A route added later is in the table at once; if it has no access check, the other therapist's
request does not answer 404 and the suite fails. A route that takes a body needs one in BODIES:
the suite fails and says so until it has one.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute, iter_route_contexts
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from backend.api import API_PREFIX
from backend.api.deps import CurrentUser, SessionDep
from backend.core.config import Settings
from backend.main import create_app
from backend.models import Patient
from backend.services.users import create_user
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server, database_with_users

ROLES = ("none", "other", "owner", "admin")

#: a valid body for each route that takes one (method, path template)
BODIES: dict[tuple[str, str], dict[str, Any]] = {
    ("PATCH", "/api/v1/patients/{patient_id}"): {"diagnosis": "reviewed"},
    ("POST", "/api/v1/patients/{patient_id}/assessments"): {
        "instrument": "ARAT",
        "score": 20,
        "assessed_at": "2026-01-05T10:00:00Z",
    },
    ("POST", "/api/v1/assessments/{assessment_id}/corrections"): {"score": 21, "reason": "typo"},
    ("POST", "/api/v1/assessments/{assessment_id}/void"): {"reason": "entered in error"},
    ("PATCH", "/api/v1/users/{user_id}"): {"full_name": "Renamed by the suite"},
    # the spare user's patients (none) to the second spare
    ("POST", "/api/v1/users/{user_id}/patients/reassign"): {"to_user_id": "{spare2}"},
    # the maximum assistance for the trials to come (409 for a session that is not running)
    ("POST", "/api/v1/sessions/{session_id}/changes"): {"name": "tau0", "value": 2.0},
}
#: routes only an admin may use: a therapist gets 403 whatever the id
ADMIN_ONLY = ("/api/v1/users",)
#: routes whose action changes the record for good: each role acts on records of its own
DESTRUCTIVE = ("DELETE", "/restore", "/start", "/stop", "/estop", "/pause", "/resume")
DESTRUCTIVE += ("/corrections", "/void")


def _id_routes() -> list[tuple[str, str, bool]]:
    """(method, path template, takes a body) of every HTTP route with an id in its path, and
    ("WS", path, False) of every WebSocket route with one, from the app's route table."""
    app = create_app(Settings(DATABASE_URL="sqlite://", SECRET_KEY="k" * 40), migrate=False)
    out = []
    for rc in iter_route_contexts(app.routes):
        route, path = rc.original_route, rc.path or ""
        if not path.startswith(API_PREFIX) or "{" not in path:
            continue
        if isinstance(route, APIRoute):
            takes_body = rc.dependant.body_params != [] if hasattr(rc, "dependant") else False
            out.extend((m, path, takes_body) for m in sorted(route.methods))
        elif isinstance(route, APIWebSocketRoute):
            out.append(("WS", path, False))
    return sorted(set(out))


ROUTES = _id_routes()


@dataclass
class Records:
    patient: int
    session: int
    trial: int
    assessment: int
    user: int


class World:
    def __init__(self, server: Server) -> None:
        self.server = server
        self.h = {
            "none": {},
            "other": server.login("other@c.example", PASSWORD),
            "owner": server.login("owner@c.example", PASSWORD),
            "admin": server.login("admin@c.example", PASSWORD),
        }
        self.http = httpx.Client(base_url=server.base, timeout=60)
        users = self.http.get(f"{API_PREFIX}/users", headers=self.h["admin"]).json()
        ids = {u["email"]: u["id"] for u in users}
        self.spare, self.spare2 = ids["spare@c.example"], ids["spare2@c.example"]
        self.shared = self.records()

    def records(self) -> Records:
        """A patient of the owner with a finished session and its first trial."""
        h = self.h["owner"]
        mrn = f"AUTHZ-{time.monotonic_ns()}"
        pid = self.http.post(f"{API_PREFIX}/patients", json={**PATIENT, "mrn": mrn}, headers=h)
        pid = pid.json()["id"]
        sid = self.http.post(f"{API_PREFIX}/sessions", json=body(pid, trials=1), headers=h)
        sid = sid.json()["id"]
        assert self.http.post(f"{API_PREFIX}/sessions/{sid}/start", headers=h).status_code == 202
        end = time.monotonic() + 120
        while self.http.get(f"{API_PREFIX}/sessions/{sid}", headers=h).json()["status"] in (
            "running",
            "paused",
        ):
            assert time.monotonic() < end
            time.sleep(0.2)
        trials = self.http.get(f"{API_PREFIX}/sessions/{sid}/trials", headers=h).json()
        return Records(pid, sid, trials[0]["id"], self._assessment(pid), self.spare)

    def _assessment(self, pid: int) -> int:
        r = self.http.post(
            f"{API_PREFIX}/patients/{pid}/assessments",
            json={"instrument": "ARAT", "score": 20, "assessed_on": "2026-01-05"},
            headers=self.h["owner"],
        )
        assert r.status_code == 201, r.text
        return int(r.json()["id"])

    def fresh(self) -> Records:
        """Records that only one request will change (a configured session, for commands)."""
        h = self.h["owner"]
        mrn = f"AUTHZ-{time.monotonic_ns()}"
        pid = self.http.post(f"{API_PREFIX}/patients", json={**PATIENT, "mrn": mrn}, headers=h)
        pid = pid.json()["id"]
        s = self.http.post(f"{API_PREFIX}/sessions", json=body(pid, trials=1), headers=h).json()
        return Records(pid, s["id"], self.shared.trial, self._assessment(pid), self.spare)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    tmp = tmp_path_factory.mktemp("authz")
    url = f"sqlite:///{tmp / 'reachassist.db'}"
    database_with_users(
        url,
        tmp,
        {
            "owner@c.example": "therapist",
            "other@c.example": "therapist",
            "admin@c.example": "admin",
            "spare@c.example": "therapist",
            "spare2@c.example": "therapist",
        },
    )
    env = {
        "DATABASE_URL": url,
        "DATA_DIR": str(tmp),
        "SIM_DEVICE_UNITS": "8",
    }
    server = Server(tmp, env)
    try:
        server.wait_healthy()
        w = World(server)
        yield w
        w.http.close()
    finally:
        server.stop()


def _url(path: str, r: Records) -> str:
    ids = {"patient_id": r.patient, "session_id": r.session, "trial_id": r.trial}
    ids["assessment_id"] = r.assessment
    ids["user_id"] = r.user
    for name, value in ids.items():
        path = path.replace("{" + name + "}", str(value))
    assert "{" not in path, f"{path}: a new kind of id; give the suite a record of it"
    return path


def test_the_table_covers_every_route_with_an_id() -> None:
    paths = {p for _, p, _ in ROUTES}
    # a sample of what must be there; the table itself comes from the app
    for expected in (
        "/api/v1/patients/{patient_id}",
        "/api/v1/patients/{patient_id}/report.pdf",
        "/api/v1/sessions/{session_id}/estop",
        "/api/v1/trials/{trial_id}/signals",
        "/api/v1/sessions/{session_id}/live",
        "/api/v1/sessions/{session_id}/recording.rrd",
    ):
        assert expected in paths, expected
    assert len(ROUTES) >= 20
    assert ("PATCH", "/api/v1/patients/{patient_id}", True) in ROUTES  # bodies are seen


@pytest.mark.parametrize(
    ("method", "path", "takes_body"), ROUTES, ids=[f"{m} {p}" for m, p, _ in ROUTES]
)
def test_each_role_gets_what_it_may(world: World, method: str, path: str, takes_body: bool) -> None:
    if takes_body:
        assert (method, path) in BODIES, f"{method} {path} takes a body: add one to BODIES"
    destructive = method == "DELETE" or any(path.endswith(s) for s in DESTRUCTIVE)
    got: dict[str, Any] = {}
    for role in ROLES:
        records = world.fresh() if destructive else world.shared
        url = _url(path, records)
        if method == "WS":
            got[role] = _socket(world, url, role)
            continue
        r = world.http.request(method, url, json=_body(world, method, path), headers=world.h[role])
        got[role] = r.status_code
    if method == "WS":
        assert got == {"none": 4401, "other": 4404, "owner": "open", "admin": "open"}, got
        return
    assert got["none"] == 401, got
    if path.startswith(ADMIN_ONLY):
        assert got["other"] == 403 and got["owner"] == 403, got
        assert 200 <= got["admin"] < 300 or got["admin"] == 409, got
        return
    assert got["other"] == 404, got
    for role in ("owner", "admin"):
        assert got[role] not in (401, 404) and got[role] < 500, (role, got)
        assert got[role] < 300 or got[role] in (403, 409), (role, got)


def _body(world: World, method: str, path: str) -> dict[str, Any] | None:
    b = BODIES.get((method, path))
    if b is None:
        return None
    spares = {"{spare2}": world.spare2}
    return {k: spares.get(v, v) if isinstance(v, str) else v for k, v in b.items()}


def _socket(world: World, url: str, role: str) -> int | str:
    """The live socket's answer: its close code when it refuses, "open" when it streams."""
    ws_url = world.server.base.replace("http://", "ws://") + url
    token = world.h[role].get("Authorization", "Bearer ").split(" ", 1)[1]
    with connect(ws_url, open_timeout=10) as ws:
        ws.send(json.dumps({"token": token}))
        first = json.loads(ws.recv(timeout=10))
        if "error" not in first:
            return "open"
        with contextlib.suppress(ConnectionClosed):
            ws.recv(timeout=10)
        assert ws.close_code is not None
        return int(ws.close_code)


def test_a_query_filter_by_patient_follows_the_same_rule(world: World) -> None:
    url = f"{API_PREFIX}/sessions?patient_id={world.shared.patient}"
    codes = {role: world.http.get(url, headers=world.h[role]).status_code for role in ROLES}
    assert codes == {"none": 401, "other": 404, "owner": 200, "admin": 200}


def test_the_suite_would_fail_on_a_route_without_an_access_check(tmp_path: Path) -> None:
    """The rule above on a route that forgot its check: the other therapist gets 200, not 404."""
    from fastapi.testclient import TestClient

    from tests.api.conftest import TEST_SETTINGS

    app = create_app(
        Settings(
            DATABASE_URL=f"sqlite:///{tmp_path / 'x.db'}",
            SECRET_KEY="k" * 40,
            DATA_DIR=tmp_path,
            **TEST_SETTINGS,  # type: ignore[arg-type]
        )
    )

    def leaky(patient_id: int, db: SessionDep, user: CurrentUser) -> dict[str, str]:
        p = db.get(Patient, patient_id)
        return {"mrn": p.mrn if p else ""}

    # ahead of the dashboard's catch-all page route, as an included router's route would be
    app.router.routes.insert(0, APIRoute(f"{API_PREFIX}/leaky/{{patient_id}}", leaky))

    with TestClient(app) as c:
        with app.state.sessionmaker() as db:
            for email in ("a@c.example", "b@c.example"):
                create_user(db, email, PASSWORD, "therapist")
            db.commit()
        h = {}
        for who in ("a", "b"):
            tok = c.post(
                f"{API_PREFIX}/auth/token",
                data={"username": f"{who}@c.example", "password": PASSWORD},
            ).json()["access_token"]
            h[who] = {"Authorization": f"Bearer {tok}"}
        pid = c.post(f"{API_PREFIX}/patients", json=PATIENT, headers=h["a"]).json()["id"]
        assert c.get(f"{API_PREFIX}/leaky/{pid}", headers=h["b"]).status_code == 200  # != 404
