"""The live view on a PC without a GPU (issue 30): how far behind the session the viewer is, and
how often the page's main thread is held, over one long real-time session.

``python -m bench.live_view [--seconds 130]``: the demo server, Debian's Chromium with its
software rasterizer (SwiftShader, no GPU) at 1024x768, a real-time session of a slow virtual
patient (P05) opened from the dashboard as a therapist opens it. Twice a second it reads the
page's ``data-viewer-lag-s`` (the newest sample of the session less the time the viewer shows);
the Long Tasks API counts the page's main-thread tasks over 50 ms. Prints the lag at 30, 60 and
120 s (the median of the samples within 2 s of each), its p95 after the first 15 s, and the long
tasks a minute. Figures in bench/README.md, "The live view on a PC without a GPU"."""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from pathlib import Path

import httpx
from playwright.sync_api import sync_playwright

from tests.e2e.conftest import ARGS, CHROMIUM, DEMO_EMAIL, DEMO_PASSWORD
from tests.e2e.test_live_view import LAG_P95_S, LONG_TASKS
from tests.serving import Server


def run(seconds: float) -> dict[str, object]:
    tmp = Path(tempfile.mkdtemp(prefix="bench-live-"))
    server = Server(tmp, {"DATA_DIR": str(tmp)}, args=["--demo"])
    server.wait_healthy()
    try:
        headers = server.login(DEMO_EMAIL, DEMO_PASSWORD)
        c = httpx.Client(base_url=f"{server.base}/api/v1", headers=headers, timeout=30)
        pid = c.get("/patients", params={"q": "DEMO-P05"}).json()["items"][0]["id"]
        body = {"patient_id": pid, "device": "exoskeleton", "task": "table_to_mouth"}
        body |= {"controller": "fasf_aan", "trials": 10, "speed": "realtime", "sim_profile": "P05"}
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1024, "height": 768}, base_url=server.base)
            page.add_init_script(LONG_TASKS)
            page.goto("/login")
            page.get_by_label("E-mail").fill(DEMO_EMAIL)
            page.get_by_label("Password").fill(DEMO_PASSWORD)
            page.get_by_role("button", name="Log in").click()
            page.wait_for_url(re.compile(r"/patients"))
            time.sleep(5)  # the dashboard makes a viewer ready in the background meanwhile
            sid = int(c.post("/sessions", json=body).json()["id"])
            assert c.post(f"/sessions/{sid}/start").status_code == 202
            started = time.monotonic()
            page.get_by_role("region", name="Active sessions: emergency stop").get_by_role(
                "link", name=f"Session {sid}"
            ).click()
            samples: list[tuple[float, float]] = []
            while time.monotonic() - started < seconds:
                got = page.locator(".viewer-lag").get_attribute("data-viewer-lag-s")
                if got:
                    samples.append((time.monotonic() - started, float(got)))
                time.sleep(0.5)
            status = c.get(f"/sessions/{sid}").json()["status"]
            long_tasks = page.evaluate("window.__longTasks || []")
            minutes = (time.monotonic() - started) / 60
            c.post(f"/sessions/{sid}/estop")
            browser.close()
    finally:
        server.stop()

    def at(t: float) -> float | None:
        near = [lag for s, lag in samples if abs(s - t) <= 2.0]
        return statistics.median(near) if near else None

    after = [lag for s, lag in samples if s >= 15.0]
    return {
        "status_at_end": status,
        "lag_at_s": {t: at(t) for t in (30.0, 60.0, 120.0)},
        "lag_p95_after_15_s": statistics.quantiles(after, n=20)[-1] if len(after) >= 20 else None,
        "lag_max_after_15_s": max(after, default=None),
        "long_tasks_per_minute": len(long_tasks) / minutes,
        "longest_task_ms": max((d for _, d in long_tasks), default=0.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=130.0)
    r = run(ap.parse_args().seconds)
    lags = r["lag_at_s"]
    assert isinstance(lags, dict)
    shown = [f"at {t:.0f} s " + (f"{v:.2f}" if v is not None else "-") for t, v in lags.items()]
    print("live view lag (s): " + ", ".join(shown))
    print(f"lag p95 after 15 s: {r['lag_p95_after_15_s']}, max {r['lag_max_after_15_s']}")
    print(
        f"main-thread long tasks: {r['long_tasks_per_minute']:.1f} a minute, longest "
        f"{r['longest_task_ms']:.0f} ms; session {r['status_at_end']} at the end"
    )
    p95 = r["lag_p95_after_15_s"]
    if not isinstance(p95, float) or p95 > LAG_P95_S or r["status_at_end"] != "running":
        raise SystemExit(f"target missed: lag p95 {p95} s (target <= {LAG_P95_S} s)")


if __name__ == "__main__":
    main()
