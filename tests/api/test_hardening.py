"""A hostile or careless client against the real server over HTTP (``reachassist serve``): every
input bounded, no 500, no echo of a huge body, archived records read-only, safe download names,
the API's headers, and devices that name only the caller's own sessions."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from sqlalchemy import text
from sqlalchemy.exc import DBAPIError

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server, database_with_users

API = "/api/v1"
BIG = 2**63


class Served:
    def __init__(self, server: Server, users: dict[str, dict[str, str]]) -> None:
        self.server = server
        self.h = users
        self.http = httpx.Client(base_url=server.base + API, timeout=30)

    def patient(self, who: str = "t1", **changes: object) -> dict[str, object]:
        mrn = f"MRN-{time.monotonic_ns()}"
        r = self.http.post(
            "/patients", json={**PATIENT, "mrn": mrn, **changes}, headers=self.h[who]
        )
        assert r.status_code == 201, r.text
        return r.json()


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    tmp = tmp_path_factory.mktemp("hardening")
    url = f"sqlite:///{tmp / 'reachassist.db'}"
    database_with_users(
        url,
        tmp,
        {"t1@c.example": "therapist", "t2@c.example": "therapist", "admin@c.example": "admin"},
    )
    server = Server(tmp, {"DATABASE_URL": url, "DATA_DIR": str(tmp), "LIVE_VIEW": "false"})
    try:
        server.wait_healthy()
        users = {
            name: server.login(f"{name}@c.example", PASSWORD) for name in ("t1", "t2", "admin")
        }
        s = Served(server, users)
        yield s
        s.http.close()
    finally:
        server.stop()


# -- request bodies -------------------------------------------------------------------------------


def test_a_body_over_the_limit_is_413_before_it_is_read(served: Served) -> None:
    big = b'{"mrn": "' + b"x" * (2 * 1024 * 1024) + b'"}'
    t0 = time.monotonic()
    r = served.http.post(
        "/patients",
        content=big,
        headers={**served.h["t1"], "Content-Type": "application/json"},
    )
    assert r.status_code == 413
    assert "limit" in r.json()["detail"]
    assert len(r.content) < 200
    assert time.monotonic() - t0 < 5.0


def test_a_streamed_body_over_the_limit_is_413(served: Served) -> None:
    def chunks() -> Iterator[bytes]:
        yield b'{"mrn": "'
        for _ in range(40):
            yield b"y" * 65536
        yield b'"}'

    r = served.http.post(
        "/patients",
        content=chunks(),
        headers={**served.h["t1"], "Content-Type": "application/json"},
    )
    assert r.status_code == 413


def test_a_422_never_echoes_the_input(served: Served) -> None:
    huge = "z" * 500_000
    r = served.http.post(
        "/patients", json={**PATIENT, "display_name": huge}, headers=served.h["t1"]
    )
    assert r.status_code == 422
    assert len(r.content) < 2000
    assert "zzzzzzzzzz" not in r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "display_name"]
    assert "input" not in err


# -- what used to answer 500 ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    [
        f"/patients/{BIG}",
        f"/patients/{BIG}/assessments",
        f"/sessions/{BIG}",
        f"/sessions/{BIG}/trials",
        f"/trials/{BIG}",
        f"/trials/{BIG}/events",
        f"/patients/{BIG}/report.pdf",
        f"/sessions?patient_id={BIG}",
        "/patients?offset=125415750488777883648",
        "/patients?limit=99999999999999999999",
    ],
)
def test_ids_and_paging_beyond_64_bits_are_422(served: Served, path: str) -> None:
    r = served.http.get(path, headers=served.h["t1"])
    assert r.status_code == 422, r.text
    assert r.json()["detail"]


def test_a_future_birth_year_is_refused_on_patch_too(served: Served) -> None:
    p = served.patient()
    r = served.http.patch(f"/patients/{p['id']}", json={"birth_year": 2050}, headers=served.h["t1"])
    assert r.status_code == 422
    assert "birth_year" in r.text


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_nan_and_infinity_tokens_are_422(served: Served, token: str) -> None:
    raw = json.dumps({**PATIENT, "mrn": "MRN-NAN"}).replace("63.0", token)
    assert token in raw
    r = served.http.post(
        "/patients", content=raw, headers={**served.h["t1"], "Content-Type": "application/json"}
    )
    assert r.status_code == 422, r.text
    assert "weight_kg" in r.text


def test_nan_inside_session_params_is_422(served: Served) -> None:
    p = served.patient()
    raw = json.dumps(body(int(p["id"]), params={"k": 1.0})).replace("1.0", "NaN")  # type: ignore[arg-type]
    r = served.http.post(
        "/sessions", content=raw, headers={**served.h["t1"], "Content-Type": "application/json"}
    )
    assert r.status_code == 422, r.text
    assert "k must be" in r.text


def test_a_lone_surrogate_is_422(served: Served) -> None:
    raw = json.dumps({**PATIENT, "mrn": "MRN-SURR"}).replace('"C. D."', '"\\ud800"')
    r = served.http.post(
        "/patients", content=raw, headers={**served.h["t1"], "Content-Type": "application/json"}
    )
    assert r.status_code == 422, r.text
    assert "surrogate" in r.text


def test_a_nul_in_a_page_path_is_404(served: Served) -> None:
    r = httpx.get(f"{served.server.base}/index.html%00.js")
    assert r.status_code == 404


def test_assessed_at_comes_back_with_its_timezone(served: Served) -> None:
    p = served.patient()
    r = served.http.post(
        f"/patients/{p['id']}/assessments",
        json={"instrument": "ARAT", "score": 30, "assessed_at": "2026-01-05T10:00:00+02:00"},
        headers=served.h["t1"],
    )
    assert r.status_code == 201, r.text
    got = served.http.get(f"/patients/{p['id']}/assessments", headers=served.h["t1"]).json()
    assert got[0]["assessed_at"] in ("2026-01-05T08:00:00Z", "2026-01-05T08:00:00+00:00")


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"torque_noise_nm": 1e308}, "torque_noise_nm"),
        ({"angle_noise_rad": 1e308}, "angle_noise_rad"),
        ({"n_levels": 10**19}, "n_levels"),
        ({"rest_s": 1e308}, "rest_s"),
        ({"k": 1e300}, "k"),
        ({"t_limit": 1e300}, "t_limit"),
        ({"q_limit": 1e300}, "q_limit"),
        ({"passive_kp": 1e300}, "passive_kp"),
        ({"hard_limit_factor": 1e300}, "hard_limit_factor"),
    ],
)
def test_absurd_session_settings_are_422_naming_the_field(
    served: Served, params: dict[str, object], field: str
) -> None:
    p = served.patient()
    r = served.http.post(
        "/sessions", json=body(int(p["id"]), params=params), headers=served.h["t1"]
    )  # type: ignore[arg-type]
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"]


def test_a_session_too_long_in_total_is_refused_at_creation(served: Served) -> None:
    p = served.patient()
    b = body(int(p["id"]), trials=100, params={"rest_s": 300.0, "hard_limit_factor": 10.0})  # type: ignore[arg-type]
    r = served.http.post("/sessions", json=b, headers=served.h["t1"])
    assert r.status_code == 422
    assert "at most" in r.json()["detail"]
    protocols = served.http.get("/protocols", headers=served.h["t1"]).json()
    assert all(o["max_simulated_s"] > 0 for o in protocols)
    assert all(
        f["maximum"] is not None
        for o in protocols
        for f in o["fields"]
        if f["kind"] in ("number", "integer", "numbers")
    )


# -- archived records, search, download names -----------------------------------------------------


def test_an_archived_patient_is_read_only_until_an_admin_restores_it(served: Served) -> None:
    p = served.patient()
    pid, h = p["id"], served.h["t1"]
    assert served.http.delete(f"/patients/{pid}", headers=h).status_code == 200
    changes = [
        served.http.patch(f"/patients/{pid}", json={"diagnosis": "x"}, headers=h),
        served.http.post("/sessions", json=body(int(pid)), headers=h),  # type: ignore[arg-type]
        served.http.post(
            f"/patients/{pid}/assessments",
            json={"instrument": "ARAT", "score": 3, "assessed_at": "2026-01-05T10:00:00Z"},
            headers=h,
        ),
    ]
    for r in changes:
        assert r.status_code == 409, r.text
        assert "archived" in r.json()["detail"]
    assert served.http.get(f"/patients/{pid}", headers=h).status_code == 200  # still readable
    assert served.http.post(f"/patients/{pid}/restore", headers=h).status_code == 403
    assert served.http.post(f"/patients/{pid}/restore", headers=served.h["t2"]).status_code == 404
    r = served.http.post(f"/patients/{pid}/restore", headers=served.h["admin"])
    assert r.status_code == 200
    assert r.json()["archived"] is False
    assert (
        served.http.patch(f"/patients/{pid}", json={"diagnosis": "x"}, headers=h).status_code == 200
    )


def test_search_matches_percent_and_underscore_literally(served: Served) -> None:
    served.patient(display_name="Pct 50% Z.")
    served.patient(display_name="Pct 50 Z.")
    served.patient(display_name="Und a_b")
    served.patient(display_name="Und axb")
    h = served.h["t1"]
    pct = served.http.get("/patients", params={"q": "50%"}, headers=h).json()["items"]
    assert [x["display_name"] for x in pct] == ["Pct 50% Z."]
    und = served.http.get("/patients", params={"q": "a_b"}, headers=h).json()["items"]
    assert [x["display_name"] for x in und] == ["Und a_b"]
    everything = served.http.get("/patients", params={"q": "%"}, headers=h).json()["items"]
    assert [x["display_name"] for x in everything] == ["Pct 50% Z."]


def test_download_names_come_from_a_safe_alphabet(served: Served) -> None:
    p = served.patient(mrn="a/../../x")
    r = served.http.get(f"/patients/{p['id']}/fhir", headers=served.h["t1"])
    assert r.status_code == 200
    disposition = r.headers["content-disposition"]
    assert disposition == 'attachment; filename="patient-a_.._.._x-fhir.json"' or (
        "/" not in disposition.split("filename=")[1]
    )
    name = disposition.split('filename="')[1].rstrip('"')
    assert set(name) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")
    assert name.count(".") == 1


# -- headers, methods, devices --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("method", "path", "auth"),
    [
        ("GET", "/patients", True),
        ("GET", "/patients/999999", True),
        ("GET", "/patients", False),
        ("GET", "/health", False),
    ],
)
def test_api_answers_are_not_cached_and_not_sniffed(
    served: Served, method: str, path: str, auth: bool
) -> None:
    r = served.http.request(method, path, headers=served.h["t1"] if auth else {})
    assert r.headers["cache-control"] == "no-store"
    assert r.headers["x-content-type-options"] == "nosniff"


def test_exports_are_not_cached(served: Served) -> None:
    p = served.patient()
    r = served.http.get(f"/patients/{p['id']}/fhir", headers=served.h["t1"])
    assert r.headers["cache-control"] == "no-store"
    assert r.headers["x-content-type-options"] == "nosniff"


def test_an_undeclared_method_is_405_with_the_true_allow(served: Served) -> None:
    h = served.h["t1"]
    r = served.http.post("/sessions/1/report.pdf", headers=h)
    assert r.status_code == 405
    assert r.headers["allow"] == "GET, HEAD"
    r = served.http.put("/patients/1", headers=h)
    assert r.status_code == 405
    assert r.headers["allow"] == "DELETE, GET, HEAD, PATCH"
    r = served.http.get("/auth/token")
    assert r.status_code == 405
    assert r.headers["allow"] == "POST"


def test_devices_name_only_the_callers_own_sessions(served: Served) -> None:
    p = served.patient("t2")
    s = served.http.post(
        "/sessions", json=body(int(p["id"]), speed="realtime", trials=3), headers=served.h["t2"]
    ).json()  # type: ignore[arg-type]
    assert served.http.post(f"/sessions/{s['id']}/start", headers=served.h["t2"]).status_code == 202
    try:
        mine = {d["id"]: d for d in served.http.get("/devices", headers=served.h["t2"]).json()}
        other = {d["id"]: d for d in served.http.get("/devices", headers=served.h["t1"]).json()}
        admin = {d["id"]: d for d in served.http.get("/devices", headers=served.h["admin"]).json()}
        assert mine["exoskeleton"]["in_use_by_sessions"] == [s["id"]]
        assert admin["exoskeleton"]["in_use_by_sessions"] == [s["id"]]
        assert other["exoskeleton"]["in_use_by_sessions"] == []
        assert other["exoskeleton"]["in_use_by_session"] is None
        assert other["exoskeleton"]["units_in_use"] == 1  # busy, but not whose
    finally:
        served.http.post(f"/sessions/{s['id']}/stop", headers=served.h["t2"])


def test_database_errors_never_carry_bound_parameters(tmp_path: Path) -> None:
    settings = Settings(DATABASE_URL=f"sqlite:///{tmp_path / 'p.db'}", DATA_DIR=tmp_path)
    upgrade_database(settings)
    engine = make_engine(settings)
    try:
        with engine.connect() as conn, pytest.raises(DBAPIError) as err:
            conn.execute(
                text(
                    "INSERT INTO patient (mrn, display_name, birth_year, sex, weight_kg, "
                    "height_cm, affected_side, diagnosis, onset_months, therapist_id, "
                    "created_at, updated_at) VALUES (:m, :n, 1812, 'secretsex', 1, 1, 'x', '', "
                    "0, 1, '2026-01-01', '2026-01-01')"
                ),
                {"m": "SECRET-MRN-77", "n": "Secret Name"},
            )
        assert "SECRET-MRN-77" not in str(err.value)
        assert "Secret Name" not in str(err.value)
        assert "hidden" in str(err.value)
    finally:
        engine.dispose()


def test_a_report_with_very_long_notes_and_names_still_builds(served: Served) -> None:
    p = served.patient(display_name="N" * 200)
    for notes in ("word " * 400, "x" * 2000):
        r = served.http.post(
            f"/patients/{p['id']}/assessments",
            json={
                "instrument": "WMFT",
                "score": 40,
                "assessed_at": "2026-01-05T10:00:00Z",
                "notes": notes,
            },
            headers=served.h["t1"],
        )
        assert r.status_code == 201, r.text
    r = served.http.get(f"/patients/{p['id']}/report.pdf", headers=served.h["t1"])
    assert r.status_code == 200
    assert r.content.startswith(b"%PDF")
