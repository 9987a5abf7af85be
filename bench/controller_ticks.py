"""Controller tick benchmarks: ``make bench`` (figures in bench/README.md).

Measures, side by side in one run (interleaved rounds, median), the cost of one control tick:

- FASF-AAN at 1 kHz: automaton update + LQGi on both joints + friction feed-forward, during an
  assisted phase (the most work a tick does);
- motion trend at 8 ms: closest point on the circle + the five weighted moving means + both
  fields, with the performance window m = 375 and m = 3750 frames, to show the tick is O(1).

Exits non-zero if a target is missed (15 µs and 30 µs per tick, and m = 3750 within 1.5x of
m = 375).
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable

from backend import native
from backend.controller.automaton import AutomatonParams
from backend.controller.fasf_aan import FasfAanController, FasfAanParams
from backend.controller.lqgi import ELBOW_PLANT, SHOULDER_PLANT, LQGiController, design_lqgi
from backend.controller.motion_trend import (
    CircleTrajectory,
    MotionTrendController,
    MotionTrendParams,
)

FASF_TARGET_US = 15.0
MT_TARGET_US = 30.0
WINDOW_RATIO_LIMIT = 1.5


def fasf_aan_round(ticks: int) -> float:
    params = FasfAanParams(
        automaton=AutomatonParams(
            range_of_motion=math.pi, onset="immediate", evaluation_trial=False, ntrials=9
        )
    )
    ctrl = FasfAanController("table_to_mouth", params)
    ctrl.tau_aan = 2.0
    step = ctrl.step
    shoulder = LQGiController(design_lqgi(*SHOULDER_PLANT), 30.0).step
    elbow = LQGiController(design_lqgi(*ELBOW_PLANT), 30.0).step
    dt = 1e-3
    start = time.perf_counter()
    for k in range(ticks):
        t = k * dt
        q = 0.2 * math.sin(t)  # the arm moves: the friction model's moving branch
        cmd = step(t, 0.1, q, 0.2)
        shoulder(cmd.tau_ref_shoulder, 0.05)
        elbow(cmd.tau_ref_elbow, 1.9)
    elapsed = time.perf_counter() - start
    assert ctrl.automaton.update(ticks * dt, 0.0).assist  # it was assisting throughout
    return elapsed / ticks * 1e6


def motion_trend_round(window_m: int, ticks: int) -> float:
    traj = CircleTrajectory((0.0, 0.5, -0.05), 0.12)
    ctrl = MotionTrendController(traj, MotionTrendParams(window_m=window_m))
    # warm-up: fill the window so every push also drops the oldest frame
    for _ in range(window_m):
        ctrl.step((0.13, 0.5, -0.05), (1.0, 0.5, 0.0), 0.008)
    samples = []
    for k in range(ticks):
        a = 0.01 * k
        r = 0.12 + 0.03 * math.sin(0.7 * a)
        samples.append(
            (
                (r * math.cos(a), 0.5 + r * math.sin(a), -0.05),
                (3.0 * math.sin(a), 2.0 * math.cos(1.3 * a), 0.1),
            )
        )
    step = ctrl.step
    start = time.perf_counter()
    for p, f in samples:
        step(p, f, 0.008)
    return (time.perf_counter() - start) / ticks * 1e6


def interleaved(rounds: int, cases: dict[str, Callable[[], float]]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            out[name].append(fn())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--fasf-ticks", type=int, default=50_000)
    ap.add_argument("--mt-ticks", type=int, default=20_000)
    args = ap.parse_args(argv)

    cases = {
        "fasf_aan tick (1 kHz)": lambda: fasf_aan_round(args.fasf_ticks),
        "motion_trend tick, m=375": lambda: motion_trend_round(375, args.mt_ticks),
        "motion_trend tick, m=3750": lambda: motion_trend_round(3750, args.mt_ticks),
    }
    res = interleaved(args.rounds, cases)
    print(f"python {platform.python_version()} on {platform.machine()}, {args.rounds} rounds")
    print(native.status().describe())
    print(f"{'case':30s} {'median µs':>10s} {'min':>8s} {'max':>8s}")
    med = {}
    for name, xs in res.items():
        med[name] = statistics.median(xs)
        print(f"{name:30s} {med[name]:10.2f} {min(xs):8.2f} {max(xs):8.2f}")
    ratio = med["motion_trend tick, m=3750"] / med["motion_trend tick, m=375"]
    print(f"{'window ratio m=3750 / m=375':30s} {ratio:10.2f}")

    failures = []
    if med["fasf_aan tick (1 kHz)"] > FASF_TARGET_US:
        failures.append(f"fasf_aan tick over {FASF_TARGET_US} µs")
    if med["motion_trend tick, m=375"] > MT_TARGET_US:
        failures.append(f"motion_trend tick over {MT_TARGET_US} µs")
    if ratio > WINDOW_RATIO_LIMIT:
        failures.append(f"motion_trend tick grows with the window ({ratio:.2f}x)")
    for f in failures:
        print(f"TARGET MISSED: {f}")
    if not failures:
        print(
            f"targets met: fasf_aan <= {FASF_TARGET_US} µs, motion_trend <= {MT_TARGET_US} µs, "
            f"window ratio <= {WINDOW_RATIO_LIMIT}"
        )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
