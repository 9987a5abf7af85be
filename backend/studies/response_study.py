"""How the cohort responds to constant assistance: ``reachassist study response``.

``reachassist study response --out DIR [--quick]`` sweeps each seed-1 cohort patient (``--quick``:
one patient of each impairment class) on both exoskeleton tasks through
:data:`~backend.studies.response.SWEEP_TORQUES`, checks every sweep against its class's bounds
(:func:`~backend.studies.response.check_sweep`) and writes ``report.md``, a figure a task
(``response_<task>.png``: FA and completion time against the torque), ``sweep.csv`` (a row a
point) and ``summary.json`` into DIR. It was part of ``study seed1`` until issue 34 made it a
command of its own: the paper's reproduction does not wait for it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from backend.studies import common
from backend.studies.response import (
    FA_DIP,
    MAX_FA_STEP,
    SWEEP_TORQUES,
    TIME_RISE_S,
    assistance_sweep,
    check_sweep,
)
from backend.studies.seed1_analysis import TASK_LABEL, TASKS
from backend.studies.seed1_figures import RATING_COLOUR

#: ``--quick``: one patient of each class, severe to mild (tests/studies/test_response.py)
QUICK_PATIENTS = ("P05", "P02", "P07", "P01")
CSV_COLUMNS = (
    "task",
    "patient",
    "rating",
    "torque_nm",
    "completed",
    "completion_time_s",
    "fa",
)


def sweep_one(job: tuple[str, str, int]) -> dict[str, Any]:
    """The constant-assistance sweep of one cohort patient on one task, checked."""
    from backend.sim.cohort import by_id

    task, pid, seed = job
    points = assistance_sweep(task, pid, SWEEP_TORQUES, seed)
    rating = by_id(pid).clinical_rating or 0
    check = check_sweep(points, rating)
    return {
        "task": task,
        "patient": pid,
        "rating": rating,
        "max_fa_step": check.max_fa_step,
        "max_fa_dip": check.max_fa_dip,
        "max_time_rise_s": check.max_time_rise_s,
        "graded": check.graded,
        "points": [[p.torque_nm, p.completed, p.completion_time_s, p.fa] for p in points],
    }


def _patients(quick: bool) -> list[str]:
    from backend.sim.cohort import seed1

    return list(QUICK_PATIENTS) if quick else [p.id for p in seed1()]


def _figure(sweeps: list[dict[str, Any]], task: str, out: Path) -> str:
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    seen: set[int] = set()
    for r in (r for r in sweeps if r["task"] == task):
        torque = [p[0] for p in r["points"]]
        label = None if r["rating"] in seen else f"class {r['rating']}"
        seen.add(r["rating"])
        colour = RATING_COLOUR[r["rating"]]
        ax1.plot(torque, [p[3] for p in r["points"]], marker="o", color=colour, label=label)
        # a trial that did not finish is left off the time axis, not drawn at its limit
        times = [p[2] if p[1] else math.nan for p in r["points"]]
        ax2.plot(torque, times, marker="o", color=colour, label=label)
    ax1.set(xlabel="assistance held (N·m)", ylabel="FA (0-4)", ylim=(0, 4))
    ax1.set_title(f"{TASK_LABEL[task]}: functional ability")
    ax2.set(xlabel="assistance held (N·m)", ylabel="time to complete (s)")
    ax2.set_ylim(bottom=0)
    ax2.set_title(f"{TASK_LABEL[task]}: time to complete (finished trials)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    name = f"response_{task}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def report_md(summary: dict[str, Any], drawn: list[str]) -> str:
    sweeps = summary["response_sweep"]
    graded = sum(r["graded"] for r in sweeps)
    lines = [
        "# Response to constant assistance",
        "",
        f"{'One patient of each class' if summary['quick'] else 'Every seed-1 cohort patient'}, "
        f"both tasks, seed {summary['seed']}: trials at "
        f"{', '.join(f'{t:g}' for t in SWEEP_TORQUES)} N·m held from each phase's start "
        "(backend.studies.response). Each point is the second trial of a protocol, after the "
        "unassisted evaluation trial.",
        "",
        f"**{graded} of {len(sweeps)} sweeps graded**: FA never steps by more than the class's "
        f"bound between neighbouring torques nor falls by more than {FA_DIP:g}, the time to "
        f"complete never rises by more than {TIME_RISE_S:g} s with more help, and full "
        "assistance beats none (higher FA, shorter time).",
        "",
        *(f"![{name}]({name})" for name in drawn),
        "",
        common.md_table(
            ["task", "patient", "class", "FA at each torque", "largest step", "bound", "graded"],
            [
                (
                    TASK_LABEL[r["task"]],
                    r["patient"],
                    r["rating"],
                    " ".join(f"{pt[3]:.1f}" for pt in r["points"]),
                    r["max_fa_step"],
                    MAX_FA_STEP[r["rating"]],
                    "yes" if r["graded"] else "no",
                )
                for r in sweeps
            ],
        ),
        "",
        f"Wall time: {summary['wall_time_s']:.0f} s.",
        "",
    ]
    return "\n".join(lines)


def run_study(out: Path, options: common.StudyOptions = common.FULL_STUDY) -> dict[str, Any]:
    """Run the sweeps, write everything into ``out``; return the summary."""
    quick, seed, workers, quiet = options
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [(task, pid, seed) for task in TASKS for pid in _patients(quick)]
    sweeps = common.run_parallel(sweep_one, jobs, workers=workers, desc="response", quiet=quiet)
    fraction = sum(r["graded"] for r in sweeps) / len(sweeps)
    summary: dict[str, Any] = {
        "quick": quick,
        "seed": seed,
        "torques_nm": list(SWEEP_TORQUES),
        "response_sweep": sweeps,
        "response_graded_fraction": fraction,
        "targets_met": {"response_graded_fraction": fraction == 1.0},
        "wall_time_s": time.perf_counter() - t0,
    }
    common.write_csv(
        out / "sweep.csv",
        (
            dict(zip(CSV_COLUMNS, (r["task"], r["patient"], r["rating"], *pt), strict=True))
            for r in sweeps
            for pt in r["points"]
        ),
        CSV_COLUMNS,
    )
    drawn = [_figure(sweeps, task, out) for task in TASKS]
    common.write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report_md(summary, drawn))
    return summary
