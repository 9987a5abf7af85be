"""Seed 1's numbers: the paper's figures and targets, and what the simulation's trials give
beside them (the FA-torque inverse relation, the alternation, the controller's figures, Table
8), for the study (:mod:`backend.studies.seed1`), its figures and its report."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from backend.controller.fasf_aan import FasfAanParams
from backend.sim.results import ExoTrialResult
from backend.vocabulary.declare import measures_of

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


def cohort_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The trials of the cohort P01-P15 (not the case studies' nor the extension's)."""
    return [t for r in results for t in r["trials"] if t.get("group", "cohort") == "cohort"]
