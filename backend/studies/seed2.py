"""Seed 2 in simulation: the motion-trend force field on eight healthy virtual subjects.

Circle tracking, six laps (2 active, 2 poor, 2 slacking; seed 2 section 4.1).
``reachassist study seed2 --out DIR [--quick]`` writes ``report.md``, PNG figures, ``laps.csv``
and ``summary.json`` into DIR.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.studies.common import (
    FULL_STUDY,
    StudyOptions,
    md_table,
    run_parallel,
    write_csv,
    write_json,
)

MODES = ("active", "poor", "slacking")
QUICK_SUBJECTS = ("S01", "S07", "S04")
PAPER: dict[str, Any] = {
    "mae_mm": {"active": 19.3, "poor": 46.3, "slacking": 34.9},
    "anaf_n": {"active": 1.21, "poor": 16.10, "slacking": 5.65},
    "ataf_n": {"active": 0.14, "poor": 0.17, "slacking": 4.32},
    "anaf_active_vs_poor_reduction_pct": 92.48,
    "ataf_active_vs_slacking_reduction_pct": 90.0,
    "fall_to_zero_s": 0.2,
}
TARGETS = {
    "anaf_active_vs_poor_reduction_pct": 85.0,
    "ataf_active_vs_slacking_reduction_pct": 85.0,
    "fall_to_zero_within_0_25s_fraction": 0.90,
}
LAP_COLUMNS = (
    "subject",
    "index",
    "subject_mode",
    "lap_time_s",
    "completed",
    "mae_mm",
    "max_deviation_mm",
    "anaf_n",
    "ataf_n",
    "mean_k_ani",
    "mean_k_ati",
    "mse_mm2",
    "anaf_sq_n2",
    "ataf_sq_n2",
)
TRACE_DECIMATE = 2


@dataclass(frozen=True)
class Job:
    subject: str
    seed: int
    traces: bool


def normal_fall_events(
    sig: dict[str, np.ndarray], *, f_ha_max: float = 10.0, r_s: float = 0.015, dt: float = 0.008
) -> list[float]:
    """Fall times (s) of the normal assistance after the onset of a good normal trend.

    controllers.md section 6: an onset is the hand, outside R_s, turning its normal force toward
    the path (F_ha < 0 with |F_ha| >= 0.2 F_ha_max) after at least 0.5 s of F_ha >= 0; the fall
    time runs from the onset until |F_an| < 0.2 N. Onsets while the field is already below 0.2 N
    are not counted (there is nothing to fall). An event whose field never falls counts as inf.
    """
    f_ha, f_an, d = sig["f_ha"], sig["f_an"], sig["d"]
    need = round(0.5 / dt)
    out: list[float] = []
    run = 0
    armed = False  # after >= 0.5 s of F_ha >= 0, until the trend turns
    n = len(f_ha)
    for i in range(n):
        if f_ha[i] >= 0.0:
            run += 1
            armed = armed or run >= need
            continue
        run = 0
        if armed and -f_ha[i] >= 0.2 * f_ha_max:
            armed = False
            if d[i] > r_s and f_an[i] >= 0.2:
                j = i
                while j < n and f_an[j] >= 0.2:
                    j += 1
                out.append((j - i) * dt if j < n else math.inf)
    return out


def tangential_fall_times(
    sig: dict[str, np.ndarray], *, f_htd_max_rate: float = 25.0, dt: float = 0.008
) -> list[float]:
    """Fall times (s) of the tangential assistance after the tangential force starts rising
    (F_htd >= F_htd_max) while |F_at| >= 0.2 N, until |F_at| < 0.2 N (no target, section 6)."""
    f_htd, f_at = sig["f_htd"], sig["f_at"]
    out = []
    i, n = 1, len(f_htd)
    while i < n:
        if f_htd[i] >= f_htd_max_rate > f_htd[i - 1] and f_at[i] >= 0.2:
            j = i
            while j < n and f_at[j] >= 0.2:
                j += 1
            out.append((j - i) * dt if j < n else math.inf)
            i = j
        i += 1
    return out


def _run(job: Job) -> dict[str, Any]:
    from backend.devices.play import run_protocol

    r = run_protocol("circle_tracking", job.subject, "motion_trend", trials=6, seed=job.seed)
    laps = [dict(lap.measures(), subject=job.subject) for lap in r.trials]
    normal, tangential = [], []
    traces = []
    for trial in r.trials:
        normal += normal_fall_events(trial.signals)
        tangential += tangential_fall_times(trial.signals)
        if job.traces:
            s = trial.signals
            traces.append(
                {
                    "mode": trial.result.subject_mode,
                    **{
                        k: s[k][::TRACE_DECIMATE].tolist()
                        for k in ("t", "d", "f_an", "f_at", "k_ani", "k_ati", "x", "y")
                    },
                }
            )
    return {
        "job": job,
        "status": r.status,
        "laps": laps,
        "normal_falls": normal,
        "tangential_falls": tangential,
        "traces": traces,
    }


def analyse(results: list[dict[str, Any]]) -> dict[str, Any]:
    laps = [lap for r in results for lap in r["laps"]]

    def per_mode(key: str) -> dict[str, dict[str, float]]:
        out = {}
        for m in MODES:
            per_subject = [
                np.mean(
                    [lap[key] for lap in laps if lap["subject_mode"] == m and lap["subject"] == s]
                )
                for s in sorted({lap["subject"] for lap in laps})
            ]
            out[m] = {
                "mean": float(np.mean(per_subject)),
                "sd": float(np.std(per_subject, ddof=1)) if len(per_subject) > 1 else 0.0,
            }
        return out

    mae, anaf, ataf = per_mode("mae_mm"), per_mode("anaf_n"), per_mode("ataf_n")
    falls = [f for r in results for f in r["normal_falls"]]
    tang = [f for r in results for f in r["tangential_falls"]]
    return {
        "mae_mm": {m: v["mean"] for m, v in mae.items()},
        "anaf_n": {m: v["mean"] for m, v in anaf.items()},
        "ataf_n": {m: v["mean"] for m, v in ataf.items()},
        "sd": {
            "mae_mm": {m: v["sd"] for m, v in mae.items()},
            "anaf_n": {m: v["sd"] for m, v in anaf.items()},
            "ataf_n": {m: v["sd"] for m, v in ataf.items()},
        },
        "mean_squared": {
            key: {
                m: float(np.mean([lap[key] for lap in laps if lap["subject_mode"] == m]))
                for m in MODES
            }
            for key in ("mse_mm2", "anaf_sq_n2", "ataf_sq_n2")
        },
        "anaf_active_vs_poor_reduction_pct": 100.0
        * (1.0 - anaf["active"]["mean"] / anaf["poor"]["mean"]),
        "ataf_active_vs_slacking_reduction_pct": 100.0
        * (1.0 - ataf["active"]["mean"] / ataf["slacking"]["mean"]),
        "fall_to_zero_within_0_25s_fraction": float(np.mean([f <= 0.25 for f in falls]))
        if falls
        else math.nan,
        "fall_events": len(falls),
        "median_normal_fall_time_s": float(np.median(falls)) if falls else math.nan,
        "tangential_fall_time_s": float(np.median(tang)) if tang else math.nan,
        "tangential_events": len(tang),
        "n_subjects": len(results),
    }


def _figures(results: list[dict[str, Any]], summary: dict[str, Any], out: Path) -> list[str]:
    import matplotlib.pyplot as plt

    names = []
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, key, label in zip(
        axes, ("mae_mm", "anaf_n", "ataf_n"), ("MAE (mm)", "ANAF (N)", "ATAF (N)"), strict=True
    ):
        sim = [summary[key][m] for m in MODES]
        sd = [summary["sd"][key][m] for m in MODES]
        paper = [PAPER[key][m] for m in MODES]
        x = np.arange(3)
        ax.bar(x - 0.2, sim, 0.4, yerr=sd, capsize=3, label="simulation")
        ax.bar(x + 0.2, paper, 0.4, label="paper")
        ax.set_xticks(x, MODES)
        ax.set_title(label)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / "fig_metrics_by_mode.png", dpi=110)
    plt.close(fig)
    names.append("fig_metrics_by_mode.png")
    traced = next((r for r in results if r["traces"]), None)
    if traced:
        fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
        for tr in traced["traces"]:
            t = np.asarray(tr["t"])
            axes[0].plot(t, np.asarray(tr["d"]) * 1e3, color="#1f4e79")
            axes[1].plot(t, tr["f_an"], color="#c0392b")
            axes[1].plot(t, tr["f_at"], color="#27ae60")
            axes[2].plot(t, tr["k_ani"], color="#8e44ad")
            axes[0].axvspan(
                t[0],
                t[-1],
                alpha=0.08,
                color={"active": "g", "poor": "r", "slacking": "b"}[tr["mode"]],
            )
        axes[0].set_ylabel("deviation d (mm)")
        axes[1].set_ylabel("F_an (red), F_at (green) N")
        axes[2].set_ylabel("K_ani (N/m)")
        axes[2].set_xlabel("time (s); shaded: active (green), poor (red), slacking (blue)")
        fig.tight_layout()
        fig.savefig(out / "fig_traces.png", dpi=110)
        plt.close(fig)
        names.append("fig_traces.png")
        fig, ax = plt.subplots(figsize=(5, 5))
        for tr in traced["traces"]:
            ax.plot(tr["x"], tr["y"], lw=0.8, label=tr["mode"])
        a = np.linspace(0, 2 * np.pi, 200)
        ax.plot(0.12 * np.cos(a), 0.5 + 0.12 * np.sin(a), "k--", lw=1, label="target")
        ax.set_aspect("equal")
        ax.set(xlabel="x (m)", ylabel="y (m)", title=f"{traced['job'].subject}: hand path")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "fig_paths.png", dpi=110)
        plt.close(fig)
        names.append("fig_paths.png")
    return names


def run_study(out: Path, options: StudyOptions = FULL_STUDY) -> dict[str, Any]:
    from backend.sim.cohort import seed2

    quick, seed, workers, quiet = options

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subjects = list(QUICK_SUBJECTS) if quick else [p.id for p in seed2()]
    jobs = [Job(s, seed, traces=(k == 0)) for k, s in enumerate(subjects)]
    results = run_parallel(_run, jobs, workers=workers, desc="seed2", quiet=quiet)
    summary = analyse(results)
    summary.update(
        quick=quick, seed=seed, wall_time_s=time.perf_counter() - t0, targets=TARGETS, paper=PAPER
    )
    summary["targets_met"] = {k: summary[k] >= v for k, v in TARGETS.items()}
    write_csv(out / "laps.csv", [lap for r in results for lap in r["laps"]], LAP_COLUMNS)
    figures = _figures(results, summary, out)
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(_report(summary, figures))
    return summary


def _report(s: dict[str, Any], figures: list[str]) -> str:
    met = s["targets_met"]
    rows = []
    for key, label in (("mae_mm", "MAE (mm)"), ("anaf_n", "ANAF (N)"), ("ataf_n", "ATAF (N)")):
        for m in MODES:
            rows.append((label, m, f"{s[key][m]:.2f} ± {s['sd'][key][m]:.2f}", PAPER[key][m]))
    lines = [
        "# Seed 2 in simulation: motion-trend force field, circle tracking",
        "",
        f"{'Quick subset' if s['quick'] else 'Full study'}: {s['n_subjects']} subjects, six laps "
        f"each, seed {s['seed']}, {s['wall_time_s']:.0f} s wall. Metrics are mean norms (mm, N),",
        "the headline of controllers.md section 6; the paper's mean-squared forms are in",
        "summary.json under `mean_squared`.",
        "",
        md_table(["metric", "phase", "simulation (mean ± SD over subjects)", "paper"], rows),
        "",
        md_table(
            ["measure", "simulation", "target", "met", "paper"],
            [
                (
                    "ANAF active vs poor, reduction %",
                    s["anaf_active_vs_poor_reduction_pct"],
                    ">= 85",
                    met["anaf_active_vs_poor_reduction_pct"],
                    92.48,
                ),
                (
                    "ATAF active vs slacking, reduction %",
                    s["ataf_active_vs_slacking_reduction_pct"],
                    ">= 85",
                    met["ataf_active_vs_slacking_reduction_pct"],
                    "about 90",
                ),
                (
                    f"normal assistance to zero within 0.25 s ({s['fall_events']} events)",
                    s["fall_to_zero_within_0_25s_fraction"],
                    ">= 0.90",
                    met["fall_to_zero_within_0_25s_fraction"],
                    "within 0.2 s",
                ),
                (
                    f"median tangential fall time, s ({s['tangential_events']} events)",
                    s["tangential_fall_time_s"],
                    "none",
                    "-",
                    "-",
                ),
            ],
        ),
        "",
        "Tangential fall: controllers.md section 6 times it from a rising tangential force after",
        "a slacking lap; the six-lap protocol ends with the slacking laps, so the events here are",
        "every onset of F_htd >= F_htd_max while |F_at| >= 0.2 N. They come in the active laps,",
        "where the tangential field is already small, so they fall fast; in general the published",
        "filters (g over the 0.4 s n window, I_tcm over the 3 s m window) do not bound the fall",
        "near 0.2 s, and no target is set.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
