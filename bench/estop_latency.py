"""E-stop benchmark: from ``POST /sessions/{id}/estop`` sent by a client to zero assistive torque
applied in the loop, with 8 other sessions running in real time, for both runtimes side by side.

Two real servers (``reachassist serve``: ``SESSION_RUNTIME=thread`` and ``process``,
``SIM_DEVICE_UNITS=5``, SQLite files). On each, 8 sessions run in real time throughout (4
exoskeleton, 4 end effector). Then, alternately on the two servers, ``--estops`` times: a target
session starts (exoskeleton, real time), runs ~0.5 s, and the client notes this machine's
monotonic clock and sends the e-stop. The loop notes the same clock on the first tick it ran
after it saw the e-stop, a tick that applied zero assistance (``Pacer.estop_zeroed_at``, served
by ``GET /metrics`` as ``reachassist_session_estop_zeroed_monotonic_seconds``): the difference
is the latency, whole path included (HTTP, authentication, the session lookup, the shared-memory
word or the thread's flag, the next tick). Also the HTTP answer time of the e-stop.

Target (issue 15): process runtime, p99 <= 20 ms. ``python -m bench.estop_latency
[--estops 100]``; prints a table, writes ``bench/out/estop_latency.json``, exits non-zero when
the target is missed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from prometheus_client.parser import text_string_to_metric_families

from bench.service import METRICS_TOKEN, BenchService, http

HERE = Path(__file__).resolve().parent
RUNTIMES = ("thread", "process")
BACKGROUND = 8
TARGET_P99_MS = 20.0
BLOCK = 10


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


class Service(BenchService):
    def __init__(self, runtime: str, root: Path) -> None:
        super().__init__(runtime, root, units=5)
        self.patient_id = self.patient()  # every session of the run is this patient's
        self.latencies_ms: list[float] = []
        self.answers_ms: list[float] = []

    def session(self, **kw: Any) -> int:
        """A real-time session, started."""
        sid = self.create(self.patient_id, speed="realtime", **kw)
        self.start(sid)
        return sid

    def command(self, ids: list[int], action: str) -> None:
        for sid in ids:
            r = http.post(f"{self.base}/api/v1/sessions/{sid}/{action}", headers=self.h)
            if r.status_code != 202:
                raise SystemExit(f"{self.runtime}: {action} of {sid}: {r.text[:200]}")

    def background(self) -> list[int]:
        exo = [("table_to_mouth", "P03"), ("pick_and_place", "P09")] * 2
        ee = ["S01", "S02", "S03", "S04"]
        ids = [
            self.session(
                device="exoskeleton", task=t, controller="fasf_aan", trials=20, sim_profile=p
            )
            for t, p in exo
        ] + [
            self.session(
                device="end_effector",
                task="circle_tracking",
                controller="motion_trend",
                trials=30,
                sim_profile=p,
            )
            for p in ee
        ]
        return ids

    def heartbeat_gaps(self) -> dict[str, float]:
        r = http.get(
            f"{self.base}/api/v1/metrics", headers={"Authorization": f"Bearer {METRICS_TOKEN}"}
        )
        return {
            s.labels["session_id"]: float(s.value)
            for fam in text_string_to_metric_families(r.text)
            for s in fam.samples
            if s.name == "reachassist_heartbeat_max_gap_seconds"
        }

    def zeroed_at(self, sid: int) -> float | None:
        r = http.get(
            f"{self.base}/api/v1/metrics", headers={"Authorization": f"Bearer {METRICS_TOKEN}"}
        )
        r.raise_for_status()
        for fam in text_string_to_metric_families(r.text):
            for s in fam.samples:
                if s.name == "reachassist_session_estop_zeroed_monotonic_seconds" and s.labels[
                    "session_id"
                ] == str(sid):
                    return float(s.value)
        return None

    def one_estop(self) -> None:
        sid = self.session(device="exoskeleton", task="table_to_mouth", controller="fasf_aan",
                           trials=3, sim_profile="P05")  # fmt: skip
        time.sleep(0.5)
        t0 = time.monotonic()
        r = http.post(f"{self.base}/api/v1/sessions/{sid}/estop", headers=self.h)
        answered = time.monotonic()
        if r.status_code != 202:
            row = http.get(f"{self.base}/api/v1/sessions/{sid}", headers=self.h).json()
            raise SystemExit(
                f"{self.runtime}: the e-stop of {sid} answered {r.status_code} {r.text[:200]}; "
                f"the session is {row['status']}: {row['status_reason']}"
            )
        deadline = time.monotonic() + 10
        while (zeroed := self.zeroed_at(sid)) is None or self.status(sid) != "e_stopped":
            if time.monotonic() > deadline:
                row = http.get(f"{self.base}/api/v1/sessions/{sid}", headers=self.h).json()
                print(self.heartbeat_gaps(), file=sys.stderr)
                raise SystemExit(
                    f"{self.runtime}: session {sid} did not report its e-stop (zeroed at "
                    f"{zeroed}; {row['status']}: {row['status_reason']})"
                )
            time.sleep(0.05)
        self.latencies_ms.append(1e3 * (zeroed - t0))
        self.answers_ms.append(1e3 * (answered - t0))

    def close(self) -> None:
        self.server.stop()
        log = HERE / "out" / f"estop_latency-{self.runtime}.log"
        log.write_text(self.server.log_path.read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estops", type=int, default=100, help="e-stops on each runtime")
    args = ap.parse_args(argv)
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    ended: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        services = {r: Service(r, Path(tmp)) for r in RUNTIMES}
        try:
            running = {r: s.background() for r, s in services.items()}
            time.sleep(2.0)
            # blocks of BLOCK e-stops, the runtimes in turn; the other server's sessions are
            # paused meanwhile, so each is measured with its own 8 sessions on the machine
            done = 0
            while done < args.estops:
                n = min(BLOCK, args.estops - done)
                for s in services.values():
                    others = [o for o in services.values() if o is not s]
                    for o in others:
                        o.command(running[o.runtime], "pause")
                    time.sleep(0.5)
                    for _ in range(n):
                        s.one_estop()
                    for o in others:
                        o.command(running[o.runtime], "resume")
                done += n
                print(f"  {done} e-stops on each runtime", file=sys.stderr)
            for r, s in services.items():
                ended[r] = 0
                for sid in running[r]:
                    row = http.get(f"{s.base}/api/v1/sessions/{sid}", headers=s.h).json()
                    if row["status"] != "running":
                        ended[r] += 1
                        print(f"  {r}: session {sid} {row['status']}: {row['status_reason']}",
                              file=sys.stderr)  # fmt: skip
        finally:
            for s in services.values():
                s.close()
    rows = {
        r: {
            "estops": len(s.latencies_ms),
            "to_zero_p50_ms": statistics.median(s.latencies_ms),
            "to_zero_p99_ms": percentile(s.latencies_ms, 0.99),
            "to_zero_max_ms": max(s.latencies_ms),
            "answer_p50_ms": statistics.median(s.answers_ms),
            "answer_p99_ms": percentile(s.answers_ms, 0.99),
            "background_sessions": BACKGROUND,
            "background_ended_early": ended[r],
        }
        for r, s in services.items()
    }
    (out / "estop_latency.json").write_text(
        json.dumps({"cpus": os.cpu_count(), "runtimes": rows}, indent=2)
    )
    print(f"POST /estop -> zero assistive torque in the loop, {BACKGROUND} other sessions in real "
          f"time, {os.cpu_count()} CPUs")  # fmt: skip
    print(f"{'runtime':8} {'e-stops':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} "
          f"{'answer p50':>10} {'answer p99':>10} {'others ended':>12}")  # fmt: skip
    for r, row in rows.items():
        print(
            f"{r:8} {row['estops']:7d} {row['to_zero_p50_ms']:7.2f} {row['to_zero_p99_ms']:7.2f} "
            f"{row['to_zero_max_ms']:7.2f} {row['answer_p50_ms']:10.2f} "
            f"{row['answer_p99_ms']:10.2f} {row['background_ended_early']:12d}"
        )
    p = rows["process"]
    ok = p["to_zero_p99_ms"] <= TARGET_P99_MS and all(
        row["background_ended_early"] == 0 for row in rows.values()
    )
    print(
        f"target (process runtime): p99 <= {TARGET_P99_MS:.0f} ms (got "
        f"{p['to_zero_p99_ms']:.2f}), the other sessions still running: "
        f"{'met' if ok else 'MISSED'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
