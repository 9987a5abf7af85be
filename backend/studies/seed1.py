"""Seed 1 in simulation: FASF-AAN on the 15 virtual patients, both tasks, evaluation + 9 trials.

``reachassist study seed1 --out DIR [--quick]`` writes ``report.md``, PNG figures, ``trials.csv``
and ``summary.json`` into DIR. The paper's numbers stand beside the simulation's in the report.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from backend.controller.fasf_aan import FasfAanParams
from backend.devices.declare import measures_of
from backend.sim.results import ExoTrialResult
from backend.studies.common import md_table, run_parallel, write_csv, write_json
from backend.studies.response import MAX_FA_STEP, SWEEP_TORQUES, assistance_sweep, check_sweep

TASKS = ("pick_and_place", "table_to_mouth")
TASK_LABEL = {
    "pick_and_place": "Task 1, pick-and-place",
    "table_to_mouth": "Task 2, table-to-mouth",
}
TRIALS = 10  # the unassisted evaluation T1 + 9 assisted trials
QUICK_PATIENTS = ("P05", "P06", "P01", "P03", "P07", "P02")
QUICK_TRIALS = 4
TRACE_DECIMATE = 20

PAPER = {
    "fa_rated_3_task1": 2.96,
    "fa_rated_1_task1": 0.78,
    "fa_rated_3_task2": 3.20,
    "fa_rated_1_task2": 0.34,
    "severe_torque_pct": (75.14, 97.14),
    "mild_torque_pct": (5.43, 24.85),
}
TARGETS = {
    "fa_within_one_level": 0.90,
    "fa_spearman": 0.85,
    "severe_torque_pct": 70.0,
    "mild_torque_pct": 30.0,
    "inverse_relation_fraction": 0.80,
    "alternating_pairs_fraction": 0.10,
    "evaluation_fa_by_rating": 0.5,  # each within this of the paper's (absolute)
    "table8_torque_pct": 0.25,  # each within this share of the paper's (relative)
    "table8_time_s": 0.30,
}
#: the paper's evaluation FA of its patients rated 3 and 1 (section V.B), by task and rating
PAPER_FA_BY_RATING = {
    "pick_and_place_rating_3": 2.96,
    "pick_and_place_rating_1": 0.78,
    "table_to_mouth_rating_3": 3.20,
    "table_to_mouth_rating_1": 0.34,
}
#: FA change between consecutive assisted trials that counts as a swing, and how many swings
#: make a patient-task pair "alternating"
ALTERNATION_STEP = 1.0
ALTERNATION_SWINGS = 2
#: the extension compared with eq. 7 (a FASF-AAN option, off by default): this weight
EWMA_WEIGHT = 0.5
TRIAL_COLUMNS = (
    "group",
    "task",
    "patient",
    "rating",
    "method",
    *(m.name for m in measures_of(ExoTrialResult)),
)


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


def _sweep(job: tuple[str, str, int]) -> dict[str, Any]:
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


def inverse_relation_pairs(fa: list[float], tau_next: list[float]) -> tuple[int, int]:
    """(opposite, counted): consecutive trials whose FA change and the next trial's torque change
    have opposite signs, among the pairs where FA changed by more than 0.01."""
    opposite = counted = 0
    for k in range(1, len(fa)):
        dfa = fa[k] - fa[k - 1]
        dtau = tau_next[k] - tau_next[k - 1]
        if abs(dfa) <= 0.01:
            continue
        counted += 1
        if dfa * dtau < 0.0:
            opposite += 1
    return opposite, counted


def _mean(xs: list[float]) -> float:
    return float(np.mean(xs)) if xs else math.nan


def alternates(fa: list[float]) -> bool:
    """A series of assisted trials' FA swings: it changes by more than ``ALTERNATION_STEP``
    between consecutive trials at least ``ALTERNATION_SWINGS`` times (a fail / complete cycle)."""
    swings = sum(1 for a, b in itertools.pairwise(fa) if abs(b - a) > ALTERNATION_STEP)
    return swings >= ALTERNATION_SWINGS


def _series(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """The trials of each (task, patient), in order."""
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for t in sorted(rows, key=lambda t: t["index"]):
        out.setdefault((t["task"], t["patient"]), []).append(t)
    return out


def alternation(rows: list[dict[str, Any]]) -> tuple[float, list[str]]:
    """The fraction of patient-task pairs whose assisted trials alternate (:func:`alternates`),
    and those pairs (``"task patient"``)."""
    series = _series(rows)
    bad = [
        f"{task} {pid}"
        for (task, pid), seq in series.items()
        if alternates([t["fa"] for t in seq if t["kind"] == "assisted"])
    ]
    return (len(bad) / len(series) if series else math.nan), bad


def controller_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """What a variant of the controller does to a cohort: alternation, mean assistance of the
    assisted trials (% of the maximum), the share of assisted trials completed."""
    assisted = [t for t in rows if t["kind"] == "assisted"]
    frac, pairs = alternation(rows)
    return {
        "alternating_pairs_fraction": frac,
        "alternating_pairs": pairs,
        "mean_torque_pct": _mean([t["torque_pct"] for t in assisted]),
        "completed_fraction": _mean([t["completed"] for t in assisted]),
    }


#: N·m, the maximum the study's protocols give (seed 1's, FASF-AAN's default)
TAU0 = FasfAanParams().tau0


def table8(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table 8 beside the simulation of seed 1's case studies: a row per line of the table."""
    from backend.sim.cohort import PAPER_SIGN, seed1_cases

    rows = [t for r in results for t in r["trials"] if t.get("group") == "cases"]
    series = _series(rows)
    out: list[dict[str, Any]] = []
    for case in seed1_cases():
        seq = series.get((case.task, case.id))
        if not seq:
            continue
        assisted = [t for t in seq if t["kind"] == "assisted"]
        evaluation = next(t for t in seq if t["index"] == 1)
        sign = PAPER_SIGN[case.task]  # the simulator's torques in the paper's signs
        phase_nm: dict[str, float] = {}
        for q in sorted({q for t in assisted for q in t["phase_torque_nm"]}):
            vals = [t["phase_torque_nm"][q] for t in assisted if q in t["phase_torque_nm"]]
            phase_nm[q] = sign * float(np.mean(vals))
        for e in case.table8:
            if e.phase is None:
                pct = _mean([t["torque_pct"] for t in assisted])
                nm = _mean([t["mean_torque_nm"] for t in assisted])
                secs = _mean([t["completion_time_s"] for t in assisted])
            else:  # over the assisted trials in which the help engaged in that phase
                engaged = [t for t in assisted if e.phase in t["phase_abs_torque_nm"]]
                pct = 100.0 * _mean([t["phase_abs_torque_nm"][e.phase] for t in engaged]) / TAU0
                nm = phase_nm.get(e.phase, 0.0)
                secs = _mean([t["phase_s"].get(e.phase, 0.0) for t in assisted])
            torque_ok = abs(pct - e.torque_pct) <= TARGETS["table8_torque_pct"] * e.torque_pct
            if e.time_more_than:
                time_ok = secs >= e.time_s
            else:
                time_ok = abs(secs - e.time_s) <= TARGETS["table8_time_s"] * e.time_s
            out.append(
                {
                    "task": case.task,
                    "case": case.case,
                    "patient": case.id,
                    "phase": e.phase,
                    "paper_fa": case.paper_fa,
                    "sim_fa": float(evaluation["fa"]),
                    "sim_mean_assisted_fa": float(np.mean([t["fa"] for t in assisted]))
                    if assisted
                    else math.nan,
                    "paper_torque_pct": e.torque_pct,
                    "sim_torque_pct": pct,
                    "paper_torque_nm": e.torque_nm,
                    "sim_torque_nm": nm,
                    "paper_phase_torque_nm": dict(case.paper_phase_torque_nm),
                    "sim_phase_torque_nm": phase_nm,
                    "paper_time_s": e.time_s,
                    "paper_time_more_than": e.time_more_than,
                    "sim_time_s": secs,
                    "torque_met": bool(torque_ok),
                    "time_met": bool(time_ok),
                    "level": case.level,
                }
            )
    return out


