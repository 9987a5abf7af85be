"""A population study's figures (PNG): the controllers' outcomes by rating, the sweep's
effect; and the words the figures and the report name things with."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from backend.studies.population_stats import (
    MEASURES,
    MIN_ASSISTED_TO_ALTERNATE,
    RATINGS,
    ProtocolFigures,
    point_labels,
)

if TYPE_CHECKING:
    from backend.studies.population_spec import StudySpec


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
    first_point = point_labels(spec)[0]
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
