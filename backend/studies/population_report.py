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
from pathlib import Path
from typing import TYPE_CHECKING, Any

from backend.studies.common import md_table
from backend.studies.population_figures import controller_words, task_words, write_figures
from backend.studies.population_stats import (
    MIN_ASSISTED_TO_ALTERNATE,
    RATINGS,
    protocol_figures,
    summarize,
)
from backend.studies.seed1_analysis import ALTERNATION_STEP, ALTERNATION_SWINGS

if TYPE_CHECKING:
    from backend.studies.population_spec import RunStats, StudySpec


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
