"""Two ``reachassist serve`` instances against one PostgreSQL database (different ports and data
directories, one signing key): never two sessions on one device unit, either instance answers
reads for every session, commands and e-stops reach the instance that runs the session, and the
unit comes free when that instance dies."""

from __future__ import annotations

import secrets
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.api.helpers import PASSWORD, PATIENT, body
from tests.databases import fresh_database
from tests.serving import Server, database_with_users

EMAIL = "two@instances.example"


@pytest.fixture
def pg_url(tmp_path: Path) -> Iterator[str]:
    with fresh_database("postgresql", tmp_path) as url:
        yield url


class Pair:
    def __init__(self, url: str, root: Path) -> None:
        database_with_users(url, root, {EMAIL: "therapist"})
        key = secrets.token_urlsafe(48)  # one signing key: a token of one is valid on both
        self.servers: list[Server] = []
        for name in ("a", "b"):
            data = root / name
            data.mkdir()
            env = {
                "DATABASE_URL": url,
                "DATA_DIR": str(data),
                "SECRET_KEY": key,
                "SIM_DEVICE_UNITS": "1",
                "SESSION_RUNTIME": "process",
            }
            self.servers.append(Server(data, env))
        for s in self.servers:
            s.wait_healthy()
        self.h = self.servers[0].login(EMAIL, PASSWORD)
        self.patient = self.post(0, "/patients", json=PATIENT).json()["id"]

    def post(self, k: int, path: str, **kw: Any) -> httpx.Response:
        return httpx.post(f"{self.servers[k].base}/api/v1{path}", headers=self.h, timeout=30, **kw)

    def get(self, k: int, path: str) -> httpx.Response:
        return httpx.get(f"{self.servers[k].base}/api/v1{path}", headers=self.h, timeout=30)

    def session(self, k: int = 0, **kw: Any) -> int:
        r = self.post(k, "/sessions", json=body(self.patient, **kw))
        assert r.status_code == 201, r.text
        return int(r.json()["id"])

    def wait(self, k: int, sid: int, want: set[str], timeout: float = 60) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            row = dict(self.get(k, f"/sessions/{sid}").json())
            if row["status"] in want:
                return row
            assert time.monotonic() < deadline, (row["status"], row["status_reason"], row)
            time.sleep(0.05)

    def stop(self) -> None:
        for s in self.servers:
            s.stop()


@pytest.fixture
def pair(pg_url: str, tmp_path: Path) -> Iterator[Pair]:
    p = Pair(pg_url, tmp_path)
    yield p
    p.stop()


def test_one_unit_runs_one_session_whichever_instance_starts_it(pair: Pair) -> None:
    first = pair.session(speed="realtime", trials=5)
    assert pair.post(0, f"/sessions/{first}/start").status_code == 202
    # the other instance cannot start a second session on the one exoskeleton
    second = pair.session(speed="realtime", trials=5)
    r = pair.post(1, f"/sessions/{second}/start")
    assert r.status_code == 409 and "in use" in r.json()["detail"], r.text
    # nor start the running session again
    r = pair.post(1, f"/sessions/{first}/start")
    assert r.status_code == 409, r.text
    # either instance answers reads for the running session, and counts the unit in use
    for k in (0, 1):
        assert pair.get(k, f"/sessions/{first}").json()["status"] == "running"
        assert pair.get(k, f"/sessions/{first}/trials").status_code == 200
        exo = next(d for d in pair.get(k, "/devices").json() if d["id"] == "exoskeleton")
        assert exo["units_in_use"] == 1, (k, exo)
    # a stop sent to the instance that does not run it reaches the one that does
    assert pair.post(1, f"/sessions/{first}/stop").status_code == 202
    pair.wait(1, first, {"stopped"})
    # the unit is free: the second session runs, started on the other instance
    assert pair.post(1, f"/sessions/{second}/start").status_code == 202, "unit not freed"
    pair.wait(0, second, {"running"})
    trials = pair.get(0, f"/sessions/{second}/trials")
    assert trials.status_code == 200


def test_concurrent_starts_on_both_instances_take_the_unit_once(pair: Pair) -> None:
    ids = [pair.session(speed="realtime", trials=5) for _ in range(6)]

    def start(item: tuple[int, int]) -> int:
        k, sid = item
        return pair.post(k, f"/sessions/{sid}/start").status_code

    with ThreadPoolExecutor(6) as pool:
        codes = list(pool.map(start, [(k % 2, sid) for k, sid in enumerate(ids)]))
    # one start wins; the others are refused (409: the unit is in use) or told to retry (429:
    # that instance was busy starting the winner)
    assert codes.count(202) == 1 and all(c in (409, 429) for c in codes if c != 202), codes
    running = [sid for sid in ids if pair.get(1, f"/sessions/{sid}").json()["status"] == "running"]
    assert len(running) == 1
    for sid in running:
        pair.post(0, f"/sessions/{sid}/stop")


def test_an_estop_on_the_other_instance_zeroes_the_assistance(pair: Pair) -> None:
    sid = pair.session(speed="realtime", trials=5, sim_profile="P05")
    assert pair.post(0, f"/sessions/{sid}/start").status_code == 202
    pair.wait(1, sid, {"running"})
    time.sleep(0.5)
    t0 = time.monotonic()
    r = pair.post(1, f"/sessions/{sid}/estop")
    assert r.status_code == 202, r.text
    row = pair.wait(1, sid, {"e_stopped"}, timeout=5)
    assert time.monotonic() - t0 < 2.0
    assert EMAIL in row["status_reason"]


def test_when_an_instance_dies_its_unit_comes_free_and_its_session_is_interrupted(
    pair: Pair,
) -> None:
    sid = pair.session(speed="realtime", trials=5)
    assert pair.post(0, f"/sessions/{sid}/start").status_code == 202
    pair.wait(1, sid, {"running"})
    pair.servers[0].kill()  # its connection closes: the database releases its locks
    row = pair.wait(1, sid, {"interrupted"}, timeout=15)
    assert "stopped while it ran" in row["status_reason"]
    nxt = pair.session(1, speed="as_fast_as_possible", trials=2)
    r = pair.post(1, f"/sessions/{nxt}/start")
    assert r.status_code == 202, r.text
    assert pair.wait(1, nxt, {"completed", "failed"})["status"] == "completed"


def test_a_change_of_the_maximum_on_the_other_instance_reaches_the_loop(pair: Pair) -> None:
    """Asked of the instance that does not run the session: stored there, relayed, taken by the
    device worker's loop between trials (over its pipe), and stored back by the writer."""
    sid = pair.session(speed=8.0, trials=3, sim_profile="P01")
    assert pair.post(0, f"/sessions/{sid}/start").status_code == 202
    pair.wait(1, sid, {"running"})
    r = pair.post(1, f"/sessions/{sid}/changes", json={"name": "tau0", "value": 2.0})
    assert r.status_code == 202, r.text
    pair.wait(0, sid, {"completed"}, timeout=120)
    (change,) = pair.get(0, f"/sessions/{sid}/changes").json()
    assert change["status"] == "applied", change
    assert (change["old_value"], change["new_value"]) == (3.5, 2.0)
    first = change["from_trial"]
    trials = {t["index"]: t for t in pair.get(1, f"/sessions/{sid}/trials").json()}
    for index in range(max(first, 2), 4):
        assert trials[index]["tau_aan_nm"] == pytest.approx(2.0 * (1 - trials[index - 1]["fa"] / 4))
