"""The end of a population study: ``summary.json``, ``report.md`` and figures from the trial rows.

Per protocol (a patient on a task with a controller at a sweep point): the evaluation FA (the
unassisted first trial), the mean FA and mean assistance (% of the maximum) of the assisted
trials, the share of them completed, their mean completion time, and whether the series of
assisted trials alternates fail / complete (seed 1's severe pattern, the same rule as the seed-1
study: an FA change of more than 1.0 between consecutive trials, at least twice; a protocol with
fewer than 3 assisted trials cannot show it and is not counted).

Confidence intervals are 95 % bootstrap intervals (BCa, 2,000 resamples of the patients, seeded
by the study's seed). A controller is compared with another by the paired difference per patient
(the same patient, task, seed and sweep point), so the interval is that of the mean difference.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.stats import bootstrap

from backend.studies.common import md_table
from backend.studies.population_spec import TRIALS_DIR, point_label
from backend.studies.seed1_analysis import ALTERNATION_STEP, ALTERNATION_SWINGS, alternates

#: the fewest assisted trials whose FA can swing ALTERNATION_SWINGS times; a protocol with fewer
#: cannot show the pattern and is not counted in the alternating fraction
MIN_ASSISTED_TO_ALTERNATE = ALTERNATION_SWINGS + 1

if TYPE_CHECKING:
    from backend.studies.population_spec import RunStats, StudySpec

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
        figures += [_figures(rows, sweep) for rows in by_protocol.values()]
    figures.sort(key=lambda f: (f.task, f.controller, f.sweep_point, f.patient_index))
    return figures


def _figures(rows: list[dict[str, Any]], sweep: Sequence[str]) -> ProtocolFigures:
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


def _labels(spec: StudySpec) -> list[str]:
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
        for point in _labels(spec):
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


# -- figures --------------------------------------------------------------------------------------


def _boxes(
    ax: Any,
    figs: list[ProtocolFigures],
    controllers: Sequence[str],
    value: Callable[[ProtocolFigures], float],
) -> bool:
    """Box plots by rating, a box a controller; False when there was nothing to draw."""
    drawn = False
    width = 0.8 / max(1, len(controllers))
    for k, c in enumerate(controllers):
        data = [
            [
                v
                for f in figs
                if f.controller == c and f.rating == r and math.isfinite(v := value(f))
            ]
            for r in RATINGS
        ]
        pos = [r - 0.4 + width * (k + 0.5) for r in RATINGS]
        keep = [(p, d) for p, d in zip(pos, data, strict=True) if d]
        if not keep:
            continue
        drawn = True
        bp = ax.boxplot(
            [d for _, d in keep],
            positions=[p for p, _ in keep],
            widths=width * 0.9,
            patch_artist=True,
            manage_ticks=False,
        )
        for patch in bp["boxes"]:
            patch.set_facecolor(f"C{k}")
            patch.set_alpha(0.6)
        ax.plot([], [], color=f"C{k}", lw=6, alpha=0.6, label=controller_words(figs[0].task, c))
    ax.set_xticks(list(RATINGS))
    ax.set_xlabel("reference rating (0 = severe ... 3 = mild)")
    return drawn


def _say_empty(ax: Any, spec: StudySpec, why: str = "no assisted trials in this study") -> None:
    """An empty panel says why instead of showing blank axes."""
    if spec.trials == 1:
        why += "\n(--trials 1: each protocol is only its unassisted first trial)"
    ax.text(0.5, 0.5, why, transform=ax.transAxes, ha="center", va="center", color="0.3")


def _legend(ax: Any, loc: str, fontsize: int = 8) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc=loc, fontsize=fontsize)


def task_words(task: str) -> str:
    """A task as the report names it (its registry label)."""
    from backend.devices.registry import device_of_task

    return device_of_task(task).task(task).label


def controller_words(task: str, controller: str) -> str:
    """A controller's short name (its registry label before any explanation)."""
    from backend.devices.registry import device_of_task

    return device_of_task(task).controller(controller).label.split(" (")[0]


def param_words(task: str, name: str) -> str:
    """A swept parameter with its label and unit: ``Maximum assistance tau0 (N·m)``."""
    from backend.devices.registry import device_of_task

    info = device_of_task(task).params.infos(task)[name]
    unit = f" ({info.unit})" if info.unit else ""
    return f"{info.label} {name}{unit}" if name not in info.label else f"{info.label}{unit}"


