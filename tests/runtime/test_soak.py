"""The soak's 3-minute version (bench/soak.py; its 30-minute figures in bench/README.md): 8
real-time sessions back to back on the real server, the API at 20 requests a second and the live
view open. Every session completes, no trial loses a sample, no request fails, and the service's
open files and threads stay flat (the database's connections within what its pools keep). Its
memory is measured by the long run (3 minutes are mostly warm-up); the figures are printed here
too."""

from __future__ import annotations

import pytest

from bench.soak import SLOTS, soak


@pytest.mark.timing
# a slot, reader or watcher whose thread died (an answer it did not expect) fails the soak
@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_three_minutes_of_a_busy_clinic_lose_nothing_and_leak_no_thread_or_file() -> None:
    r = soak(3.0)
    print(
        f"soak: {r.sessions} sessions, RSS growth: service {100 * r.service_rss_growth:+.1f} %, "
        f"worst worker {100 * r.worst_worker_rss_growth:+.1f} %; by tenth "
        f"{r.service_rss_by_tenth}"
    )
    # the slots ran sessions back to back: on a loaded host a real-time session's start and
    # its pauses between trials take longer (14 of 16 seen in CI), the load is still there
    assert r.sessions >= 1.5 * len(SLOTS), r.sessions
    assert r.failed == [], r.failed
    assert r.trials_checked >= 2 * r.sessions - len(SLOTS) and r.incomplete_trials == []
    # four pages paced at 5 a second each: one client alone fell behind on a loaded CI host
    # (16.6/s, then 9.97/s: each request waited for the one before); none may fail
    print(f"API: {r.requests} requests ({r.request_rate:.1f}/s), {r.failed_requests} failed")
    assert r.requests >= 0.6 * 20 * 180 and r.failed_requests == 0, (r.requests, r.failed_requests)
    assert r.streams_opened >= 4
    # open files by kind: what grew, if anything did
    print("open files (first -> last quarter):", r.fd_kinds_first_last)
    flat = [p for p in r.problems if " grew: " in p or "database connections" in p]
    assert flat == [], flat
