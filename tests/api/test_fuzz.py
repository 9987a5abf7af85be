"""The API fuzzer in the suite: schemathesis against the running server's OpenAPI schema, with a
valid token and every check on (the ones this API answers differently by design are named in
``tests/api/schemathesis.toml``, each with its reason). A failure prints schemathesis' report."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server, database_with_users

CONFIG = Path(__file__).with_name("schemathesis.toml")
#: examples per operation and phase: bounded, so the run takes a few minutes on this machine
MAX_EXAMPLES = int(os.environ.get("FUZZ_MAX_EXAMPLES", "25"))


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str, Path]]:
    tmp = tmp_path_factory.mktemp("fuzz")
    url = f"sqlite:///{tmp / 'reachassist.db'}"
    # an admin: every route answers it (the user administration included)
    database_with_users(url, tmp, {"fuzz@c.example": "admin"})
    env = {
        "DATABASE_URL": url,
        "DATA_DIR": str(tmp),
        "LIVE_VIEW": "false",
        # the fuzzer sends thousands of requests from one address: keep the login limits out
        # of its way (they are tested on their own)
        "LOGIN_FAILURES_PER_ADDRESS": "10000",
        "LOGIN_FAILURES_PER_ACCOUNT": "1000",
        "LOGIN_FAILURES_PER_ADDRESS_ACCOUNT": "100",
    }
    server = Server(tmp, env)
    try:
        server.wait_healthy()
        h = server.login("fuzz@c.example", PASSWORD)
        # real records for the id routes to find: a patient with a finished session
        http = httpx.Client(base_url=server.base + "/api/v1", headers=h, timeout=60)
        pid = http.post("/patients", json=PATIENT).json()["id"]
        sid = http.post("/sessions", json=body(pid, trials=2)).json()["id"]
        http.post(f"/sessions/{sid}/start")
        http.close()
        yield server, h["Authorization"], tmp
    finally:
        server.stop()


def test_schemathesis_finds_no_failure(fuzzed: tuple[Server, str, Path]) -> None:
    server, auth, tmp = fuzzed
    exe = Path(sys.executable).with_name("schemathesis")
    report = tmp / "schemathesis"
    cmd = [
        str(exe),
        "--config-file",
        str(CONFIG),
        "run",
        f"{server.base}/api/v1/openapi.json",
        "--checks",
        "all",
        # DELETE /patients/{id} archives a patient by design (a clinic never deletes a health
        # record; an archived record stays readable and can be restored), which this one check
        # reads as a use after free
        "--exclude-checks",
        "use_after_free",
        "--header",
        f"Authorization: {auth}",
        "--max-examples",
        str(MAX_EXAMPLES),
        "--seed",
        "1",
        # one worker: schemathesis' coverage phase compiles schemas in its threads, and CPython
        # 3.11 can fail that under concurrency ("AST constructor recursion depth mismatch")
        "--workers",
        "1",
        "--report",
        "junit",
        "--report-dir",
        str(report),
    ]
    done = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=1500,
        check=False,
        cwd=tmp,
        stdin=subprocess.DEVNULL,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-20000:]
    # it did run: operations were tested, and the server answered them
    assert "passed" in out.lower()
    log = server.output()
    assert "Traceback" not in log, log[-5000:]
