"""Locust users for bench/api_latency.py: each asks for a session's trials at a constant rate.

Environment: ``BENCH_TOKEN`` (bearer), ``BENCH_SESSIONS`` (comma-separated ids), ``BENCH_RATE``
(requests per second per user).
"""

from __future__ import annotations

import itertools
import os

from locust import HttpUser, constant_throughput, task

_SESSIONS = [int(s) for s in os.environ["BENCH_SESSIONS"].split(",")]
_CYCLE = itertools.cycle(_SESSIONS)


class Dashboard(HttpUser):
    wait_time = constant_throughput(float(os.environ.get("BENCH_RATE", "10")))

    def on_start(self) -> None:
        self.client.headers["Authorization"] = f"Bearer {os.environ['BENCH_TOKEN']}"

    @task
    def trials(self) -> None:
        sid = next(_CYCLE)
        self.client.get(f"/api/v1/sessions/{sid}/trials", name="/api/v1/sessions/{id}/trials")
