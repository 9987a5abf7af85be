"""A population study's numbers: each protocol's figures from its trials, and the study's
summary (means with bootstrap confidence intervals, the controllers compared, the sweep's
effect) for its figures (:mod:`backend.studies.population_figures`) and its report."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.stats import bootstrap

from backend.studies.population_spec import TRIALS_DIR, point_label
from backend.studies.seed1_analysis import ALTERNATION_SWINGS, alternates

if TYPE_CHECKING:
    from backend.studies.population_spec import RunStats, StudySpec


#: the fewest assisted trials whose FA can swing ALTERNATION_SWINGS times; a protocol with fewer
#: cannot show the pattern and is not counted in the alternating fraction
MIN_ASSISTED_TO_ALTERNATE = ALTERNATION_SWINGS + 1


RESAMPLES = 2000


#: resamples (and jackknife samples) computed at a time: memory ~ batch x patients, not
#: resamples x patients (2,000 x 100,000 doubles would be 1.6 GB)
BOOTSTRAP_BATCH = 50


CONFIDENCE = 0.95


RATINGS = (0, 1, 2, 3)


#: the per-protocol measures compared, with their words and units
MEASURES: tuple[tuple[str, str], ...] = (
    ("mean_fa", "functional ability of the assisted trials (0-4)"),
    ("torque_pct", "assistance given (% of the maximum)"),
    ("torque_nm", "assistance given (N·m)"),
    ("completed_share", "assisted trials completed (share)"),
    ("mean_time_s", "completion time of the completed assisted trials (s)"),
)


_COLUMNS = (
    "protocol_id",
    "patient_index",
    "rating",
    "level",
    "task",
    "controller",
    "sweep_point",
    "index",
    "kind",
    "completed",
    "completion_time_s",
    "fa",
    "torque_pct",
    "mean_torque_nm",
    "protocol_status",
)


@dataclass(frozen=True)
class ProtocolFigures:
    """What one protocol shows."""

    patient_index: int
    rating: int
    level: float
    task: str
    controller: str
    sweep_point: str
    point: tuple[tuple[str, float], ...]
    status: str
    eval_fa: float
    mean_fa: float
    torque_pct: float
    torque_nm: float
    completed_share: float
    mean_time_s: float
    #: 1.0 / 0.0: the assisted trials alternate fail / complete or not; NaN: too few assisted
    #: trials to tell (fewer than MIN_ASSISTED_TO_ALTERNATE), so the patient is not counted
    alternates: float


def _finite(xs: Sequence[float | None]) -> np.ndarray:
    """The finite values (a measure is None or NaN where a trial has none)."""
    return np.asarray([x for x in xs if x is not None and math.isfinite(x)], dtype=float)


def _nanmean(xs: Sequence[float]) -> float:
    arr = _finite(xs)
    return float(arr.mean()) if arr.size else math.nan


def protocol_figures(out: Path, sweep: Sequence[str] = ()) -> list[ProtocolFigures]:
    """Each protocol's figures, from the trial rows on disk, one part file at a time (a
    protocol's rows are all in one part), so memory follows the protocols, not the trials."""
    import pyarrow.parquet as pq

    figures = []
    for part in sorted((out / TRIALS_DIR).glob("*.parquet")):
        table = pq.read_table(part, columns=[*_COLUMNS, *sweep]).to_pylist()
        by_protocol: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for row in table:
            by_protocol[row["protocol_id"]].append(row)
        figures += [figures_of(rows, sweep) for rows in by_protocol.values()]
    figures.sort(key=lambda f: (f.task, f.controller, f.sweep_point, f.patient_index))
    return figures


