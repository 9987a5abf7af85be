"""Seed 1 in simulation: FASF-AAN on the 15 virtual patients, both tasks, evaluation + 9 trials.

``reachassist study seed1 --out DIR [--quick]`` writes ``report.md``, PNG figures, ``trials.csv``
and ``summary.json`` into DIR. The paper's numbers stand beside the simulation's in the report.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from backend.devices.declare import measures_of
from backend.sim.results import ExoTrialResult
from backend.studies.common import md_table, run_parallel, write_csv, write_json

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
}
TRIAL_COLUMNS = (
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


def _run(job: Job) -> dict[str, Any]:
    from backend.devices.play import run_protocol
    from backend.sim.cohort import by_id

    r = run_protocol(job.task, job.patient, job.method, trials=job.trials, seed=job.seed)
    rating = by_id(job.patient).clinical_rating
    trials = []
    for t in r.trials:
        row = t.to_dict()
        row.pop("events")
        row.pop("phases")
        row.update(task=job.task, patient=job.patient, rating=rating, method=job.method)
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


def analyse(results: list[dict[str, Any]]) -> dict[str, Any]:
    rows = [t for r in results for t in r["trials"]]
    fasf = [t for t in rows if t["method"] == "fasf_aan"]
    evals = [t for t in fasf if t["index"] == 1]
    within = [abs(t["ranked_level"] - t["rating"]) <= 1 for t in evals]
    rho = float(spearmanr([t["fa"] for t in evals], [t["rating"] for t in evals])[0])

    def torque_pct(rating: int) -> float:
        xs = [t["torque_pct"] for t in fasf if t["rating"] == rating and t["kind"] == "assisted"]
        return float(np.mean(xs)) if xs else math.nan

    opposite = counted = 0
    for task in TASKS:
        for pid in sorted({t["patient"] for t in fasf}):
            seq = sorted(
                (t for t in fasf if t["task"] == task and t["patient"] == pid),
                key=lambda t: t["index"],
            )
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
    return {
        "fa_within_one_level": float(np.mean(within)) if within else math.nan,
        "fa_spearman": rho,
        "severe_torque_pct": torque_pct(0),
        "mild_torque_pct": torque_pct(3),
        "inverse_relation_fraction": opposite / counted if counted else math.nan,
        "inverse_relation_pairs": counted,
        "evaluation_fa_by_rating": by_rating,
        "n_runs": len(results),
        "n_trials": len(rows),
    }


def _figures(results: list[dict[str, Any]], out: Path) -> list[str]:
    import matplotlib.pyplot as plt

    names = []
    rows = [t for r in results for t in r["trials"] if t["method"] == "fasf_aan"]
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

    rows = [t for r in results for t in r["trials"]]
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
        from backend.controller.fasf_aan import FasfAanController, FasfAanParams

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


def _table8(results: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
    rows = [t for r in results for t in r["trials"] if t["method"] == "fasf_aan"]
    out = []
    for task in TASKS:
        for rating, label in ((0, "severe"), (3, "mild")):
            pids = sorted(
                {t["patient"] for t in rows if t["task"] == task and t["rating"] == rating}
            )[:2]
            for pid in pids:
                sel = [
                    t
                    for t in rows
                    if t["task"] == task and t["patient"] == pid and t["kind"] == "assisted"
                ]
                if not sel:
                    continue
                out.append(
                    (
                        TASK_LABEL[task],
                        pid,
                        label,
                        float(np.mean([t["fa"] for t in sel])),
                        float(np.mean([t["mean_torque_nm"] for t in sel])),
                        float(np.mean([t["torque_pct"] for t in sel])),
                        float(np.mean([t["completion_time_s"] for t in sel])),
                    )
                )
    return out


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
    summary.update(
        quick=quick, seed=seed, wall_time_s=time.perf_counter() - t0, targets=TARGETS, paper=PAPER
    )
    summary["targets_met"] = {
        "fa_within_one_level": summary["fa_within_one_level"] >= TARGETS["fa_within_one_level"],
        "fa_spearman": summary["fa_spearman"] >= TARGETS["fa_spearman"],
        "severe_torque_pct": summary["severe_torque_pct"] >= TARGETS["severe_torque_pct"],
        "mild_torque_pct": summary["mild_torque_pct"] <= TARGETS["mild_torque_pct"],
        "inverse_relation_fraction": summary["inverse_relation_fraction"]
        >= TARGETS["inverse_relation_fraction"],
    }
    rows = [t for r in results for t in r["trials"]]
    write_csv(out / "trials.csv", rows, TRIAL_COLUMNS)
    figures = _figures(results, out)
    ranked_fig, ranked_rows = _ranked_vs_fasf(results, out)
    if ranked_fig:
        figures.append(ranked_fig)
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(_report(summary, results, figures, ranked_rows))
    return summary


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
        f"{s['n_trials']} trials, seed {s['seed']}, {s['wall_time_s']:.0f} s wall.",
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
            ],
        ),
        "",
        "## Evaluation-trial FA by reference rating",
        "",
        md_table(["task and rating", "mean FA"], sorted(s["evaluation_fa_by_rating"].items())),
        "",
        "The paper: patients rated 3 and 1 had FA 2.96 / 0.78 (task 1) and 3.20 / 0.34 (task 2).",
        "",
        "## Table 8-style summary (assisted trials)",
        "",
        md_table(
            ["task", "patient", "class", "mean FA", "avg torque Nm", "% of 3.5 Nm", "avg time s"],
            _table8(results),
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
    lines += [
        "## Why the simulation differs from the paper",
        "",
        "- The quality of movement is compared on absolute time (the paper's reading, the",
        "  simulator's default `qom_time_base`): with controllers.md's normalised time a patient",
        "  who does not move at all still scores q_rms ~ 0.5 and FA ~ 1.2, which cannot give the",
        "  paper's FA of 0.34 or its 75-97 % torque for severe patients (docs/validation.md).",
        "- The mildest virtual patients complete in 4-7 s with small errors, which the default",
        "  thresholds (t_h = 5 s, q_h = 0.1) score near the top of the 0-4 FA scale, above the",
        "  paper's ~3 for its mild patients; the 0-4 FA scale runs above the 0-3 rating.",
        "- Severe patients' assistance alternates between trials: a completed assisted trial",
        "  scores a higher FA, so the next trial gets less torque (eq. 7). The paper reports",
        "  bands, not per-trial series, so the alternation itself cannot be compared.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