def analyse(results: list[dict[str, Any]]) -> dict[str, Any]:
    every = [t for r in results for t in r["trials"]]
    rows = [t for t in every if t.get("group", "cohort") == "cohort"]
    fasf = [t for t in rows if t["method"] == "fasf_aan"]
    evals = [t for t in fasf if t["index"] == 1]
    within = [abs(t["ranked_level"] - t["rating"]) <= 1 for t in evals]
    rho = float(spearmanr([t["fa"] for t in evals], [t["rating"] for t in evals])[0])

    def torque_pct(rating: int) -> float:
        return _mean(
            [t["torque_pct"] for t in fasf if t["rating"] == rating and t["kind"] == "assisted"]
        )

    opposite = counted = 0
    for seq in _series(fasf).values():
        fa = [t["fa"] for t in seq[:-1]]
        tau = [t["tau_aan_nm"] for t in seq[1:]]
        o, c = inverse_relation_pairs(fa, tau)
        opposite, counted = opposite + o, counted + c
    by_rating = {}
    for task in TASKS:
        for rating in (0, 1, 2, 3):
            sel = [t for t in evals if t["task"] == task and t["rating"] == rating]
            if sel:
                by_rating[f"{task}_rating_{rating}"] = float(np.mean([t["fa"] for t in sel]))
    alternating, pairs = alternation(fasf)
    ewma = [t for t in every if t.get("group") == "ewma"]
    return {
        "fa_within_one_level": float(np.mean(within)) if within else math.nan,
        "fa_spearman": rho,
        "severe_torque_pct": torque_pct(0),
        "mild_torque_pct": torque_pct(3),
        "inverse_relation_fraction": opposite / counted if counted else math.nan,
        "inverse_relation_pairs": counted,
        "evaluation_fa_by_rating": by_rating,
        "alternating_pairs_fraction": alternating,
        "alternating_pairs": pairs,
        "table8": table8(results),
        "ewma": (
            {
                "fa_weight": EWMA_WEIGHT,
                "eq7": controller_figures(fasf),
                "weighted": controller_figures(ewma),
            }
            if ewma
            else None
        ),
        "n_runs": len(results),
        "n_trials": len(rows),  # the cohort's (P01-P15)
        "n_trials_all": len(every),  # with the case studies' and the extension's
    }


