"""The studies' commands: ``study seed1|seed2|response|case-fit`` and ``study population``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    pass


def study(args: argparse.Namespace) -> int:
    from backend.studies import response_study, seed1, seed2
    from backend.studies.common import StudyOptions

    module = {"seed1": seed1, "seed2": seed2, "response": response_study}[args.which]
    out = Path(args.out)
    options = StudyOptions(args.quick, args.seed, args.workers, args.quiet)
    summary = module.run_study(out, options)
    print(f"{args.which}: report, figures, CSV and summary.json written to {out}")
    for name, ok in summary["targets_met"].items():
        value = summary.get(name)
        shown = f" = {value:.3f}" if isinstance(value, float) else " (see the report)"
        print(f"  {'met    ' if ok else 'NOT MET'}  {name}{shown}")
    return 0


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def study_population(args: argparse.Namespace) -> int:
    from backend.studies.population import run_study
    from backend.studies.population_spec import StudyError, StudySpec, SweepAxis

    try:
        spec = StudySpec(
            n=args.n,
            seed=args.seed,
            tasks=tuple(t.strip() for t in args.tasks.split(",") if t.strip()),
            controllers=tuple(c.strip() for c in args.controllers.split(",") if c.strip()),
            sweep=tuple(SweepAxis.parse(s) for s in args.sweep),
            trials=args.trials,
        )
        out = Path(args.out)
        stats = run_study(
            spec,
            out,
            engine=args.engine,
            address=args.address,
            workers=args.workers,
            resume=args.resume,
            quiet=args.quiet,
            save_every_s=args.save_every,
        )
    except StudyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.strerror or exc}: {exc.filename or args.out}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"\nstopped: the finished protocols are saved in {args.out}; the same command with "
            "--resume runs the rest",
            file=sys.stderr,
        )
        return 130
    print(
        f"population: {stats.ran} protocols run, {stats.skipped} already done, of {stats.total}; "
        f"report, figures, summary.json and the trials (Parquet) in {out}"
    )
    return 0