def figures_of(rows: list[dict[str, Any]], sweep: Sequence[str]) -> ProtocolFigures:
    """One protocol's figures from its trial rows."""
    rows.sort(key=lambda r: r["index"])
    first = rows[0]
    assisted = [r for r in rows if r["kind"] == "assisted"]
    evaluation = [r for r in rows if r["kind"] == "evaluation"]
    done = [r for r in assisted if r["completed"]]
    return ProtocolFigures(
        patient_index=int(first["patient_index"]),
        rating=int(first["rating"]),
        level=float(first["level"]),
        task=first["task"],
        controller=first["controller"],
        sweep_point=first["sweep_point"],
        point=tuple((name, float(first[name])) for name in sweep),
        status=first["protocol_status"],
        eval_fa=float(evaluation[0]["fa"]) if evaluation else math.nan,
        mean_fa=_nanmean([r["fa"] for r in assisted]),
        torque_pct=_nanmean([r["torque_pct"] for r in assisted]),
        torque_nm=_nanmean([r["mean_torque_nm"] for r in assisted]),
        completed_share=_nanmean([float(r["completed"]) for r in assisted]),
        mean_time_s=_nanmean([r["completion_time_s"] for r in done]),
        alternates=(
            float(alternates([r["fa"] for r in assisted]))
            if len(assisted) >= MIN_ASSISTED_TO_ALTERNATE
            else math.nan
        ),
    )


def mean_ci(values: Sequence[float], seed: int) -> tuple[float, float, float, int]:
    """(mean, low, high, n) of the finite values: a 95 % BCa bootstrap interval of the mean
    (percentile where BCa is undefined; the mean itself when every value is the same)."""
    x = _finite(values)
    if x.size == 0:
        return math.nan, math.nan, math.nan, 0
    m = float(x.mean())
    if x.size < 3 or np.ptp(x) == 0.0:
        return m, m, m, int(x.size)
    for method in ("BCa", "percentile"):
        res = bootstrap(
            (x,),
            np.mean,
            n_resamples=RESAMPLES,
            confidence_level=CONFIDENCE,
            method=method,
            batch=BOOTSTRAP_BATCH,
            rng=np.random.default_rng(seed),
        )
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(lo) and math.isfinite(hi):
            return m, lo, hi, int(x.size)
    return m, math.nan, math.nan, int(x.size)


def _dist(values: Sequence[float]) -> dict[str, float]:
    x = _finite(values)
    if not x.size:
        return {"n": 0}
    p10, p25, p50, p75, p90 = np.percentile(x, [10, 25, 50, 75, 90])
    return {
        "n": int(x.size),
        "mean": float(x.mean()),
        "p10": float(p10),
        "p25": float(p25),
        "median": float(p50),
        "p75": float(p75),
        "p90": float(p90),
    }


Condition = tuple[str, str, str]  # task, controller, sweep point


def _conditions(figs: list[ProtocolFigures]) -> dict[Condition, list[ProtocolFigures]]:
    out: dict[Condition, list[ProtocolFigures]] = defaultdict(list)
    for f in figs:
        out[(f.task, f.controller, f.sweep_point)].append(f)
    return out


def _ci_dict(values: Sequence[float], seed: int) -> dict[str, float]:
    m, lo, hi, n = mean_ci(values, seed)
    return {"mean": m, "ci_low": lo, "ci_high": hi, "n": n}


