"""docker-compose.yml: the parts that can be checked without a Docker engine (none runs on these
machines): its structure, and the app's health check run for real against a served app."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from tests.serving import Server

ROOT = Path(__file__).resolve().parents[2]


def compose() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_has_postgres_the_app_health_checks_and_volumes() -> None:
    c = compose()
    db, app = c["services"]["db"], c["services"]["app"]
    assert db["image"].startswith("postgres:") and "pg_isready" in str(db["healthcheck"])
    assert app["depends_on"]["db"]["condition"] == "service_healthy"
    assert app["environment"]["ENVIRONMENT"] == "production"
    assert app["environment"]["DATABASE_URL"].startswith("postgresql+psycopg://")
    assert "${SECRET_KEY:?" in app["environment"]["SECRET_KEY"]  # no default secret
    assert any(v.startswith("appdata:") for v in app["volumes"]) and "appdata" in c["volumes"]
    assert any(v.startswith("pgdata:") for v in db["volumes"])
    # one published port: the live view needs none of its own
    assert [p.rsplit(":", 2)[-2:] for p in app["ports"]] == [["8000", "8000"]]
    assert not any(k.startswith("RERUN_") for k in app["environment"])
    assert "serve" in app["command"]


def test_the_app_health_check_passes_against_a_served_app_and_fails_without(
    tmp_path: Path,
) -> None:
    cmd = compose()["services"]["app"]["healthcheck"]["test"]
    assert cmd[:3] == ["CMD", "python", "-c"]
    server = Server(tmp_path, {"DATA_DIR": str(tmp_path)})
    try:
        server.wait_healthy()
        code = cmd[3].replace("127.0.0.1:8000", f"127.0.0.1:{server.port}")
        assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0
    finally:
        server.stop()
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode != 0


def test_the_dockerfile_builds_the_dashboard_and_runs_unprivileged() -> None:
    text = (ROOT / "Dockerfile").read_text()
    stages = [line.split() for line in text.splitlines() if line.startswith("FROM ")]
    assert stages[0][1].startswith("node:20") and stages[0][-1] == "dashboard"
    assert stages[-1][1].startswith("python:3.11")
    assert "npm ci" in text and "npm run build" in text
    assert "COPY --from=dashboard /frontend/dist frontend/dist" in text
    assert "FRONTEND_DIST=/app/frontend/dist" in text
    assert "USER reachassist" in text
    # the compiled loop is built in its own stage, from the same sources, and copied in
    assert ["FROM", "python:3.11", "AS", "native"] in stages
    assert "scripts/build_native.py" in text
    assert "COPY --from=native /app/build/native build/native" in text
    # what the image copies exists in the repository
    for path in (
        "frontend/package-lock.json",
        "backend",
        "migrations",
        "alembic.ini",
        "uv.lock",
        "scripts/build_native.py",
    ):
        assert (ROOT / path).exists(), path