def _save(fig: Any, out: Path, name: str) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def write_figures(
    spec: StudySpec, figs: list[ProtocolFigures], out: Path, summary: dict[str, Any]
) -> list[str]:
    """The figures; their intervals are the summary's own (no bootstrap is run twice)."""
    import matplotlib.pyplot as plt

    names = []
    conditions = {(c["task"], c["controller"], c["sweep_point"]): c for c in summary["conditions"]}
    first_point = _labels(spec)[0]
    at = [f for f in figs if f.sweep_point == first_point]
    where = f" ({first_point})" if first_point else ""
    tasks = list(spec.tasks)

    fig, axes = plt.subplots(2, len(tasks), figsize=(5.5 * len(tasks), 7.5), squeeze=False)
    for j, task in enumerate(tasks):
        ft = [f for f in at if f.task == task]
        _boxes(axes[0][j], ft, spec.controllers[:1], lambda f: f.eval_fa)
        axes[0][j].set_title(f"{task_words(task)}: unassisted first trial")
        if not _boxes(axes[1][j], ft, spec.controllers, lambda f: f.mean_fa):
            _say_empty(axes[1][j], spec)
        axes[1][j].set_title(f"{task_words(task)}: assisted trials{where}")
        for ax in (axes[0][j], axes[1][j]):
            ax.set_ylabel("functional ability (0-4)")
            ax.set_ylim(-0.1, 4.1)
            ax.grid(axis="y", alpha=0.3)
        _legend(axes[1][j], "upper left")
    names.append(_save(fig, out, "fa_by_rating.png"))

    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4), squeeze=False)
    for j, task in enumerate(tasks):
        ax = axes[0][j]
        if not _boxes(
            ax, [f for f in at if f.task == task], spec.controllers, lambda f: f.torque_pct
        ):
            _say_empty(ax, spec)
        ax.set_title(f"{task_words(task)}: assistance given{where}")
        ax.set_ylabel("mean assistance while helping (% of the maximum)")
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
        _legend(ax, "upper right")
    names.append(_save(fig, out, "assistance_by_rating.png"))

    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4), squeeze=False)
    for j, task in enumerate(tasks):
        ax = axes[0][j]
        width = 0.8 / max(1, len(spec.controllers))
        for k, c in enumerate(spec.controllers):
            xs, ms, errs = [], [], []
            by_rating = conditions[(task, c, first_point)]["alternating_fraction_by_rating"]
            for r in RATINGS:
                d = by_rating[str(r)]
                m, lo, hi = d["mean"], d["ci_low"], d["ci_high"]
                if d["n"]:
                    xs.append(r - 0.4 + width * (k + 0.5))
                    ms.append(100 * m)
                    errs.append([100 * (m - lo), 100 * (hi - m)])
            if xs:
                ax.bar(
                    xs,
                    ms,
                    width=width * 0.9,
                    color=f"C{k}",
                    alpha=0.7,
                    label=controller_words(task, c),
                    yerr=np.asarray(errs).T,
                    capsize=3,
                )
        ax.set_xticks(list(RATINGS))
        ax.set_xlabel("reference rating (0 = severe ... 3 = mild)")
        ax.set_ylabel("patients whose assisted trials alternate fail / complete (%)")
        ax.set_ylim(0, 100)
        ax.set_title(f"{task_words(task)}{where}")
        ax.grid(axis="y", alpha=0.3)
        if not ax.get_legend_handles_labels()[0]:
            _say_empty(
                ax, spec, f"no patient with {MIN_ASSISTED_TO_ALTERNATE} or more assisted trials"
            )
        _legend(ax, "upper right")
    names.append(_save(fig, out, "alternation.png"))

    if len(spec.controllers) > 1:
        comps = [c for c in summary["controller_comparison"] if c["sweep_point"] == first_point]
        fig, axes = plt.subplots(
            1,
            len(MEASURES),
            figsize=(4.2 * len(MEASURES), 1.2 + 0.5 * len(comps) / len(MEASURES) + 1.5),
            squeeze=False,
        )
        for j, (name, words) in enumerate(MEASURES):
            ax = axes[0][j]
            found = [cmp for cmp in comps if cmp["measure"] == name]
            ys = np.arange(len(found))
            for y, cmp in zip(ys, found, strict=True):
                ax.errorbar(
                    cmp["mean"],
                    y,
                    xerr=[[cmp["mean"] - cmp["ci_low"]], [cmp["ci_high"] - cmp["mean"]]],
                    fmt="o",
                    color="C0",
                    capsize=3,
                )
            ax.axvline(0.0, color="0.5", lw=1)
            ax.set_yticks(
                ys,
                [
                    f"{task_words(c['task'])}\n{controller_words(c['task'], c['controller'])} - "
                    f"{controller_words(c['task'], c['reference'])}"
                    for c in found
                ],
                fontsize=7,
            )
            ax.set_title(words, fontsize=9)
            ax.set_xlabel("mean paired difference, 95 % CI")
            ax.grid(axis="x", alpha=0.3)
        names.append(_save(fig, out, "controllers.png"))

    if spec.sweep:
        effect = summary["sweep_effect"]
        fig, axes = plt.subplots(
            len(spec.sweep),
            len(MEASURES),
            figsize=(4.2 * len(MEASURES), 3.4 * len(spec.sweep)),
            squeeze=False,
        )
        for i, axis in enumerate(spec.sweep):
            for j, (name, words) in enumerate(MEASURES):
                ax = axes[i][j]
                k = 0
                for task in spec.tasks:
                    for c in spec.controllers:
                        rows = [
                            e
                            for e in effect
                            if e["parameter"] == axis.name
                            and e["task"] == task
                            and e["controller"] == c
                            and e["measure"] == name
                        ]
                        vx = [e["value"] for e in rows]
                        vm = np.array([e["mean"] for e in rows])
                        vlo = np.array([e["ci_low"] for e in rows])
                        vhi = np.array([e["ci_high"] for e in rows])
                        ax.plot(
                            vx,
                            vm,
                            "o-",
                            color=f"C{k}",
                            label=f"{task_words(task)}, {controller_words(task, c)}",
                        )
                        ax.fill_between(vx, vlo, vhi, color=f"C{k}", alpha=0.15)
                        k += 1
                ax.set_xlabel(param_words(spec.tasks[0], axis.name))
                ax.set_title(words, fontsize=9)
                ax.grid(alpha=0.3)
                if j == 0:
                    ax.legend(fontsize=7)
        names.append(_save(fig, out, "sweep.png"))
    return names


