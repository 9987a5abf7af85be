"""A real Ray cluster of several nodes on this machine: ``ray start --head`` and ``ray start
--address`` for each further node, one CPU each, every node held by its own blocking command
(``--block``) so that leaving the context stops exactly the nodes it started.

Used by the population benchmark and by the two-node test (tests/studies/test_population.py).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_bin() -> str:
    return str(Path(sys.executable).with_name("ray"))


def _alive_nodes(address: str, env: dict[str, str]) -> int:
    r = subprocess.run(
        [_ray_bin(), "status", "--address", address],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        check=False,
    )
    return r.stdout.split("Pending:")[0].count(" node_") if r.returncode == 0 else 0


@contextmanager
def local_cluster(
    nodes: int = 2, cpus_per_node: int = 1, timeout_s: float = 120.0
) -> Iterator[str]:
    """Start ``nodes`` Ray nodes on 127.0.0.1; yield the head's address (``HOST:PORT``)."""
    port = _free_port()
    address = f"127.0.0.1:{port}"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    common = [
        "--node-ip-address",
        "127.0.0.1",
        "--num-cpus",
        str(cpus_per_node),
        "--disable-usage-stats",
        "--block",
    ]
    procs: list[subprocess.Popen[bytes]] = []

    def start(args: list[str], expect: int) -> None:
        procs.append(
            subprocess.Popen(
                [_ray_bin(), "start", *args, *common],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
        )
        deadline = time.monotonic() + timeout_s
        while _alive_nodes(address, env) < expect:
            if procs[-1].poll() is not None:
                raise RuntimeError(f"ray start ended with code {procs[-1].returncode}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the Ray cluster did not reach {expect} nodes")
            time.sleep(1.0)

    try:
        start(["--head", "--port", str(port), "--include-dashboard", "false"], 1)
        for k in range(2, nodes + 1):
            start(["--address", address], k)
        yield address
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
