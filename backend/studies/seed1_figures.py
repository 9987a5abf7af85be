"""Seed 1's figures (PNG): the cohort's FA and torque over the trials, by rating, and the
ranked controller beside FASF-AAN."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from backend.controller.fasf_aan import FasfAanParams
from backend.studies.seed1_analysis import TASK_LABEL, TASKS, cohort_rows

#: impairment class (the reference rating) -> its colour in every study's figures
RATING_COLOUR = {0: "#b2182b", 1: "#ef8a62", 2: "#67a9cf", 3: "#2166ac"}


def figures(results: list[dict[str, Any]], out: Path) -> list[str]:
    import matplotlib.pyplot as plt

    names = []
    rows = [t for t in cohort_rows(results) if t["method"] == "fasf_aan"]
    for task in TASKS:
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        for rating, color in RATING_COLOUR.items():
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


def ranked_vs_fasf(results: list[dict[str, Any]], out: Path) -> tuple[str | None, list[Any]]:
    import matplotlib.pyplot as plt

    rows = cohort_rows(results)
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