# -- the report -----------------------------------------------------------------------------------


def _fmt_ci(d: dict[str, Any], scale: float = 1.0, digits: int = 2) -> str:
    if not d.get("n"):
        return "-"
    m, lo, hi = (scale * d[k] for k in ("mean", "ci_low", "ci_high"))
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _fmt_dist(d: dict[str, Any]) -> str:
    if not d.get("n"):
        return "-"
    return f"{d['median']:.2f} ({d['p25']:.2f}-{d['p75']:.2f}), n={d['n']}"


def _json_safe(value: Any) -> Any:
    """NaN and infinities as null (JSON has neither), recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_report(spec: StudySpec, out: Path, stats: RunStats) -> dict[str, Any]:
    """Read the rows, write ``summary.json``, the figures and ``report.md``; return the summary."""
    figs = protocol_figures(out, [a.name for a in spec.sweep])
    summary = summarize(spec, figs, stats)
    summary["figures"] = write_figures(spec, figs, out, summary)
    (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
    run = summary["run"]
    sweep = (
        ", ".join(f"{a.name} = {', '.join(f'{v:g}' for v in a.values)}" for a in spec.sweep)
        or "none"
    )
    lines = [
        "# Population study",
        "",
        f"{summary['patients']} virtual post-stroke patients (population seed {spec.seed}; "
        'docs/simulator.md, "Populations"), tasks '
        f"{', '.join(task_words(t) for t in spec.tasks)}, controllers "
        f"{', '.join(controller_words(spec.tasks[0], c) for c in spec.controllers)}, "
        f"sweep: {sweep}. "
        f"{summary['protocols']} protocols of {spec.trials or 10} trials (the first unassisted).",
        "",
        "Patients by reference rating: "
        + ", ".join(f"{r}: {summary['patients_by_rating'][str(r)]}" for r in RATINGS)
        + ".",
        "",
        f"This run: {run['ran']} protocols in {run['wall_s']:.0f} s on the {run['engine']} engine "
        f"({run['protocols_per_s']:.3f} protocols/s); {run['skipped']} were already done.",
        "",
        "How the protocols ended: "
        + ", ".join(f"{n} {status}" for status, n in sorted(summary["protocols_by_status"].items()))
        + " (a protective stop or a stop ends a protocol early; its trials count as they are).",
        "",
        "Figures are medians (interquartile range); intervals are 95 % bootstrap intervals of the "
        "mean over patients (BCa, 2,000 resamples).",
        "",
        "## Functional ability and assistance by rating",
        "",
    ]
    rows = []
    for c in summary["conditions"]:
        for r in RATINGS:
            if not c["evaluation_fa_by_rating"][str(r)].get("n"):
                continue  # no patient of this rating
            rows.append(
                (
                    task_words(c["task"]),
                    controller_words(c["task"], c["controller"]),
                    c["sweep_point"] or "-",
                    r,
                    _fmt_dist(c["evaluation_fa_by_rating"][str(r)]),
                    _fmt_dist(c["fa_by_rating"][str(r)]),
                    _fmt_dist(c["torque_pct_by_rating"][str(r)]),
                )
            )
    lines += [
        md_table(
            (
                "task",
                "controller",
                "sweep",
                "rating",
                "FA unassisted",
                "FA assisted",
                "assistance % of max",
            ),
            rows,
        ),
        "",
        "![functional ability by rating](fa_by_rating.png)",
        "",
        "![assistance by rating](assistance_by_rating.png)",
        "",
        "## Each condition",
        "",
        md_table(
            (
                "task",
                "controller",
                "sweep",
                "FA assisted",
                "assistance %",
                "completed %",
                "time s",
                "alternating %",
            ),
            [
                (
                    task_words(c["task"]),
                    controller_words(c["task"], c["controller"]),
                    c["sweep_point"] or "-",
                    _fmt_ci(c["mean_fa"]),
                    _fmt_ci(c["torque_pct"], digits=1),
                    _fmt_ci(c["completed_share"], 100.0, 1),
                    _fmt_ci(c["mean_time_s"], digits=1),
                    _fmt_ci(c["alternating_fraction"], 100.0, 1),
                )
                for c in summary["conditions"]
            ],
        ),
        "",
        "## Patients who alternate fail / complete",
        "",
        "Seed 1's severe patients alternated between a failed and a completed trial; here a "
        f"patient alternates when the FA of consecutive assisted trials changes by more than "
        f"{ALTERNATION_STEP:g} at least {ALTERNATION_SWINGS} times; a patient with fewer than "
        f"{MIN_ASSISTED_TO_ALTERNATE} assisted trials is not counted.",
        "",
        md_table(
            ("task", "controller", "sweep", *(f"rating {r} %" for r in RATINGS)),
            [
                (
                    task_words(c["task"]),
                    controller_words(c["task"], c["controller"]),
                    c["sweep_point"] or "-",
                    *(
                        _fmt_ci(c["alternating_fraction_by_rating"][str(r)], 100.0, 1)
                        for r in RATINGS
                    ),
                )
                for c in summary["conditions"]
            ],
        ),
        "",
        "![alternation](alternation.png)",
        "",
    ]
    if summary["controller_comparison"]:
        lines += [
            "## Controller against controller",
            "",
            "The mean difference per patient (the second controller minus the first, the same "
            "patient, task, seed and sweep point) with its 95 % interval; an interval that holds "
            "0 shows no difference at this population's size.",
            "",
            md_table(
                ("task", "sweep", "difference", "measure", "mean [95 % CI]", "n"),
                [
                    (
                        task_words(c["task"]),
                        c["sweep_point"] or "-",
                        f"{controller_words(c['task'], c['controller'])} - "
                        f"{controller_words(c['task'], c['reference'])}",
                        c["words"],
                        _fmt_ci(c),
                        c["n"],
                    )
                    for c in summary["controller_comparison"]
                ],
            ),
            "",
            "![controllers](controllers.png)",
            "",
        ]
    if summary["sweep_effect"]:
        lines += [
            "## The sweep's effect",
            "",
            md_table(
                ("parameter", "value", "task", "controller", "measure", "mean [95 % CI]"),
                [
                    (
                        e["parameter"],
                        f"{e['value']:g}",
                        e["task"],
                        e["controller"],
                        e["words"],
                        _fmt_ci(e),
                    )
                    for e in summary["sweep_effect"]
                ],
            ),
            "",
            "![sweep](sweep.png)",
            "",
        ]
    lines += [
        "## Data",
        "",
        "`trials/` (Parquet, one row per trial, the API's field names and units), "
        "`patients.parquet` (every patient's parameters), `study.json` (what was asked).",
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
    return summary
