"""GET /metrics: Prometheus text behind a token, with session, queue and latency figures."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from backend.core.config import Settings
from backend.main import create_app
from tests.api.conftest import TEST_SETTINGS
from tests.api.helpers import SECRET, body, wait_for


def samples(text: str) -> dict[str, list[tuple[dict[str, str], float]]]:
    out: dict[str, list[tuple[dict[str, str], float]]] = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out.setdefault(s.name, []).append((s.labels, s.value))
    return out


def _admin(c: TestClient) -> dict[str, str]:
    from backend.services.users import create_user
    from tests.api.helpers import PASSWORD

    with c.app.state.sessionmaker() as db:
        create_user(db, "ops@c.example", PASSWORD, "admin")
        db.commit()
    tok = c.post(
        "/api/v1/auth/token", data={"username": "ops@c.example", "password": PASSWORD}
    ).json()["access_token"]
    return {"Authorization": f"Bearer {tok}"}


def test_metrics_need_an_admin_or_the_scraper_and_report_sessions_and_latency(ctx: tuple) -> None:
    c, h, pid = ctx
    assert c.get("/api/v1/metrics").status_code == 401
    assert c.get("/api/v1/metrics", headers={"Authorization": "Bearer x"}).status_code == 401
    # a therapist sees session ids of their own sessions only: not the service's metrics
    assert c.get("/api/v1/metrics", headers=h["t1"]).status_code == 403
    ops = _admin(c)
    for _ in range(3):
        c.get(f"/api/v1/patients/{pid}", headers=h["t1"])
    r = c.get("/api/v1/metrics", headers=ops)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    m = samples(r.text)
    assert m["reachassist_sessions_running"] == [({}, 0.0)]
    # the service's own memory (an operator's alert on a slow growth: docs/operations.md)
    assert m["process_resident_memory_bytes"][0][1] > 10e6
    routes = {lab["route"] for lab, _ in m["reachassist_http_request_duration_seconds_count"]}
    assert "/api/v1/patients/{patient_id}" in routes  # the template, never an id
    assert not any(str(pid) in route.split("/") for route in routes)
    count = next(
        v
        for lab, v in m["reachassist_http_request_duration_seconds_count"]
        if lab["route"] == "/api/v1/patients/{patient_id}" and lab["status"] == "200"
    )
    assert count == 3

    sid = c.post("/api/v1/sessions", json=body(pid, speed="realtime"), headers=h["t1"]).json()["id"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    time.sleep(0.5)
    m = samples(c.get("/api/v1/metrics", headers=ops).text)
    assert m["reachassist_sessions_running"] == [({}, 1.0)]
    assert [lab["session_id"] for lab, _ in m["reachassist_session_queue_depth"]] == [str(sid)]
    assert m["reachassist_live_view_streams_open"] == [({}, 0.0)]  # no viewer open
    c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])
    wait_for(c, h["t1"], sid, {"stopped"})
    time.sleep(0.3)
    m = samples(c.get("/api/v1/metrics", headers=ops).text)
    assert m["reachassist_sessions_running"] == [({}, 0.0)]
    assert "reachassist_session_queue_depth" not in m
    assert [lab["session_id"] for lab, _ in m["reachassist_tick_deadline_misses_total"]] == [
        str(sid)
    ]


def test_a_scraper_token(database_url: str, tmp_path: Path) -> None:
    app = create_app(
        Settings(
            DATABASE_URL=database_url,
            SECRET_KEY=SECRET,
            DATA_DIR=tmp_path,
            METRICS_TOKEN="scrape-" + "s" * 30,
            **TEST_SETTINGS,  # type: ignore[arg-type]
        )
    )
    with TestClient(app) as c:
        ok = c.get("/api/v1/metrics", headers={"Authorization": "Bearer scrape-" + "s" * 30})
        assert ok.status_code == 200 and "reachassist_sessions_running 0.0" in ok.text
        bad = c.get("/api/v1/metrics", headers={"Authorization": "Bearer scrape-wrong"})
        assert bad.status_code == 401


@pytest.mark.parametrize("empty", ["", "   "])
def test_an_empty_scraper_token_opens_nothing(empty: str, tmp_path: Path) -> None:
    """The Compose file passes ``METRICS_TOKEN: ${METRICS_TOKEN:-}``: unset, it is an empty
    string, which matched a request with no token at all (the metrics answered anyone)."""
    settings = Settings(
        DATABASE_URL=f"sqlite:///{tmp_path / 'm.db'}",
        SECRET_KEY=SECRET,
        DATA_DIR=tmp_path,
        METRICS_TOKEN=empty,
        **TEST_SETTINGS,  # type: ignore[arg-type]
    )
    assert settings.metrics_token is None
    with TestClient(create_app(settings)) as c:
        for headers in ({}, {"Authorization": "Bearer "}, {"Authorization": f"Bearer {empty}"}):
            r = c.get("/api/v1/metrics", headers=headers)
            assert r.status_code == 401, (headers, r.status_code)