def _cohort_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The trials of the cohort P01-P15 (not the case studies' nor the extension's)."""
    return [t for r in results for t in r["trials"] if t.get("group", "cohort") == "cohort"]


def _figures(results: list[dict[str, Any]], out: Path) -> list[str]:
    import matplotlib.pyplot as plt

    names = []
    rows = [t for t in _cohort_rows(results) if t["method"] == "fasf_aan"]
    for task in TASKS:
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        for rating, color in zip(
            (0, 1, 2, 3), ("#b2182b", "#ef8a62", "#67a9cf", "#2166ac"), strict=True
        ):
            sel = [t for t in rows if t["task"] == task and t["rating"] == rating]
            if not sel:
                continue
            idx = sorted({t["index"] for t in sel})
            for ax, key in ((ax1, "fa"), (ax2, "torque_pct")):
                vals = [[t[key] for t in sel if t["index"] == i] for i in idx]
                mean = [np.mean(v) for v in vals]
                se = [np.std(v, ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0.0 for v in vals]
                ax.errorbar(
                    idx, mean, yerr=se, marker="o", capsize=3, color=color, label=f"rating {rating}"
                )
        ax1.set(xlabel="trial", ylabel="FA (0-4)", title=f"{TASK_LABEL[task]}: FA per trial")
        ax2.set(
            xlabel="trial",
            ylabel="assistance (% of tau0)",
            title="torque assistance per trial (engaged time)",
        )
        ax1.legend()
        fig.tight_layout()
        name = f"fig_fa_torque_across_trials_{task}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
        # traces of two severe and two mild patients, their second (first assisted) trial
        traced = [t for t in rows if t["task"] == task and t["index"] == 2 and "trace" in t]
        pick = [t for t in traced if t["rating"] == 0][:2] + [
            t for t in traced if t["rating"] == 3
        ][:2]
        if pick:
            fig, axes = plt.subplots(len(pick), 1, figsize=(10, 2.4 * len(pick)), squeeze=False)
            for ax, t in zip(axes[:, 0], pick, strict=True):
                tr = t["trace"]
                tt = np.asarray(tr["t"]) - tr["t"][0]
                ax.plot(tt, np.degrees(tr["q"]), color="#1f4e79", label="joint angle (deg)")
                ax.set_ylabel("angle (deg)")
                ax_t = ax.twinx()
                ax_t.plot(tt, tr["tau_applied"], "--", color="#c0392b", label="assistance (Nm)")
                ax_t.set_ylabel("torque (Nm)")
                ax.set_title(
                    f"{t['patient']} (rating {t['rating']}), trial 2: "
                    f"FA {t['fa']:.2f}, tau_AAN {t['tau_aan_nm']:.2f} Nm",
                    fontsize=9,
                )
            axes[-1, 0].set_xlabel("time in trial (s)")
            fig.tight_layout()
            name = f"fig_traces_{task}.png"
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
            names.append(name)
    evals = [t for t in rows if t["index"] == 1]
    fig, ax = plt.subplots(figsize=(5, 4))
    for task, marker in zip(TASKS, ("o", "s"), strict=True):
        sel = [t for t in evals if t["task"] == task]
        jitter = np.linspace(-0.12, 0.12, len(sel))
        ax.scatter(
            [t["rating"] + j for t, j in zip(sel, jitter, strict=True)],
            [t["fa"] for t in sel],
            marker=marker,
            label=TASK_LABEL[task],
        )
    ax.set(
        xlabel="reference clinical rating (ARAT-adapted)",
        ylabel="FA of the evaluation trial",
        xticks=[0, 1, 2, 3],
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_fa_vs_rating.png", dpi=110)
    plt.close(fig)
    names.append("fig_fa_vs_rating.png")
    return names


def _ranked_vs_fasf(results: list[dict[str, Any]], out: Path) -> tuple[str | None, list[Any]]:
    import matplotlib.pyplot as plt

    rows = _cohort_rows(results)
    ranked = [t for t in rows if t["method"] == "ranked"]
    if not ranked:
        return None, []
    fasf = [
        t for t in rows if t["method"] == "fasf_aan" and t["index"] < max(u["index"] for u in rows)
    ]
    table = []
    chosen: list[dict[str, Any]] = []
    for target in (1.8, 2.1):  # two different patients, as in the paper's Figs. 14-15
        pool = [t for t in fasf if all(t["patient"] != c["patient"] for c in chosen)] or fasf
        chosen.append(min(pool, key=lambda t: abs(t["fa"] - target)))
    fig, ax = plt.subplots(figsize=(6, 4))
    for t in chosen:
        nxt_f = [
            u
            for u in rows
            if u["method"] == "fasf_aan"
            and u["task"] == t["task"]
            and u["patient"] == t["patient"]
            and u["index"] == t["index"] + 1
        ]
        from backend.controller.fasf_aan import FasfAanController

        tau_f = FasfAanController(t["task"], FasfAanParams(method="fasf")).torque_for(t["fa"])
        tau_r = FasfAanController(t["task"], FasfAanParams(method="ranked")).torque_for(t["fa"])
        table.append(
            (
                t["patient"],
                t["task"],
                t["index"],
                t["fa"],
                tau_f,
                tau_r,
                nxt_f[0]["tau_aan_nm"] if nxt_f else math.nan,
            )
        )
    fas = np.linspace(0, 4, 161)
    ff = FasfAanController("table_to_mouth", FasfAanParams(method="fasf"))
    fr = FasfAanController("table_to_mouth", FasfAanParams(method="ranked"))
    ax.plot(fas, [ff.torque_for(f) for f in fas], label="FASF (eq. 7 on FA)")
    ax.step(fas, [fr.torque_for(f) for f in fas], where="post", label="ranked method")
    for row in table:
        ax.axvline(row[3], color="grey", lw=0.8, ls=":")
        ax.annotate(f"{row[0]} FA {row[3]:.2f}", (row[3], row[4]), fontsize=8)
    ax.set(
        xlabel="FA of the previous trial",
        ylabel="next trial's tau_AAN (Nm)",
        title="ranked method vs FASF",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig_ranked_vs_fasf.png", dpi=110)
    plt.close(fig)
    return "fig_ranked_vs_fasf.png", table


def run_study(
    out: Path,
    *,
    quick: bool = False,
    seed: int = 0,
    workers: int | None = None,
    quiet: bool = False,
) -> dict[str, Any]:
    """Run the study, write everything into ``out``; return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_parallel(_run, _jobs(quick, seed), workers=workers, desc="seed1", quiet=quiet)
    summary = analyse(results)
    sweeps: list[dict[str, Any]] = []
    if not quick:  # every cohort patient's response to constant assistance (docs/simulator.md)
        from backend.sim.cohort import seed1 as cohort

        sweep_jobs = [(task, p.id, seed) for task in TASKS for p in cohort()]
        sweeps = run_parallel(_sweep, sweep_jobs, workers=workers, desc="sweep", quiet=quiet)
    summary["response_sweep"] = sweeps
    summary["response_graded_fraction"] = (
        float(np.mean([r["graded"] for r in sweeps])) if sweeps else None
    )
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
    if sweeps:
        summary["targets_met"]["response_graded_fraction"] = all(r["graded"] for r in sweeps)
    rows = [t for r in results for t in r["trials"]]
    write_csv(out / "trials.csv", rows, TRIAL_COLUMNS)
    figures = _figures(results, out)
    ranked_fig, ranked_rows = _ranked_vs_fasf(results, out)
    if ranked_fig:
        figures.append(ranked_fig)
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(_report(summary, results, figures, ranked_rows))
    return summary


