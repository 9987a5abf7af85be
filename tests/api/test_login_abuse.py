"""Log-in abuse (issue 12, point 2): forwarded headers, the three limits, backoff, timing.

The forwarded-header and limit tests run ``reachassist serve`` as a real process (uvicorn's own
proxy-header handling is what is under test); the limiter's arithmetic is checked with a fake
clock; the timing test uses the real app in process on both databases.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.requests import Request

from backend.api.deps import client_addr
from backend.api.routes.auth import LoginLimiter, LoginLimits
from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.core.secret import KEY_FILE
from backend.main import create_app
from backend.models import AuditEvent
from backend.services.users import create_user, set_active
from tests.api.conftest import TEST_SETTINGS
from tests.api.helpers import PASSWORD
from tests.serving import Server

EMAIL = "real.user@clinic.example"


# -- the limiter, with a fake clock -------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_three_keys_backoff_doubles_expires_and_is_capped() -> None:
    clock = Clock()
    lim = LoginLimiter(
        LoginLimits(
            per_address_account=3,
            per_account=5,
            per_address=8,
            window_s=60,
            lockout_s=10,
            lockout_max_s=25,
        ),
        clock=clock,
    )
    # (address, account): 3 failures lock it for 10 s; other addresses are free
    for _ in range(3):
        assert lim.retry_after("a1", "u") == 0
        lim.failed("a1", "u")
    assert lim.retry_after("a1", "u") == 10
    assert lim.retry_after("a2", "u") == 0
    clock.t += 10.5
    assert lim.retry_after("a1", "u") == 0  # expired
    for _ in range(3):
        lim.failed("a1", "u")
    # the second lockout of the key doubles (the account key has 6 failures > 5 too)
    assert lim.retry_after("a1", "u") == 20
    clock.t += 21
    for _ in range(3):
        lim.failed("a1", "u")
    assert lim.retry_after("a1", "u") == 25  # capped at lockout_max_s

    # the account from many addresses, never 3 from one
    clock.t += 100
    other = LoginLimiter(lim.limits, clock=clock)
    for i in range(5):
        other.failed(f"x{i}", "victim")
    assert other.retry_after("x9", "victim") == 10  # any address
    assert other.retry_after("x9", "someone-else") == 0
    # the address across accounts (spraying): 8 names
    for i in range(8):
        other.failed("sprayer", f"name{i}")
    assert other.retry_after("sprayer", "never-tried") == 10
    assert other.retry_after("elsewhere", "never-tried") == 0


def test_a_success_clears_only_that_address_and_account() -> None:
    clock = Clock()
    lim = LoginLimiter(
        LoginLimits(per_address_account=3, per_account=5, per_address=100, lockout_s=5),
        clock=clock,
    )
    lim.failed("a1", "u")
    lim.failed("a1", "u")
    lim.succeeded("a1", "u")
    lim.failed("a1", "u")
    lim.failed("a1", "u")
    assert lim.retry_after("a1", "u") == 0  # the (address, account) count restarted
    lim.failed("a2", "u")  # but the account's own count did not: 5 >= 5
    assert lim.retry_after("a3", "u") == 5


def test_an_account_lock_lets_an_address_that_never_failed_try_once() -> None:
    """Failures from any addresses lock the account; an address that never failed with it may
    still try (the owner's right password gets in), and its first failure makes it one that
    failed, refused from then on like the others."""
    now = [0.0]
    lim = LoginLimiter(
        LoginLimits(per_address_account=3, per_account=4, per_address=100, lockout_s=60),
        clock=lambda: now[0],
    )
    for i in range(4):
        lim.failed(f"10.0.0.{i}", "a@x")
    assert lim.waits("10.0.0.0", "a@x") == (0.0, 60.0)  # the account's lock, not the address's
    assert not lim.clean("10.0.0.0", "a@x") and lim.clean("10.0.0.9", "a@x")
    lim.failed("10.0.0.9", "a@x")  # the one try from a clean address, wrong
    assert not lim.clean("10.0.0.9", "a@x")
    assert lim.clean("10.0.0.8", "a@x") and lim.clean("10.0.0.9", "b@x")
    assert lim.retry_after("10.0.0.9", "a@x") == 60.0


def test_old_keys_are_forgotten_and_memory_is_bounded() -> None:
    clock = Clock()
    lim = LoginLimiter(LoginLimits(window_s=10, lockout_max_s=10), clock=clock, max_keys=50)
    for i in range(200):
        lim.failed("a", f"name{i}")
    assert len(lim._keys) <= 50
    clock.t += 1000
    lim.failed("b", "c")
    assert len(lim._keys) <= 50 - 3  # idle keys dropped as new ones come


def _request_from(host: str) -> Request:
    return Request({"type": "http", "client": (host, 1234), "headers": []})


@pytest.mark.parametrize(
    ("host", "stored"),
    [
        ("127.0.0.1", "127.0.0.1"),
        ("2001:db8::1", "2001:db8::1"),
        ("2001:0db8:0000::0001", "2001:db8::1"),  # normalised
        ("x" * 105, None),
        ("10.0.0.1, 10.0.0.2", None),
        ("<script>", None),
        ("", None),
    ],
)
def test_the_client_address_is_validated_and_bounded(host: str, stored: str | None) -> None:
    assert client_addr(_request_from(host)) == stored


# -- a real server ------------------------------------------------------------------------------


def _prepare(tmp_path: Path) -> None:
    settings = Settings(DATA_DIR=tmp_path, DATABASE_URL=None)  # type: ignore[call-arg]
    upgrade_database(settings)
    engine = make_engine(settings)
    with Session(engine) as db:
        create_user(db, EMAIL, PASSWORD, "therapist")
        db.commit()
    engine.dispose()


def _audit_addrs(tmp_path: Path) -> list[tuple[str, str | None]]:
    engine = make_engine(Settings(DATA_DIR=tmp_path, DATABASE_URL=None))  # type: ignore[call-arg]
    with Session(engine) as db:
        rows = db.execute(
            select(AuditEvent.outcome, AuditEvent.client_addr)
            .where(AuditEvent.action == "login")
            .order_by(AuditEvent.id)
        ).all()
    engine.dispose()
    return [(r[0], r[1]) for r in rows]


def _env(tmp_path: Path, **kw: str) -> dict[str, str]:
    return {
        "DATA_DIR": str(tmp_path),
        "LIVE_VIEW": "false",
        **kw,
    }


@pytest.fixture
def server_factory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[tuple[Path, list[Server]]]:
    for var in ("SECRET_KEY", "TRUSTED_PROXIES", "DATABASE_URL"):
        monkeypatch.delenv(var, raising=False)  # the key file, no proxy, the SQLite file
    started: list[Server] = []
    _prepare(tmp_path)
    yield tmp_path, started
    for s in started:
        s.stop()


def _start(tmp_path: Path, started: list[Server], env: dict[str, str]) -> Server:
    server = Server(tmp_path, env)
    started.append(server)
    server.wait_healthy()
    return server


def _post(server: Server, user: str, password: str, xff: str | None = None) -> httpx.Response:
    headers = {"X-Forwarded-For": xff} if xff is not None else {}
    return httpx.post(
        f"{server.base}/api/v1/auth/token",
        data={"username": user, "password": password},
        headers=headers,
        timeout=10,
    )


def test_rotating_x_forwarded_for_does_not_bypass_the_limits(
    server_factory: tuple[Path, list[Server]],
) -> None:
    tmp_path, started = server_factory
    env = _env(
        tmp_path,
        LOGIN_FAILURES_PER_ADDRESS_ACCOUNT="5",
        LOGIN_FAILURES_PER_ADDRESS="10",
        LOGIN_FAILURES_PER_ACCOUNT="1000",
    )
    server = _start(tmp_path, started, env)
    codes = [
        _post(server, EMAIL, "wrong-password-1", f"203.0.113.{i}").status_code for i in range(8)
    ]
    assert codes == [401] * 5 + [429] * 3  # the header changes nothing: one address
    # spraying other names, rotating the header, some of it long junk: the address's own limit
    spray = [
        _post(
            server,
            f"user{i}@clinic.example",
            "wrong-password-1",
            ("z" * 105) if i % 2 else f"198.51.100.{i}",
        )
        for i in range(10)
    ]
    assert [r.status_code for r in spray] == [401] * 5 + [429] * 5
    assert int(spray[-1].headers["Retry-After"]) >= 1
    key = (tmp_path / KEY_FILE).read_text().strip()
    log = server.output()
    assert key not in log  # the generated key is never logged
    rows = _audit_addrs(tmp_path)
    assert len(rows) == 18
    assert {addr for _, addr in rows} == {"127.0.0.1"}  # the socket's peer, never the header


# 1 s lockouts, read across several real log-ins (argon2 each): a loaded host outran the lock
# (CI of 2026-12-22)
@pytest.mark.timing
def test_trusted_proxy_per_account_and_spray_limits_with_expiring_backoff(
    server_factory: tuple[Path, list[Server]],
) -> None:
    tmp_path, started = server_factory
    env = _env(
        tmp_path,
        TRUSTED_PROXIES="127.0.0.1",
        LOGIN_FAILURES_PER_ADDRESS_ACCOUNT="3",
        LOGIN_FAILURES_PER_ACCOUNT="4",
        LOGIN_FAILURES_PER_ADDRESS="6",
        LOGIN_WINDOW_SECONDS="120",
        LOGIN_LOCKOUT_SECONDS="1",
        LOGIN_LOCKOUT_MAX_SECONDS="8",
    )
    server = _start(tmp_path, started, env)

    # the account from four addresses (one failure each): locked, for the 1 s the 429 names,
    # for those addresses even with the right password (a wrong one from any address:
    # test_an_account_lock_lets_an_address_that_never_failed_try_once)
    for i in range(1, 5):
        assert _post(server, EMAIL, "wrong-password-1", f"10.0.0.{i}").status_code == 401
    locked = _post(server, EMAIL, PASSWORD, "10.0.0.1")
    assert locked.status_code == 429
    assert locked.headers["Retry-After"] == "1"
    assert "try again in 1 s" in locked.json()["detail"]
    # the owner from an address that never failed: in, the lock notwithstanding (strangers
    # failing from elsewhere cannot keep them out)
    assert _post(server, EMAIL, PASSWORD, "10.0.0.5").status_code == 200
    time.sleep(float(locked.headers["Retry-After"]) + 0.2)
    assert _post(server, EMAIL, PASSWORD, "10.0.0.6").status_code == 200  # it expired

    # spraying names from one address: 6 failures lock that address, not others
    codes = [
        _post(server, f"n{i}@clinic.example", "pw-guess-123", "10.9.9.9").status_code
        for i in range(8)
    ]
    assert codes == [401] * 6 + [429] * 2
    assert _post(server, "n0@clinic.example", "pw-guess-123", "10.9.9.8").status_code == 401
    time.sleep(1.2)
    codes = [
        _post(server, f"m{i}@clinic.example", "pw-guess-123", "10.9.9.9").status_code
        for i in range(6)
    ]
    assert codes == [401] * 6
    again = _post(server, "m9@clinic.example", "pw-guess-123", "10.9.9.9")
    assert again.status_code == 429 and again.headers["Retry-After"] == "2"  # doubled

    # a proxy passing junk on: stored as no address, never 105 characters in a 64 one
    assert _post(server, "j@clinic.example", "pw-guess-123", "j" * 105).status_code == 401
    server.output()
    rows = _audit_addrs(tmp_path)
    addrs = [a for _, a in rows]
    assert addrs[:7] == [
        *("10.0.0.1", "10.0.0.2", "10.0.0.3", "10.0.0.4", "10.0.0.1", "10.0.0.5", "10.0.0.6")
    ]
    assert [o for o, _ in rows[:7]] == ["denied"] * 4 + ["rate_limited", "ok", "ok"]
    assert "10.9.9.9" in addrs and "10.9.9.8" in addrs and "127.0.0.1" not in addrs
    assert rows[-1] == ("denied", None)


# -- timing -------------------------------------------------------------------------------------


@pytest.fixture
def timing_client(database_url: str, tmp_path: Path) -> Iterator[TestClient]:
    app = create_app(
        Settings(
            DATABASE_URL=database_url,
            SECRET_KEY="t" * 40,
            DATA_DIR=tmp_path,
            LOGIN_FAILURES_PER_ADDRESS_ACCOUNT=100,
            LOGIN_FAILURES_PER_ACCOUNT=1000,
            LOGIN_FAILURES_PER_ADDRESS=10000,
            **TEST_SETTINGS,  # type: ignore[arg-type]
        )
    )
    with TestClient(app) as c:
        with app.state.sessionmaker() as db:
            create_user(db, EMAIL, PASSWORD, "therapist")
            gone = create_user(db, "gone@clinic.example", PASSWORD, "therapist")
            set_active(db, gone, False)
            db.commit()
        yield c


@pytest.mark.timing
def test_unknown_inactive_and_known_accounts_take_the_same_time(timing_client: TestClient) -> None:
    c = timing_client
    cases = {
        "known, wrong password": (EMAIL, "wrong-password-1"),
        "unknown": ("nobody@clinic.example", "wrong-password-1"),
        "inactive, right password": ("gone@clinic.example", PASSWORD),
        "not an address": ("nobody", "wrong-password-1"),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(2):  # warm-up
        for user, pw in cases.values():
            c.post("/api/v1/auth/token", data={"username": user, "password": pw})
    for _ in range(15):  # interleaved, so drift of the machine hits all alike
        for name, (user, pw) in cases.items():
            t0 = time.perf_counter()
            r = c.post("/api/v1/auth/token", data={"username": user, "password": pw})
            times[name].append(time.perf_counter() - t0)
            assert r.status_code == 401, (name, r.text)
    medians = {k: statistics.median(v) for k, v in times.items()}
    known = medians["known, wrong password"]
    assert known > 0.005, medians  # an argon2 verification did happen
    for m in medians.values():
        assert abs(m - known) <= 0.2 * max(m, known), medians
