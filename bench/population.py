"""Population-study benchmark (issue 17): the engines side by side, and the cost of a population.

1. **Engines, side by side in one run.** The same small study (``ENGINE_STUDY``: 4 patients,
   table-to-mouth, both controllers, 2 trials: 8 protocols) on the local engine (one process a
   core), on Ray with one local node (``ray.init``, every core) and on a real two-node Ray cluster
   on this machine (``ray start --head`` + ``ray start --address``, one CPU each), in turns for
   ``--rounds`` rounds; protocols per second of each, and each against the local engine. The rows
   of every run are checked equal to the local engine's.
2. **The cost of a population** (``--n 100``, and ``--n-large 1000`` when asked: hours on a
   2-core machine): 1 x N patients x 2 tasks with FASF-AAN, the default 10 trials, local engine,
   in a fresh process each: wall time, protocols per second, the peak memory of the study's
   process and of its largest worker (``summary.json``'s ``run``), and the projection to 1,000
   patients against the target (<= 60 min).

``python -m bench.population [--rounds 2] [--n 100] [--n-large 0] [--skip-engines]``; writes
``bench/out/population.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ENGINE_STUDY = [
    "--n",
    "4",
    "--trials",
    "2",
    "--tasks",
    "table_to_mouth",
    "--controllers",
    "fasf_aan,ranked",
    "--seed",
    "1",
]
TARGET_1000_MIN = 60.0


def _study(args: list[str], out: Path) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "backend.cli", "study", "population", *args, "--out", str(out)]
    t0 = time.perf_counter()
    r = subprocess.run([*cmd, "--quiet"], capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"study failed: {' '.join(args)}\n{r.stderr[-3000:]}")
    run = json.loads((out / "summary.json").read_text())["run"]
    return {**run, "process_wall_s": wall}


def engines(rounds: int, root: Path) -> list[dict[str, Any]]:
    from backend.studies.population import read_trials
    from bench.ray_nodes import local_cluster

    rows: list[dict[str, Any]] = []
    ref = None
    for k in range(rounds):
        for name, extra in (("local", []), ("ray, 1 node", ["--engine", "ray"])):
            out = root / f"{name.replace(', ', '-').replace(' ', '')}-{k}"
            run = _study([*ENGINE_STUDY, *extra], out)
            table = read_trials(out)
            ref = table if ref is None else ref
            rows.append({**run, "label": name, "round": k, "rows_equal": table.equals(ref)})
        with local_cluster(nodes=2) as address:
            out = root / f"ray2-{k}"
            run = _study([*ENGINE_STUDY, "--engine", "ray", "--address", address], out)
            rows.append(
                {
                    **run,
                    "label": "ray, 2 nodes",
                    "round": k,
                    "rows_equal": read_trials(out).equals(ref),
                }
            )
    return rows


def cost(n: int, root: Path) -> dict[str, Any]:
    args = ["--n", str(n), "--tasks", "pick_and_place,table_to_mouth"]
    run = _study([*args, "--controllers", "fasf_aan", "--seed", "0"], root / f"n{n}")
    minutes_1000 = run["wall_s"] * (1000 / n) / 60.0
    cores = os.cpu_count() or 1  # the local engine runs a process a core
    per_core_hour = run["ran"] / (run["wall_s"] * cores / 3600.0)
    return {
        "n": n,
        **run,
        "cores": cores,
        "protocols_per_core_hour": per_core_hour,
        "projected_1000_min": minutes_1000,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--n", type=int, default=100, help="the population whose cost is measured")
    ap.add_argument("--n-large", type=int, default=0, help="also this one (1000: hours)")
    ap.add_argument("--skip-engines", action="store_true")
    ap.add_argument("--skip-cost", action="store_true")
    args = ap.parse_args(argv)
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="population-bench-") as tmp:
        root = Path(tmp)
        if not args.skip_engines:
            rows = engines(args.rounds, root)
            result["engines"] = rows
            print(
                "engine          round  protocols/s  wall s  x local  Ray start s  "
                "protocols/s after start  x local  rows equal"
            )
            for r in rows:
                local = next(
                    x["protocols_per_s"]
                    for x in rows
                    if x["label"] == "local" and x["round"] == r["round"]
                )
                start = r["extra"].get("ray_init_s", 0.0)
                after = r["ran"] / max(1e-9, r["wall_s"] - start)
                r["protocols_per_s_after_start"] = after
                print(
                    f"{r['label']:<15} {r['round']:>5}  {r['protocols_per_s']:>11.3f}  "
                    f"{r['wall_s']:>6.1f}  {r['protocols_per_s'] / local:>7.2f}  {start:>11.1f}  "
                    f"{after:>23.3f}  {after / local:>7.2f}  {r['rows_equal']}"
                )
        if not args.skip_cost:
            result["cost"] = []
            for n in [args.n, *([args.n_large] if args.n_large else [])]:
                c = cost(n, root)
                result["cost"].append(c)
                study_mb = c["extra"]["peak_rss_mb"]
                worker_mb = c["extra"].get("peak_worker_rss_mb", float("nan"))
                print(
                    f"N = {n}: {c['ran']} protocols in {c['wall_s']:.0f} s "
                    f"({c['protocols_per_s']:.3f}/s, {c['protocols_per_core_hour']:.0f} a "
                    f"core-hour on {c['cores']} cores); peak memory: study {study_mb:.0f} MB, "
                    f"largest worker {worker_mb:.0f} MB; "
                    f"1,000 patients: {c['projected_1000_min']:.0f} min "
                    f"(target <= {TARGET_1000_MIN:.0f})"
                )
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "population.json").write_text(json.dumps(result, indent=2) + "\n")
    ok = all(r["rows_equal"] for r in result.get("engines", []))
    met = all(c["projected_1000_min"] <= TARGET_1000_MIN for c in result.get("cost", []))
    if not met:
        print(f"TARGET MISSED: 1,000 patients x 2 tasks would take over {TARGET_1000_MIN:.0f} min")
    return 0 if ok and met else 1


if __name__ == "__main__":
    sys.exit(main())