def summarize(spec: StudySpec, figs: list[ProtocolFigures], stats: RunStats) -> dict[str, Any]:
    conds = _conditions(figs)
    seed = spec.seed
    patients: dict[int, ProtocolFigures] = {f.patient_index: f for f in figs}
    ratings = {str(r): sum(1 for f in patients.values() if f.rating == r) for r in RATINGS}
    conditions = []
    for (task, controller, point), fs in conds.items():
        conditions.append(
            {
                "task": task,
                "controller": controller,
                "sweep_point": point,
                "protocols": len(fs),
                "evaluation_fa_by_rating": {
                    str(r): _dist([f.eval_fa for f in fs if f.rating == r]) for r in RATINGS
                },
                "fa_by_rating": {
                    str(r): _dist([f.mean_fa for f in fs if f.rating == r]) for r in RATINGS
                },
                "torque_pct_by_rating": {
                    str(r): _dist([f.torque_pct for f in fs if f.rating == r]) for r in RATINGS
                },
                **{name: _ci_dict([getattr(f, name) for f in fs], seed) for name, _ in MEASURES},
                "alternating_fraction": _ci_dict([f.alternates for f in fs], seed),
                "alternating_fraction_by_rating": {
                    str(r): _ci_dict([f.alternates for f in fs if f.rating == r], seed)
                    for r in RATINGS
                },
            }
        )
    return {
        "spec": spec.to_json(),
        "patients": len(patients),
        "patients_by_rating": ratings,
        "protocols": len(figs),
        "protocols_by_status": dict(Counter(f.status for f in figs)),
        "run": stats.to_json(),
        "conditions": conditions,
        "controller_comparison": _comparisons(spec, figs),
        "sweep_effect": _sweep_effect(spec, figs),
        "method": {
            "confidence": CONFIDENCE,
            "bootstrap": f"BCa, {RESAMPLES} resamples of the patients, seed {seed}",
            "pairing": "the controllers and sweep points of a patient and task share its seed",
        },
    }


def point_labels(spec: StudySpec) -> list[str]:
    """The sweep points' labels in the study's order (its first point is the figures' own)."""

    return [point_label(p) for p in spec.points()]


def _comparisons(spec: StudySpec, figs: list[ProtocolFigures]) -> list[dict[str, Any]]:
    """Every other controller against the first, paired by patient, per task and sweep point."""
    if len(spec.controllers) < 2:
        return []
    index = {(f.task, f.controller, f.sweep_point, f.patient_index): f for f in figs}
    ref = spec.controllers[0]
    out = []
    for task in spec.tasks:
        for point in point_labels(spec):
            for other in spec.controllers[1:]:
                for name, words in MEASURES:
                    diffs = []
                    for i in range(spec.n):
                        a = index.get((task, ref, point, i))
                        b = index.get((task, other, point, i))
                        if a is not None and b is not None:
                            diffs.append(getattr(b, name) - getattr(a, name))
                    out.append(
                        {
                            "task": task,
                            "sweep_point": point,
                            "reference": ref,
                            "controller": other,
                            "measure": name,
                            "words": words,
                            **_ci_dict(diffs, spec.seed),
                        }
                    )
    return out


def _sweep_effect(spec: StudySpec, figs: list[ProtocolFigures]) -> list[dict[str, Any]]:
    """Each swept parameter's values: each measure's mean over patients (a patient's figure at a
    value averaged over the other parameters' values first, so each patient counts once), and
    the paired difference from the parameter's first value (the same patients and seeds)."""
    out = []
    for axis in spec.sweep:
        for task in spec.tasks:
            for controller in spec.controllers:
                fs = [f for f in figs if f.task == task and f.controller == controller]
                per: dict[float, dict[str, dict[int, float]]] = {}
                for value in axis.values:
                    at = [f for f in fs if dict(f.point).get(axis.name) == value]
                    per[value] = {}
                    for name, _ in MEASURES:
                        by_patient: dict[int, list[float]] = defaultdict(list)
                        for f in at:
                            by_patient[f.patient_index].append(getattr(f, name))
                        per[value][name] = {i: _nanmean(v) for i, v in by_patient.items()}
                first = axis.values[0]
                for value in axis.values:
                    for name, words in MEASURES:
                        now, ref = per[value][name], per[first][name]
                        diffs = [now[i] - ref[i] for i in now if i in ref]
                        out.append(
                            {
                                "parameter": axis.name,
                                "value": value,
                                "task": task,
                                "controller": controller,
                                "measure": name,
                                "words": words,
                                **_ci_dict(list(now.values()), spec.seed),
                                "difference_from_first": (
                                    _ci_dict(diffs, spec.seed) if value != first else None
                                ),
                            }
                        )
    return out
