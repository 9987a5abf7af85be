"""Shared plumbing of the studies: parallel protocol runs with a progress bar, tables, figures."""

from __future__ import annotations

import csv
import json
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import matplotlib

from backend.studies.workers import study_pool

matplotlib.use("Agg")

J = TypeVar("J")
R = TypeVar("R")


class StudyOptions(NamedTuple):
    """How a study is run (``reachassist study seed1|seed2|response``'s options)."""

    #: a representative subset, for a check in a minute (each study says which)
    quick: bool = False
    #: the simulation's seed: a study is the same, figure for figure, for a seed
    seed: int = 0
    #: processes (None: one a core)
    workers: int | None = None
    #: no progress bar
    quiet: bool = False


#: the whole study, seed 0, one process a core, with its progress bar
FULL_STUDY = StudyOptions()


def run_parallel(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    *,
    workers: int | None = None,
    desc: str = "",
    quiet: bool = False,
) -> list[R]:
    """``fn`` over ``jobs`` in one process per core (results in job order), with a progress bar."""
    from tqdm import tqdm

    n = workers or max(1, os.cpu_count() or 1)
    results: list[R | None] = [None] * len(jobs)
    with tqdm(total=len(jobs), desc=desc, unit="run", file=sys.stderr, disable=quiet) as bar:
        if n == 1:
            for i, job in enumerate(jobs):
                results[i] = fn(job)
                bar.update(1)
        else:
            with study_pool(n) as pool:
                futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update(1)
    return [r for r in results if r is not None]


def write_csv(path: Path, rows: Iterable[dict[str, Any]], columns: Sequence[str]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, default=float) + "\n")


def md_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.2f}"
        return str(v)

    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(out)
