"""Run ``reachassist serve`` as a real process for the tests that need one (start-up, crash)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import httpx


def database_with_users(url: str, data_dir: Path, users: Mapping[str, str]) -> None:
    """Migrate the database at ``url`` and create ``users`` (e-mail -> role), each with the
    tests' password, before a server is started on it."""
    from sqlalchemy.orm import Session as OrmSession

    from backend.core.config import Settings
    from backend.core.db import make_engine, upgrade_database
    from backend.services.users import create_user
    from tests.api.helpers import PASSWORD

    settings = Settings(DATABASE_URL=url, DATA_DIR=data_dir)
    upgrade_database(settings)
    engine = make_engine(settings)
    try:
        with OrmSession(engine) as db:
            for email, role in users.items():
                create_user(db, email, PASSWORD, role)
            db.commit()
    finally:
        engine.dispose()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``reachassist serve`` in a subprocess, answering on ``base``."""

    def __init__(self, cwd: Path, env: dict[str, str], args: Sequence[str] = ()) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        full_env = {**os.environ, "ENVIRONMENT": "development", **env}
        if "DATABASE_URL" not in env:
            full_env.pop("DATABASE_URL", None)
        exe = Path(sys.executable).with_name("reachassist")
        # the log goes to a file: a pipe nobody reads fills up and blocks the server
        self.log_path = cwd / f"server-{self.port}.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115 - closed in output()/stop()
        self.proc = subprocess.Popen(
            [str(exe), "serve", "--host", "127.0.0.1", "--port", str(self.port), *args],
            cwd=cwd,
            env=full_env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def wait_healthy(self, timeout: float = 60.0) -> httpx.Response:
        deadline = time.monotonic() + timeout
        while True:
            try:
                return httpx.get(f"{self.base}/api/v1/health", timeout=1)
            except httpx.TransportError:
                if self.proc.poll() is not None:
                    raise AssertionError(f"the service exited:\n{self.output()}") from None
                assert time.monotonic() < deadline, f"no answer in {timeout} s:\n{self.output()}"
                time.sleep(0.2)

    def output(self) -> str:
        """Stop the server; its whole log."""
        self.stop()
        return self.log_path.read_text()

    def login(self, email: str, password: str) -> dict[str, str]:
        """The bearer header of a user."""
        r = httpx.post(
            f"{self.base}/api/v1/auth/token", data={"username": email, "password": password}
        )
        assert r.status_code == 200, r.text
        return {"Authorization": f"Bearer {r.json()['access_token']}"}

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)
        self._log.close()

    def kill(self) -> None:
        self.proc.kill()  # SIGKILL: no shutdown code runs
        self.proc.wait(timeout=10)
        self._log.close()
