"""The service skeleton through the real app."""

from __future__ import annotations

from fastapi.testclient import TestClient

from backend import __version__
from backend.core.config import Settings
from backend.main import create_app


def test_health_reports_status_and_version(database_url: str) -> None:
    with TestClient(create_app(Settings(DATABASE_URL=database_url))) as client:
        r = client.get("/api/v1/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": __version__}
    assert __version__ == "0.1.0"


def test_openapi_docs_served(database_url: str) -> None:
    with TestClient(create_app(Settings(DATABASE_URL=database_url))) as client:
        docs = client.get("/docs")
        schema = client.get("/api/v1/openapi.json")
    assert docs.status_code == 200
    assert "swagger" in docs.text.lower()
    assert schema.status_code == 200
    assert "/api/v1/health" in schema.json()["paths"]


def test_unknown_route_is_a_clear_404(database_url: str) -> None:
    with TestClient(create_app(Settings(DATABASE_URL=database_url))) as client:
        r = client.get("/api/v1/nope")
    assert r.status_code == 404
    assert r.json() == {"detail": "Not Found"}
