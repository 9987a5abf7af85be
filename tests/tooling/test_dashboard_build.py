"""The dashboard's generated API client is current, and the app serves the built dashboard."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.cli import openapi_schema
from backend.core.config import Settings
from backend.main import create_app

ROOT = Path(__file__).resolve().parents[2]
FRONTEND = ROOT / "frontend"


def test_the_committed_openapi_schema_is_the_apps() -> None:
    committed = json.loads((FRONTEND / "openapi.json").read_text())
    assert committed == json.loads(json.dumps(openapi_schema())), (
        "frontend/openapi.json is stale: run `make client` and commit the result"
    )


def test_the_generated_client_types_match_the_schema(tmp_path: Path) -> None:
    tool = FRONTEND / "node_modules" / ".bin" / "openapi-typescript"
    assert tool.exists(), "frontend/node_modules is missing: make test runs npm ci first"
    out = tmp_path / "schema.d.ts"
    subprocess.run(
        [str(tool), str(FRONTEND / "openapi.json"), "-o", str(out)],
        check=True,
        capture_output=True,
        cwd=FRONTEND,
    )
    assert out.read_text() == (FRONTEND / "src" / "api" / "schema.d.ts").read_text(), (
        "frontend/src/api/schema.d.ts is stale: run `make client` and commit the result"
    )


@pytest.fixture
def dashboard(tmp_path: Path) -> TestClient:
    dist = tmp_path / "dist"
    (dist / "assets").mkdir(parents=True)
    (dist / "index.html").write_text("<!doctype html><div id=root></div>")
    (dist / "assets" / "app-1.js").write_text("console.log(1)")
    (tmp_path / "secret.txt").write_text("outside")
    app = create_app(
        Settings(DATA_DIR=tmp_path, FRONTEND_DIST=dist, LIVE_VIEW=False),  # type: ignore[call-arg]
        migrate=True,
    )
    return TestClient(app)


def test_the_app_serves_the_dashboard_and_its_client_routes(dashboard: TestClient) -> None:
    with dashboard as c:
        r = c.get("/")
        assert r.status_code == 200 and "id=root" in r.text
        assert c.get("/patients/12/edit").text == r.text  # a client-side route: index.html
        csp = r.headers["content-security-policy"]
        assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp
        assert r.headers["x-content-type-options"] == "nosniff"
        a = c.get("/assets/app-1.js")
        assert a.status_code == 200 and "immutable" in a.headers["cache-control"]
        assert c.get("/../secret.txt").status_code in (200, 404)
        assert "outside" not in c.get("/..%2fsecret.txt").text
        missing = c.get("/api/v1/no-such-route")
        assert missing.status_code == 404 and missing.json()["detail"]
        assert c.get("/api/v1/health").status_code == 200


def test_without_a_build_the_root_says_how_to_build(tmp_path: Path) -> None:
    app = create_app(
        Settings(DATA_DIR=tmp_path, FRONTEND_DIST=tmp_path / "none", LIVE_VIEW=False),  # type: ignore[call-arg]
    )
    with TestClient(app) as c:
        r = c.get("/")
        assert r.status_code == 503 and "make run" in r.text


def test_vitest_unit_tests_pass() -> None:
    """The dashboard's own unit tests (form validation, status panel) in the suite."""
    assert shutil.which("npm"), "npm is missing: the dashboard cannot be built or tested"
    r = subprocess.run(
        ["npm", "test", "--silent"], cwd=FRONTEND, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "passed" in r.stdout