def _nm_words(r: dict[str, Any]) -> str:
    phases = r["paper_phase_torque_nm"]
    if phases:
        return " / ".join(f"{v:+.2f}" for v in phases.values())
    return "±" if r["paper_torque_nm"] is None else f"{r['paper_torque_nm']:+.2f}"


def _nm_sim_words(r: dict[str, Any]) -> str:
    if r["paper_phase_torque_nm"]:
        return " / ".join(
            f"{r['sim_phase_torque_nm'].get(q, 0.0):+.2f}" for q in r["paper_phase_torque_nm"]
        )
    return f"{r['sim_torque_nm']:+.2f}"


def _missed_words(r: dict[str, Any]) -> str:
    missed = [w for w, ok in (("assistance", r["torque_met"]), ("time", r["time_met"])) if not ok]
    return "no: " + ", ".join(missed)


#: the differences left, in the model's terms (docs/validation.md has the figures of the full run)
WHY_DIFFERENT = (
    "- The quality of movement is compared on absolute time (the paper's reading, the",
    "  simulator's default `qom_time_base`): with controllers.md's normalised time a patient",
    "  who does not move at all still scores q_rms ~ 0.5 and FA ~ 1.2, which cannot give the",
    "  paper's FA of 0.34 or its 75-97 % torque for severe patients (docs/validation.md).",
)
#: why Table 8's lines are missed where they are, in the model's terms
WHY_TABLE8 = (
    "- Mild cases: Table 8's 5-25 % of the maximum is, by eq. 7, an assisted FA of 3.0-3.8, ",
    "  near-healthy trials of 11-21 s. The virtual mild cases, fitted to their evaluation FA of",
    "  1.8-2.5, sit between impairment classes 1 and 2, whose unloaded full-range reach is",
    "  slow: help lifts the load they carry (Hill's relation), not their pace, so their",
    "  assisted trials stay slower and score lower, eq. 7 gives them more, and the friction",
    "  compensation (~0.25 N·m, part of the applied torque the table averages) adds to it.",
    "- Pick-and-place's severe cases: the shoulder turns about a vertical axis with the arm's",
    "  weight carried, so once the device helps (after the phase's time limit) even the",
    "  weakest case finishes; its assisted trials score FA ~1 and eq. 7 gives it less than the",
    "  paper's. Severe 2 is fitted across a jump of the evaluation FA (a trial that fails a",
    "  phase ends there and the phases never reached count as missed); helped, it completes",
    "  quickly, scores FA >= 1.5, and the paper's onset rule then helps it from each phase's",
    "  start, as a mild patient, with shorter phases and less torque.",
    "- Table-to-mouth's severe cases, whose help must lift the forearm's weight, are where the",
    "  model and Table 8 agree best.",
)


