"""The watchdogs tell a hung peer from a busy one (``backend.runtime.procstate``).

Silence alone cannot: a service or worker the machine has not given a CPU to for a moment is
silent too. A silent peer with a runnable thread gets a bounded grace; a stopped (SIGSTOP) or
all-asleep (deadlocked) one none. Checked here with real processes: a busy loop, a sleeper, a
stopped one, and the worker's own listener against each.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from backend.runtime.channel import (
    HEARTBEAT_TIMEOUT_S,
    SERVICE_BUSY_GRACE_S,
    SessionConfig,
    WorkerArgs,
)
from backend.runtime.pacing import SharedEstop
from backend.runtime.procstate import peer_state
from backend.runtime.worker import Worker

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


@contextmanager
def peer(kind: str) -> Iterator[int]:
    code = {"busy": "while True: pass", "asleep": "import time; time.sleep(60)"}
    proc = subprocess.Popen([sys.executable, "-c", code["busy" if kind == "busy" else "asleep"]])
    try:
        time.sleep(0.3)  # started
        if kind == "stopped":
            os.kill(proc.pid, signal.SIGSTOP)
            time.sleep(0.05)
        yield proc.pid
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize(
    ("kind", "state"), [("busy", "runnable"), ("asleep", "sleeping"), ("stopped", "stopped")]
)
def test_the_state_of_a_peer(kind: str, state: str) -> None:
    with peer(kind) as pid:
        deadline = time.monotonic() + 3
        while peer_state(pid) != state:  # a busy loop may wait for a CPU: still runnable
            assert time.monotonic() < deadline, (kind, peer_state(pid))
            time.sleep(0.01)


def test_a_process_that_is_gone_and_no_pid() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    assert peer_state(proc.pid) == "gone"
    assert peer_state(0) == "unknown"


CONFIG = SessionConfig(
    task="table_to_mouth",
    controller="fasf_aan",
    trials=2,
    seed=0,
    speed="realtime",
    device="exoskeleton",
    params={},
    sim_profile="P07",
    controller_version="test",
    params_hash="test",
    sim_model_version="test",
)


#: how long the worker holds the arm for a silent service here before it gives the session up
HOLD_S = 0.5


def held_then_left(service_pid: int) -> tuple[float, float, str]:
    """A worker's listener hearing nothing from ``service_pid``: when it held the arm (a
    protective stop, the session kept for the therapist), when it then gave the session up,
    and why."""
    here, there = multiprocessing.Pipe(duplex=True)
    args = WorkerArgs(1, 1, CONFIG, 8, "/nonexistent", service_pid=service_pid, hold_s=HOLD_S)
    worker = Worker(args, there, SharedEstop(None))
    t0 = time.monotonic()
    listener = threading.Thread(target=worker._listen, daemon=True)
    listener.start()
    while worker.flag.kind != "protective":  # zero assistance, the arm held
        assert time.monotonic() - t0 < 10, "the watchdog never acted"
        time.sleep(0.002)
    assert worker.orphaned is None and worker.unheard_since is not None  # held, not given up
    # when the worker held the arm, by its own clock: this loop sees it a little later (a
    # descheduled test thread would make the hold look longer and the wait after it shorter)
    held = worker.unheard_since - t0
    listener.join(10)
    assert not listener.is_alive(), "the worker never gave the silent service up"
    left = time.monotonic() - t0
    worker.done.set()
    here.close()
    assert worker.orphaned is not None
    return held, left, worker.orphaned


@pytest.mark.parametrize("kind", ["asleep", "stopped"])
def test_a_hung_service_is_held_for_after_250_ms_then_left(kind: str) -> None:
    with peer(kind) as pid:
        held, left, why = held_then_left(pid)
    assert "no heartbeat from the service" in why
    assert HEARTBEAT_TIMEOUT_S <= held < HEARTBEAT_TIMEOUT_S + 0.2, held
    assert held + HOLD_S <= left < held + HOLD_S + 0.2, (held, left)


def test_a_busy_service_has_a_grace_then_is_held_for_all_the_same() -> None:
    with peer("busy") as pid:
        held, left, why = held_then_left(pid)
    assert "no heartbeat from the service" in why
    assert SERVICE_BUSY_GRACE_S <= held < SERVICE_BUSY_GRACE_S + 0.3, held
    assert held + HOLD_S <= left < held + HOLD_S + 0.3, (held, left)
