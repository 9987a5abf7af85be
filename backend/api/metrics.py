"""Prometheus metrics of the service: running sessions, tick-deadline misses, writer queue depth,
live-view ports, and request latency per route (the route's template, never its ids).

Each app has its own registry, so several apps in one process (the tests) do not collide.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

from fastapi import FastAPI
from prometheus_client import CollectorRegistry, Histogram, ProcessCollector
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

if TYPE_CHECKING:
    from backend.runtime.manager import SessionManager

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


_PAGE = os.sysconf("SC_PAGE_SIZE")
_TICKS = os.sysconf("SC_CLK_TCK")


def worker_usage(pid: int | None) -> tuple[int, float] | None:
    """(resident bytes, CPU seconds) of a live process, from /proc (Linux); None otherwise."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/statm") as f:
            resident = int(f.read().split()[1]) * _PAGE
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return resident, (int(fields[11]) + int(fields[12])) / _TICKS
    except (OSError, ValueError, IndexError):
        return None


class _SessionCollector(Collector):
    """Read from the session manager at scrape time (nothing is updated on the control path)."""

    def __init__(self, app: FastAPI) -> None:
        self.app = app

    def collect(self) -> Iterator[Metric]:
        manager: SessionManager | None = getattr(self.app.state, "sessions", None)
        running = GaugeMetricFamily(
            "reachassist_sessions_running", "Sessions whose control loop is running or paused"
        )
        depth = GaugeMetricFamily(
            "reachassist_session_queue_depth",
            "Items waiting in a running session's sample queue (a full queue is a protective stop)",
            labels=["session_id"],
        )
        misses = CounterMetricFamily(
            "reachassist_tick_deadline_misses",
            "5 ms pacing windows that ended more than one control period late, per session "
            "run by this process",
            labels=["session_id"],
        )
        lag = GaugeMetricFamily(
            "reachassist_session_max_lag_seconds",
            "The worst lag behind the wall-clock schedule seen by a session",
            labels=["session_id"],
        )
        windows = CounterMetricFamily(
            "reachassist_pacing_windows",
            "5 ms pacing windows a session's loop has looked at the wall clock, per session",
            labels=["session_id"],
        )
        rss = GaugeMetricFamily(
            "reachassist_device_worker_rss_bytes",
            "Resident memory of a running session's device worker process",
            labels=["session_id", "unit"],
        )
        cpu = CounterMetricFamily(
            "reachassist_device_worker_cpu_seconds",
            "CPU time (user + system) used by a running session's device worker process",
            labels=["session_id", "unit"],
        )
        gap = GaugeMetricFamily(
            "reachassist_heartbeat_max_gap_seconds",
            "The longest time between two heartbeats the service sent a session's device worker "
            "(the worker holds the arm after 0.25 s without one)",
            labels=["session_id"],
        )
        estop = GaugeMetricFamily(
            "reachassist_session_estop_zeroed_monotonic_seconds",
            "When a session's e-stop had zeroed the assistance: this machine's monotonic clock "
            "(CLOCK_MONOTONIC, one clock for all its processes), for measuring the e-stop path",
            labels=["session_id"],
        )
        streams = GaugeMetricFamily(
            "reachassist_live_view_streams_open", "recording streams open to viewers"
        )
        if manager is not None:
            alive = manager.running()
            running.add_metric([], len(alive))
            for run in alive:
                depth.add_metric([str(run.session_id)], run.queue_depth)
                usage = worker_usage(run.pid)
                if usage is not None:
                    labels = [str(run.session_id), f"{run.config.device}-{run.unit}"]
                    rss.add_metric(labels, usage[0])
                    cpu.add_metric(labels, usage[1])
            for run in manager.all_runs():
                misses.add_metric([str(run.session_id)], run.misses)
                windows.add_metric([str(run.session_id)], run.windows)
                lag.add_metric([str(run.session_id)], run.max_lag_s)
                if run.heartbeat_gap_s is not None:
                    gap.add_metric([str(run.session_id)], run.heartbeat_gap_s)
                if run.estop_zeroed_at is not None:
                    estop.add_metric([str(run.session_id)], run.estop_zeroed_at)
        live_streams = getattr(self.app.state, "live_streams", None)
        streams.add_metric([], live_streams.open if live_streams is not None else 0)
        yield from (running, depth, misses, windows, lag, rss, cpu, gap, estop, streams)


class ServiceMetrics:
    def __init__(self, app: FastAPI) -> None:
        self.registry = CollectorRegistry()
        self.latency = Histogram(
            "reachassist_http_request_duration_seconds",
            "Time to answer an HTTP request, by method, route template and status",
            ["method", "route", "status"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.registry.register(_SessionCollector(app))
        # the service's own memory, CPU and open files (process_resident_memory_bytes, ...):
        # what a soak watches, and what an operator alerts on (docs/operations.md)
        ProcessCollector(registry=self.registry)

    def install(self, app: FastAPI, prefix: str) -> None:
        """Time every HTTP request (a plain ASGI middleware: no per-request task or copy)."""
        app.add_middleware(_RequestTimer, metrics=self, prefix=prefix)

    def observe(self, scope: Scope, status: int, seconds: float, prefix: str) -> None:
        route_path = getattr(scope.get("route"), "path", None)
        if route_path is None:
            template = "unmatched"
        elif scope["path"].startswith(prefix) and not route_path.startswith(prefix):
            template = prefix + route_path  # routers are mounted under the API prefix
        else:
            template = route_path
        self.latency.labels(scope["method"], template, str(status)).observe(seconds)


class _RequestTimer:
    def __init__(self, app: ASGIApp, metrics: ServiceMetrics, prefix: str) -> None:
        self.app, self.metrics, self.prefix = app, metrics, prefix

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = 500

        async def timed_send(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, timed_send)
        finally:
            self.metrics.observe(scope, status, time.perf_counter() - start, self.prefix)
