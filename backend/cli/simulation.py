"""The simulator's commands: ``simulate`` (one protocol, its trials printed) and ``cohort list``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from backend.devices.play import ProtocolResult
    from backend.sim.patient import VirtualPatient
    from backend.sim.results import TrialRecord


def parse_param(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name, raw = text.split("=", 1)
    try:
        value: object = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return name.strip(), value


def simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from backend.devices.play import run_protocol
    from backend.devices.registry import device_of_task
    from backend.sim.cohort import by_id
    from backend.sim.loop import LoopHooks
    from backend.vocabulary.declare import ProtocolError

    params = dict(args.param or [])
    try:
        patient = by_id(args.patient)
    except KeyError as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    spec = device_of_task(args.task)
    total = args.trials or spec.task(args.task).default_trials
    unit = spec.result_noun
    with tqdm(
        total=total,
        unit=unit,
        desc=f"{args.task} {patient.id} {args.controller}",
        file=sys.stderr,
        disable=args.quiet,
    ) as bar:
        hooks = LoopHooks(on_progress=lambda done, _n: bar.update(done - bar.n))
        try:
            result = run_protocol(
                args.task,
                patient,
                args.controller,
                trials=args.trials,
                seed=args.seed,
                hooks=hooks,
                **params,
            )
        except ProtocolError as exc:
            bar.close()
            print(f"error: {exc}", file=sys.stderr)
            return 2
    _print_result(result)
    if args.json:
        Path(args.json).write_text(json.dumps(result.to_dict(), indent=2, default=float))
        print(f"results written to {args.json}")
    if args.rrd:
        from backend.devices.registry import device
        from backend.viz.recording import TrialTrace

        traces = [
            TrialTrace(t.index, getattr(t.result, "fa", None), t.signals, _trace_events(t))
            for t in result.trials
        ]
        rid = f"{args.task}-{patient.id}-{args.controller}-{args.seed}"
        spec = device(result.device)
        if spec.view is None:
            print(f"error: the {spec.label.lower()} has no recording", file=sys.stderr)
            return 2
        spec.view(args.task, patient.id, result.params).write(args.rrd, rid, traces)
        print(f"Rerun recording written to {args.rrd}")
    return 0 if result.status == "completed" else 1


def _trace_events(t: TrialRecord) -> list[dict[str, object]]:
    """A trial's automaton events for the recording; a lap's start with the subject's mode."""
    from dataclasses import asdict

    if t.events:
        return [asdict(e) for e in t.events]
    mode = getattr(t.result, "subject_mode", None)
    return [{"t": t.t_start, "lap": t.index, "mode": mode}] if mode else []


def _fmt(v: object, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _print_result(r: ProtocolResult) -> None:
    from backend.vocabulary.declare import measures_of

    print(
        f"{r.task} | patient {r.patient_id} | controller {r.controller} | seed {r.seed} | "
        f"status {r.status}" + (f" ({r.stop_reason})" if r.stop_reason else "")
    )
    if r.trials:
        cols = [m for m in measures_of(type(r.trials[0].result)) if m.info.level == "clinical"]
        widths = [max(len(m.name), 7) for m in cols]
        print(" ".join(f"{m.name:>{w}}" for m, w in zip(cols, widths, strict=True)))
        for t in r.trials:
            cells = []
            for m, w in zip(cols, widths, strict=True):
                v = getattr(t.result, m.name)
                text = ("yes" if v else "no") if m.info.fmt == "b" else _fmt(v, m.info.fmt)
                cells.append(f"{text:>{w}}")
            print(" ".join(cells))
    print(
        f"simulated {r.sim_time_s:.1f} s in {r.wall_time_s:.1f} s wall "
        f"({r.sim_time_s / max(r.wall_time_s, 1e-9):.0f}x real time)"
    )


def cohort_list(args: argparse.Namespace) -> int:
    from backend.sim.cohort import case_patients, seed1, seed2
    from backend.sim.population import population

    def drawn() -> list[VirtualPatient]:
        return [m.patient for m in population(args.n, args.seed)]

    groups = {"seed1": seed1, "seed1-cases": case_patients, "seed2": seed2, "population": drawn}
    chosen = [args.cohort] if args.cohort else [g for g in groups if g != "population"]
    for name in chosen:
        patients = groups[name]()
        print(f"{name}: {len(patients)} virtual patients")
        print(
            f"  {'id':<14} {'age':>3} {'sex':<3} {'kg':>5} {'m':>5} {'rating':>6}  "
            f"{'strength Nm':>11} {'active ROM':>10} {'move s':>6}  note"
        )
        for p in patients:
            rating = "-" if p.clinical_rating is None else str(p.clinical_rating)
            print(
                f"  {p.id:<14} {p.age:>3} {p.sex:<3} {p.weight_kg:5.0f} {p.height_m:5.2f} "
                f"{rating:>6}  {p.strength_nm:11.2f} {p.active_rom:10.2f} "
                f"{p.movement_time_s:6.1f}  {p.rating_note or p.description}"
            )
    return 0
