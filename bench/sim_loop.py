"""Simulator benchmarks: ``make bench`` (figures in bench/README.md).

Side by side in one run (interleaved rounds, median):

- exoskeleton: µs per 1 ms step for MuJoCo physics alone (same model, same patient) and for the
  whole loop of ``run_protocol`` (physics + torque servos + sensors + patient + FASF-AAN +
  safety + recording), their ratio, and the real-time factor;
- end effector: the same per 1 ms of simulated time (8 ms admittance period, 8 physics steps);
- wall time of a 10-trial table-to-mouth protocol for a severe (P05) and a mild (P01) patient.

Exits non-zero if the whole exoskeleton loop costs more than 3x physics alone. The target is for
the loop as the service runs it, compiled (``make native``, backend/native.py): without a current
build the loop runs as Python and the run says so and fails.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import mujoco

from backend import native
from backend.devices.play import run_protocol
from backend.sim.cohort import by_id
from backend.sim.plant import EndEffectorPlant, ExoskeletonPlant

RATIO_TARGET = 3.0


def exo_physics_us(steps: int) -> float:
    plant = ExoskeletonPlant(by_id("P05"), "elbow")
    m, d = plant.model, plant.data
    start = time.perf_counter()
    mujoco.mj_step(m, d, nstep=steps)
    return (time.perf_counter() - start) / steps * 1e6


def exo_loop_us() -> float:
    # the unassisted evaluation trial of a severe patient: 120 s of simulated time
    r = run_protocol("table_to_mouth", "P05", "fasf_aan", trials=1, seed=0)
    return r.wall_time_s / (r.sim_time_s / 1e-3) * 1e6


def ee_physics_us(steps: int) -> float:
    plant = EndEffectorPlant(by_id("S01"))
    m, d = plant.model, plant.data
    start = time.perf_counter()
    mujoco.mj_step(m, d, nstep=steps)
    return (time.perf_counter() - start) / steps * 1e6


def ee_loop_us() -> float:
    r = run_protocol("circle_tracking", "S01", "motion_trend", trials=2, seed=0)
    return r.wall_time_s / (r.sim_time_s / 1e-3) * 1e6


def python_loop_us() -> float:
    """The same exoskeleton loop run as Python (a fresh interpreter with REACHASSIST_NATIVE=0)."""
    env = {**os.environ, "REACHASSIST_NATIVE": "0"}
    out = subprocess.run(
        [sys.executable, "-m", "bench.sim_loop", "--python-child"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--skip-protocols", action="store_true")
    ap.add_argument("--python-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.python_child:
        assert not native.status().active
        print(exo_loop_us())
        return 0
    cases = {
        "exo physics alone": lambda: exo_physics_us(100_000),
        "exo whole loop": exo_loop_us,
        "exo whole loop, Python": python_loop_us,
        "ee physics alone": lambda: ee_physics_us(40_000),
        "ee whole loop": ee_loop_us,
    }
    status = native.status()
    print(status.describe())
    res: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.rounds):
        for name, fn in cases.items():
            res[name].append(fn())
    print(f"{'case':26s} {'µs / 1 ms sim':>14s} {'min':>7s} {'max':>7s} {'real-time x':>12s}")
    for name, v in res.items():
        med = statistics.median(v)
        print(f"{name:26s} {med:14.2f} {min(v):7.2f} {max(v):7.2f} {1000.0 / med:12.0f}")

    def ratio(loop: str, physics: str) -> list[float]:
        # per round: the two ran back to back, so a slow spell of the machine cancels out
        return [a / b for a, b in zip(res[loop], res[physics], strict=True)]

    exo = ratio("exo whole loop", "exo physics alone")
    ee = ratio("ee whole loop", "ee physics alone")
    speedup = ratio("exo whole loop, Python", "exo whole loop")
    exo_ratio = statistics.median(exo)
    print(
        f"exo whole loop / physics alone: {exo_ratio:.2f} (rounds {min(exo):.2f}-{max(exo):.2f};"
        f" target <= {RATIO_TARGET})"
    )
    print(f"ee whole loop / physics alone:  {statistics.median(ee):.2f}")
    print(f"exo loop as Python / compiled:  {statistics.median(speedup):.2f}")
    if not args.skip_protocols:
        for pid in ("P05", "P01"):
            r = run_protocol("table_to_mouth", pid, "fasf_aan", trials=10, seed=0)
            print(
                f"10-trial table_to_mouth, {pid} ({by_id(pid).rating_note[:1]}): "
                f"{r.wall_time_s:.1f} s wall for {r.sim_time_s:.0f} s simulated"
            )
    if not status.active:
        print("TARGET NOT MEASURED: the loop ran as Python, not compiled (run `make native`)")
        return 1
    if exo_ratio > RATIO_TARGET:
        print(f"TARGET MISSED: the exoskeleton loop costs {exo_ratio:.2f}x physics alone")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
