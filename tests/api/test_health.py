"""The service skeleton through the real app."""

from __future__ import annotations

from fastapi.testclient import TestClient

from backend import __version__
from backend.main import create_app


def test_health_reports_status_and_version() -> None:
    with TestClient(create_app()) as client:
        r = client.get("/api/v1/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": __version__}
    assert __version__ == "0.1.0"


def test_openapi_docs_served() -> None:
    with TestClient(create_app()) as client:
        docs = client.get("/docs")
        schema = client.get("/api/v1/openapi.json")
    assert docs.status_code == 200
    assert "swagger" in docs.text.lower()
    assert schema.status_code == 200
    assert "/api/v1/health" in schema.json()["paths"]


def test_unknown_route_is_a_clear_404() -> None:
    with TestClient(create_app()) as client:
        r = client.get("/api/v1/nope")
    assert r.status_code == 404
    assert r.json() == {"detail": "Not Found"}
