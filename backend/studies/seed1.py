"""Seed 1 in simulation: FASF-AAN on the 15 virtual patients, both tasks, evaluation + 9 trials.

``reachassist study seed1 --out DIR [--quick]`` writes ``report.md``, PNG figures, ``trials.csv``
and ``summary.json`` into DIR. The paper's numbers stand beside the simulation's in the report.
The cohort's response to constant assistance is a study of its own (``study response``,
:mod:`backend.studies.response_study`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.studies.common import FULL_STUDY, StudyOptions, run_parallel, write_csv, write_json
from backend.studies.seed1_analysis import (
    EWMA_WEIGHT,
    PAPER,
    PAPER_FA_BY_RATING,
    QUICK_PATIENTS,
    QUICK_TRIALS,
    TARGETS,
    TASKS,
    TRACE_DECIMATE,
    TRIAL_COLUMNS,
    TRIALS,
    analyse,
)
from backend.studies.seed1_figures import figures, ranked_vs_fasf
from backend.studies.seed1_report import report_md


@dataclass(frozen=True)
class Job:
    task: str
    patient: str
    method: str
    trials: int
    seed: int
    traces: bool
    #: ``cohort`` (P01-P15), ``cases`` (Table 8's case studies) or ``ewma`` (the extension)
    group: str = "cohort"
    fa_weight: float = 1.0


def _phase_figures(t: Any) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Per movement state of a trial: the mean signed and mean absolute applied assistance
    while engaged (N·m), and the time spent in it (s)."""
    s = t.signals
    signed: dict[str, float] = {}
    absolute: dict[str, float] = {}
    for code in (int(c) for c in np.unique(s["state"][s["state"] > 0])):
        m = (s["state"] == code) & (s["assist"] > 0.5)
        if m.any():
            signed[f"Q{code}"] = float(np.mean(s["tau_applied"][m]))
            absolute[f"Q{code}"] = float(np.mean(np.abs(s["tau_applied"][m])))
    durations = {ph["state"]: float(ph["duration_s"]) for ph in t.phases}
    return signed, absolute, durations


def _run(job: Job) -> dict[str, Any]:
    from backend.devices.play import run_protocol
    from backend.sim.cohort import by_id

    extra: dict[str, Any] = {"fa_weight": job.fa_weight} if job.fa_weight != 1.0 else {}
    r = run_protocol(job.task, job.patient, job.method, trials=job.trials, seed=job.seed, **extra)
    rating = by_id(job.patient).clinical_rating
    trials = []
    for t in r.trials:
        row = t.to_dict()
        row.pop("events")
        row.pop("phases")
        row.update(
            task=job.task, patient=job.patient, rating=rating, method=job.method, group=job.group
        )
        if job.group == "cases":
            signed, absolute, durations = _phase_figures(t)
            row.update(phase_torque_nm=signed, phase_abs_torque_nm=absolute, phase_s=durations)
        if job.traces:
            s = t.signals
            row["trace"] = {
                k: s[k][::TRACE_DECIMATE].tolist()
                for k in ("t", "q", "tau_applied", "tau_patient", "state")
            }
        trials.append(row)
    return {"job": job, "status": r.status, "trials": trials, "wall_s": r.wall_time_s}


def _jobs(quick: bool, seed: int) -> list[Job]:
    from backend.sim.cohort import seed1

    patients = [p.id for p in seed1()]
    if quick:
        patients = list(QUICK_PATIENTS)
    trials = QUICK_TRIALS if quick else TRIALS
    methods = ("fasf_aan",) if quick else ("fasf_aan", "ranked")
    jobs = [
        Job(task, pid, m, trials, seed, traces=(m == "fasf_aan"))
        for task in TASKS
        for pid in patients
        for m in methods
    ]
    from backend.sim.cohort import seed1_cases

    cases = [c for c in seed1_cases() if not quick or c.id.split("-")[2] == "1"]
    jobs += [Job(c.task, c.id, "fasf_aan", trials, seed, False, group="cases") for c in cases]
    if not quick:
        jobs += [
            Job(task, pid, "fasf_aan", trials, seed, False, group="ewma", fa_weight=EWMA_WEIGHT)
            for task in TASKS
            for pid in patients
        ]
    # long runs first so the pool stays busy
    order = {0: 0, 1: 1, 2: 2, 3: 3}
    from backend.sim.cohort import by_id

    return sorted(jobs, key=lambda j: order[by_id(j.patient).clinical_rating or 0])


def run_study(out: Path, options: StudyOptions = FULL_STUDY) -> dict[str, Any]:
    """Run the study, write everything into ``out``; return the summary."""
    quick, seed, workers, quiet = options
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_parallel(_run, _jobs(quick, seed), workers=workers, desc="seed1", quiet=quiet)
    summary = analyse(results)
    summary.update(
        quick=quick, seed=seed, wall_time_s=time.perf_counter() - t0, targets=TARGETS, paper=PAPER
    )
    by_rating = summary["evaluation_fa_by_rating"]
    summary["paper_fa_by_rating"] = PAPER_FA_BY_RATING
    rows8 = summary["table8"]
    summary["targets_met"] = {
        "fa_within_one_level": summary["fa_within_one_level"] >= TARGETS["fa_within_one_level"],
        "fa_spearman": summary["fa_spearman"] >= TARGETS["fa_spearman"],
        "severe_torque_pct": summary["severe_torque_pct"] >= TARGETS["severe_torque_pct"],
        "mild_torque_pct": summary["mild_torque_pct"] <= TARGETS["mild_torque_pct"],
        "inverse_relation_fraction": summary["inverse_relation_fraction"]
        >= TARGETS["inverse_relation_fraction"],
        "alternating_pairs_fraction": summary["alternating_pairs_fraction"]
        <= TARGETS["alternating_pairs_fraction"],
        "evaluation_fa_by_rating": all(
            k in by_rating and abs(by_rating[k] - v) <= TARGETS["evaluation_fa_by_rating"]
            for k, v in PAPER_FA_BY_RATING.items()
        ),
        "table8_torque_pct": bool(rows8) and all(r["torque_met"] for r in rows8),
        "table8_time_s": bool(rows8) and all(r["time_met"] for r in rows8),
    }
    rows = [t for r in results for t in r["trials"]]
    write_csv(out / "trials.csv", rows, TRIAL_COLUMNS)
    drawn = figures(results, out)
    ranked_fig, ranked_rows = ranked_vs_fasf(results, out)
    if ranked_fig:
        drawn.append(ranked_fig)
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report_md(summary, results, drawn, ranked_rows))
    return summary
