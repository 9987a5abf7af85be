"""Seed 1's report (``report.md``): the paper's numbers beside the simulation's, in words, and
why they differ where they do."""

from __future__ import annotations

from typing import Any

from backend.studies.common import md_table
from backend.studies.seed1_analysis import PAPER_FA_BY_RATING, TARGETS, TASK_LABEL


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


def report_md(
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
    lines += [
        "The cohort's response to constant assistance (each patient's FA and time to complete at",
        "0 to 3.5 N·m held) is a study of its own: `reachassist study response --out DIR`.",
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