def _report(
    summary: dict[str, Any],
    results: list[dict[str, Any]],
    figures: list[str],
    ranked_rows: list[Any],
) -> str:
    s = summary
    met = s["targets_met"]
    lines = [
        "# Seed 1 in simulation: FASF-AAN on the virtual cohort",
        "",
        f"{'Quick subset' if s['quick'] else 'Full study'}: {s['n_runs']} protocols, "
        f"{s['n_trials_all']} trials ({s['n_trials']} of the cohort), seed {s['seed']}, "
        f"{s['wall_time_s']:.0f} s wall.",
        "",
        "## Headline figures against the targets and the paper",
        "",
        md_table(
            ["measure", "simulation", "target", "met", "paper"],
            [
                (
                    "FA ranked level within 1 of the rating",
                    s["fa_within_one_level"],
                    ">= 0.90",
                    met["fa_within_one_level"],
                    "agreement reported, no fraction",
                ),
                (
                    "Spearman (evaluation FA vs rating)",
                    s["fa_spearman"],
                    ">= 0.85",
                    met["fa_spearman"],
                    "-",
                ),
                (
                    "severe (rating 0) torque, % of tau0",
                    s["severe_torque_pct"],
                    ">= 70",
                    met["severe_torque_pct"],
                    "75.14-97.14",
                ),
                (
                    "mild (rating 3) torque, % of tau0",
                    s["mild_torque_pct"],
                    "<= 30",
                    met["mild_torque_pct"],
                    "5.43-24.85",
                ),
                (
                    "next torque opposite to the FA change",
                    s["inverse_relation_fraction"],
                    ">= 0.80",
                    met["inverse_relation_fraction"],
                    "Figs. 8-9: inverse relation",
                ),
                (
                    "patient-task pairs whose assisted FA swings (> 1.0, twice or more)",
                    s["alternating_pairs_fraction"],
                    "<= 0.10",
                    met["alternating_pairs_fraction"],
                    "Figs. 8-9: smooth",
                ),
                (
                    "evaluation FA by rating within 0.5 of the paper's",
                    "see below",
                    "each",
                    met["evaluation_fa_by_rating"],
                    "2.96 / 0.78, 3.20 / 0.34",
                ),
                (
                    "Table 8 assistance within 25 % of the paper's",
                    f"{sum(r['torque_met'] for r in s['table8'])} of {len(s['table8'])}",
                    "each",
                    met["table8_torque_pct"],
                    "Table 8",
                ),
                (
                    "Table 8 times within 30 % of the paper's (or above its '>')",
                    f"{sum(r['time_met'] for r in s['table8'])} of {len(s['table8'])}",
                    "each",
                    met["table8_time_s"],
                    "Table 8",
                ),
            ],
        ),
        "",
        "## Evaluation-trial FA by reference rating",
        "",
        md_table(
            ["task and rating", "mean FA", "paper", "within 0.5"],
            [
                (
                    k,
                    v,
                    PAPER_FA_BY_RATING.get(k, "-"),
                    abs(v - PAPER_FA_BY_RATING[k]) <= TARGETS["evaluation_fa_by_rating"]
                    if k in PAPER_FA_BY_RATING
                    else "-",
                )
                for k, v in sorted(s["evaluation_fa_by_rating"].items())
            ],
        ),
        "",
        "The paper: patients rated 3 and 1 had FA 2.96 / 0.78 (task 1) and 3.20 / 0.34 (task 2).",
        "",
        "## Table 8: the case studies, paper beside simulation",
        "",
        "Each case is a virtual patient fitted to one figure, its evaluation FA on its task",
        "(`scripts/fit_seed1_cases.py`); its assistance and times are predictions. Assistance in",
        "% of 3.5 N·m while it is engaged, over the assisted trials (a phase's own where the paper",
        "gives one); N·m in the paper's signs (its elbow flexion is negative, the simulator's",
        "positive); times: the assisted trials' completion time, or the phase's duration.",
        "",
        md_table(
            [
                "task",
                "case",
                "phase",
                "FA paper / sim",
                "% paper",
                "% sim",
                "N·m paper",
                "N·m sim",
                "time paper (s)",
                "time sim (s)",
                "met",
            ],
            [
                (
                    TASK_LABEL[r["task"]],
                    f"{r['case']} ({r['patient']})",
                    r["phase"] or "trial",
                    f"{r['paper_fa']:.1f} / {r['sim_fa']:.2f}",
                    r["paper_torque_pct"],
                    r["sim_torque_pct"],
                    _nm_words(r),
                    _nm_sim_words(r),
                    f"{'> ' if r['paper_time_more_than'] else ''}{r['paper_time_s']:.0f}",
                    r["sim_time_s"],
                    "yes" if r["torque_met"] and r["time_met"] else _missed_words(r),
                )
                for r in s["table8"]
            ],
        ),
        "",
    ]
    if s.get("response_sweep"):
        lines += [
            "## Response to constant assistance (every cohort patient)",
            "",
            "Trials at 0, 0.5 ... 3.5 N·m held from each phase's start (backend.studies.response):",
            "FA at each torque, the largest step between neighbouring torques and the bound of",
            "the patient's class, and whether completion time never rose with more help.",
            "",
            md_table(
                [
                    "task",
                    "patient",
                    "class",
                    "FA at 0 ... 3.5 N·m",
                    "largest step",
                    "bound",
                    "graded",
                ],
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
                    for r in s["response_sweep"]
                ],
            ),
            "",
        ]
    if s.get("ewma"):
        e = s["ewma"]
        lines += [
            "## Beyond the paper: eq. 7 fed with a weighted FA",
            "",
            f"The same cohort with FASF-AAN's `fa_weight` = {e['fa_weight']:g} (an extension of",
            "this project, off by default): eq. 7 gets `w FA_last + (1 - w) FA_mean` instead of",
            "the last trial's FA alone.",
            "",
            md_table(
                ["", "eq. 7 (the paper)", f"weighted FA (w = {e['fa_weight']:g})"],
                [
                    (
                        "pairs whose FA swings",
                        e["eq7"]["alternating_pairs_fraction"],
                        e["weighted"]["alternating_pairs_fraction"],
                    ),
                    (
                        "mean assistance, % of 3.5 N·m",
                        e["eq7"]["mean_torque_pct"],
                        e["weighted"]["mean_torque_pct"],
                    ),
                    (
                        "assisted trials completed",
                        e["eq7"]["completed_fraction"],
                        e["weighted"]["completed_fraction"],
                    ),
                ],
            ),
            "",
        ]
    if ranked_rows:
        lines += [
            "## Ranked method vs FASF",
            "",
            md_table(
                [
                    "patient",
                    "task",
                    "trial",
                    "FA",
                    "FASF tau next (Nm)",
                    "ranked tau next (Nm)",
                    "simulated next tau",
                ],
                ranked_rows,
            ),
            "",
            "FA near 1.8 and 2.1 rank to the same level 2 and so the same torque (1.75 Nm) under",
            "the ranked method; FASF separates them, as in the paper's Figs. 14-15.",
            "",
        ]
    missed8 = [r for r in s["table8"] if not (r["torque_met"] and r["time_met"])]
    lines += [
        "## Why the simulation differs from the paper",
        "",
        *WHY_DIFFERENT,
        *(WHY_TABLE8 if missed8 else ()),
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
