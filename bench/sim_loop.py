"""Simulator benchmarks: ``make bench`` (figures in bench/README.md).

Side by side in one run (interleaved rounds, median):

- exoskeleton: µs per 1 ms step for MuJoCo physics alone (same model, same patient) and for the
  whole loop of ``run_protocol`` (physics + torque servos + sensors + patient + FASF-AAN +
  safety + recording), their ratio, and the real-time factor;
- end effector: the same per 1 ms of simulated time (8 ms admittance period, 8 physics steps);
- wall time of a 10-trial table-to-mouth protocol for a severe (P05) and a mild (P01) patient.

Exits non-zero if the whole exoskeleton loop costs more than 2.0x physics alone or the end
effector's more than 2.5x (issue 34). The targets are for the loop as the service runs it, compiled
(``make native``, backend/native.py): without a current build the loop runs as Python and the run
says so and fails.

``--against REF`` also measures another commit's loop (e.g. ``main`` before a change) side by
side in the same rounds: a git worktree of REF under ``build/bench-against/`` with its own
compiled build, each round running both checkouts' loops in fresh interpreters, one after the
other, so a slow spell of the shared machine hits both.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import mujoco

from backend import native
from backend.devices.play import run_protocol
from backend.sim.cohort import by_id
from backend.sim.plant import EndEffectorPlant, ExoskeletonPlant

EXO_TARGET = 2.0
EE_TARGET = 2.5
ROOT = Path(__file__).resolve().parent.parent

#: run in a checkout's own interpreter: physics alone and the whole loop, exo and end effector
CHILD = """
import json, time, mujoco
try:
    from backend.devices.play import run_protocol
except ImportError:  # a checkout from before the device registry
    from backend.sim import run_protocol
from backend import native
from backend.sim.cohort import by_id
from backend.sim.plant import EndEffectorPlant, ExoskeletonPlant
def physics(plant, steps):
    start = time.perf_counter()
    mujoco.mj_step(plant.model, plant.data, nstep=steps)
    return (time.perf_counter() - start) / steps * 1e6
out = {"native": native.status().active}
out["exo_physics"] = physics(ExoskeletonPlant(by_id("P05"), "elbow"), 100_000)
r = run_protocol("table_to_mouth", "P05", "fasf_aan", trials=1, seed=0)
out["exo_loop"] = r.wall_time_s / (r.sim_time_s / 1e-3) * 1e6
out["ee_physics"] = physics(EndEffectorPlant(by_id("S01")), 40_000)
r = run_protocol("circle_tracking", "S01", "motion_trend", trials=2, seed=0)
out["ee_loop"] = r.wall_time_s / (r.sim_time_s / 1e-3) * 1e6
print(json.dumps(out))
"""


def checkout_for(ref: str) -> Path:
    """A worktree of ``ref`` with its compiled loop built (made once, reused)."""
    sha = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", ref],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    tree = ROOT / "build" / "bench-against" / sha
    if not tree.exists():
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), sha], check=True
        )
    subprocess.run(
        [sys.executable, "scripts/build_native.py"],
        cwd=tree,
        check=True,
        env={**os.environ, "PYTHONPATH": str(tree)},
    )
    return tree


def child_measure(tree: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("REACHASSIST_NATIVE_DIR", None)
    out = subprocess.run(
        [sys.executable, "-c", CHILD], cwd=tree, env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def against(ref: str, rounds: int) -> int:
    """This checkout and ``ref`` side by side; fails when this one misses a target."""
    trees = {"this": ROOT, ref: checkout_for(ref)}
    res: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
    for _ in range(rounds):
        for name, tree in trees.items():
            res[name].append(child_measure(tree))
    print(
        f"{'checkout':10s} {'case':18s} {'µs / 1 ms sim':>14s} {'ratio':>6s}"
        f" {'min':>6s} {'max':>6s}"
    )
    ratios: dict[tuple[str, str], float] = {}
    for name, rows in res.items():
        if not all(r["native"] for r in rows):
            print(f"{name}: TARGET NOT MEASURED, the loop ran as Python")
            return 1
        for dev in ("exo", "ee"):
            per = [r[f"{dev}_loop"] / r[f"{dev}_physics"] for r in rows]
            ratios[(name, dev)] = statistics.median(per)
            loop = statistics.median(r[f"{dev}_loop"] for r in rows)
            print(
                f"{name:10s} {dev + ' whole loop':18s} {loop:14.2f} {ratios[(name, dev)]:6.2f}"
                f" {min(per):6.2f} {max(per):6.2f}"
            )
    ok = ratios[("this", "exo")] <= EXO_TARGET and ratios[("this", "ee")] <= EE_TARGET
    print(
        f"targets: exo <= {EXO_TARGET}, ee <= {EE_TARGET} (whole loop / physics alone, median of"
        f" {rounds} rounds): {'met' if ok else 'MISSED'}"
    )
    return 0 if ok else 1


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
    ap.add_argument("--against", metavar="REF", help="also measure this git ref, side by side")
    args = ap.parse_args(argv)
    if args.against:
        return against(args.against, args.rounds)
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
    ee_ratio = statistics.median(ee)
    print(
        f"exo whole loop / physics alone: {exo_ratio:.2f} (rounds {min(exo):.2f}-{max(exo):.2f};"
        f" target <= {EXO_TARGET})"
    )
    print(
        f"ee whole loop / physics alone:  {ee_ratio:.2f} (rounds {min(ee):.2f}-{max(ee):.2f};"
        f" target <= {EE_TARGET})"
    )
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
    if exo_ratio > EXO_TARGET or ee_ratio > EE_TARGET:
        print(f"TARGET MISSED: the loops cost {exo_ratio:.2f}x (exo), {ee_ratio:.2f}x (ee) physics")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
