"""Locust users for bench/api_latency.py: each asks for a session's trials at a constant rate.

Environment: ``BENCH_TOKEN`` (bearer), ``BENCH_SESSIONS`` (comma-separated ids), ``BENCH_RATE``
(requests per second per user), ``BENCH_CLIENT``: ``fast`` (Locust's FastHttpUser, the
default: geventhttpclient, about 1.5x less CPU a request here) or ``requests`` (HttpUser, as the
figures before 2026-12-18 were made). The load runs on the same cores as the service, so what
the load generator costs is taken from the service: bench/api_latency.py reports it.
"""

from __future__ import annotations

import itertools
import os
from typing import ClassVar

from locust import FastHttpUser, HttpUser, constant_throughput, task

_SESSIONS = [int(s) for s in os.environ["BENCH_SESSIONS"].split(",")]
_CYCLE = itertools.cycle(_SESSIONS)
_TOKEN = os.environ["BENCH_TOKEN"]
_CLIENT = os.environ.get("BENCH_CLIENT", "fast")
if _CLIENT not in ("fast", "requests"):
    raise SystemExit(f"BENCH_CLIENT must be fast or requests, got {_CLIENT!r}")
_Base = FastHttpUser if _CLIENT == "fast" else HttpUser


class Dashboard(_Base):  # type: ignore[valid-type,misc]
    wait_time = constant_throughput(float(os.environ.get("BENCH_RATE", "10")))
    #: FastHttpUser sends these with every request
    default_headers: ClassVar[dict[str, str]] = {"Authorization": f"Bearer {_TOKEN}"}

    def on_start(self) -> None:
        if _CLIENT == "requests":
            self.client.headers["Authorization"] = f"Bearer {_TOKEN}"

    @task
    def trials(self) -> None:
        sid = next(_CYCLE)
        self.client.get(f"/api/v1/sessions/{sid}/trials", name="/api/v1/sessions/{id}/trials")
