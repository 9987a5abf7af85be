"""The ``reachassist`` command line."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from backend.vocabulary.kinds import Task, values

T = TypeVar("T")

if TYPE_CHECKING:
    from sqlalchemy import Engine
    from sqlalchemy.orm import Session as OrmSession

    from backend.core.config import Settings
    from backend.devices.play import ProtocolResult
    from backend.models.audit_chain import Anchor, Verdict
    from backend.sim.patient import VirtualPatient
    from backend.sim.results import TrialRecord


def openapi_schema() -> dict[str, object]:
    """The API's OpenAPI document, built without a database or a running server."""
    from backend.core.config import Settings
    from backend.main import create_app

    return create_app(Settings(), migrate=False).openapi()


def _openapi(args: argparse.Namespace) -> int:
    text = json.dumps(openapi_schema(), indent=2, sort_keys=True) + "\n"
    if args.out:
        args.out.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from backend.core.config import get_settings
    from backend.core.db import upgrade_database
    from backend.core.logs import uvicorn_log_config
    from backend.main import create_app

    # what the service writes (the SQLite file, recordings, the key) is its user's alone
    os.umask(0o077)
    settings = get_settings()
    if args.demo and settings.environment == "production":
        # the demo's accounts have a published password: a production service never starts
        # with them, even on an empty database
        print("error: serve --demo is refused when ENVIRONMENT is production", file=sys.stderr)
        return 2
    if not args.no_migrate:
        upgrade_database(settings)
    if args.demo:
        _demo_data(settings, refuse_quietly=True)
    host = args.host or settings.host
    port = args.port or settings.port
    # X-Forwarded-For / -Proto are believed only from the proxies TRUSTED_PROXIES names; without
    # it the socket's peer is the client (uvicorn would otherwise trust them from 127.0.0.1)
    proxies = settings.trusted_proxy_list
    # migrated above (or deliberately not, with --no-migrate)
    uvicorn.run(
        create_app(settings, migrate=False),
        host=host,
        port=port,
        log_level=args.log_level,
        log_config=uvicorn_log_config(),
        access_log=settings.access_log,
        proxy_headers=bool(proxies),
        forwarded_allow_ips=proxies or None,
    )
    return 0


def _db_upgrade(args: argparse.Namespace) -> int:
    from backend.core.config import get_settings
    from backend.core.db import upgrade_database

    settings = get_settings()
    upgrade_database(settings, args.revision)
    print(f"database at {settings.sqlalchemy_url.split('@')[-1]} upgraded to {args.revision}")
    return 0


def _demo_data(settings: Settings, refuse_quietly: bool = False) -> int:
    """Demo therapist and the seed-1 cohort on an empty database (development only)."""
    from sqlalchemy.orm import Session

    from backend.core.db import make_engine
    from backend.services.demo import DemoRefusedError, seed_demo

    engine = make_engine(settings)
    try:
        with Session(engine) as db:
            demo = seed_demo(db, settings)
    except DemoRefusedError as exc:
        print(f"{'note' if refuse_quietly else 'error'}: {exc}", file=sys.stderr)
        return 0 if refuse_quietly else 2
    finally:
        engine.dispose()
    if demo is None:
        print("the database has users already: no demo data added")
    else:
        print(
            f"demo data: {demo.patients} virtual patients (seed-1 cohort) assigned to the demo "
            f"therapist\n  log in as {demo.email} with the password {demo.password}"
            f"\n  (the user administration: {demo.admin_email}, the same password)"
        )
    return 0


def _db_demo(args: argparse.Namespace) -> int:
    from backend.core.config import get_settings
    from backend.core.db import upgrade_database

    settings = get_settings()
    if settings.environment == "production":
        print("error: demo data is not created when ENVIRONMENT=production", file=sys.stderr)
        return 2
    upgrade_database(settings)
    return _demo_data(settings)


def _parse_param(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name, raw = text.split("=", 1)
    try:
        value: object = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return name.strip(), value


def _simulate(args: argparse.Namespace) -> int:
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


def _cohort_list(args: argparse.Namespace) -> int:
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


def _study(args: argparse.Namespace) -> int:
    from backend.studies import seed1, seed2

    module = {"seed1": seed1, "seed2": seed2}[args.which]
    out = Path(args.out)
    summary = module.run_study(
        out, quick=args.quick, seed=args.seed, workers=args.workers, quiet=args.quiet
    )
    print(f"{args.which}: report, figures, CSV and summary.json written to {out}")
    for name, ok in summary["targets_met"].items():
        value = summary.get(name)
        shown = f" = {value:.3f}" if isinstance(value, float) else " (see the report)"
        print(f"  {'met    ' if ok else 'NOT MET'}  {name}{shown}")
    return 0


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _study_population(args: argparse.Namespace) -> int:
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


def _password_from_stdin(what: str) -> str | None:
    """A password read from standard input (never from the command line), or None (with a
    message) when none was given."""
    password = sys.stdin.readline().rstrip("\n")
    if not password:
        print(f"error: give {what} on standard input", file=sys.stderr)
        return None
    return password


@contextlib.contextmanager
def _migrated_db() -> Iterator[OrmSession]:
    """A session on the settings' database, migrated to the head first."""
    from sqlalchemy.orm import Session

    from backend.core.config import get_settings
    from backend.core.db import make_engine, upgrade_database

    settings = get_settings()
    upgrade_database(settings)
    engine = make_engine(settings)
    try:
        with Session(engine) as db:
            yield db
    finally:
        engine.dispose()


def _audit_user_change(
    db: OrmSession, action: str, user_id: int, detail: dict[str, object]
) -> None:
    """A user change made on the server's command line, in the audit trail as the API's are
    (``create`` / ``update`` of the ``user``, the password never): no API user made it, so the
    row says so and names the operating-system account that ran the command."""
    import pwd

    from backend.core.audit import audit

    try:
        os_user = pwd.getpwuid(os.getuid()).pw_name
    except KeyError:  # an account without a name (a container's bare uid)
        os_user = f"uid {os.getuid()}"
    audit(
        db,
        user_id=None,
        action=action,
        resource_type="user",
        resource_id=str(user_id),
        detail={**detail, "via": "command line", "os_user": os_user},
    )


def _users_create(args: argparse.Namespace) -> int:
    from backend.services.users import create_user

    password = _password_from_stdin("the password")
    if password is None:
        return 2
    try:
        with _migrated_db() as db:
            user = create_user(db, args.email, password, args.role, args.name or "")
            _audit_user_change(db, "create", user.id, {"role": user.role})
            db.commit()
            print(f"created {user.role} {user.email} (id {user.id})")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _audit_verdict(anchors: list[Anchor], *, on_disk: bool = False) -> Verdict | None:
    """The chain's verdict (through ``anchors``), or None said in words (exit 2). ``on_disk``:
    every row it read is on the disk before it is given (a read's audit row may be committed
    a moment before it is flushed: backend.core.db.relax_commit)."""
    from sqlalchemy.orm import Session

    from backend.core.db import make_durable
    from backend.models.audit_chain import verify

    def walk(_settings: Settings, engine: Engine) -> Verdict:
        with Session(engine) as db:
            verdict = verify(db, anchors)
        if on_disk:
            make_durable(engine)
        return verdict

    return _on_the_database(walk, "cannot read the audit trail: ")


def _audit_verify(args: argparse.Namespace) -> int:
    """Recompute the audit trail's hash chain, through every ``--anchor``; exit 1 at the first
    broken link or anchor not reached."""
    from backend.models.audit_chain import Anchor

    try:
        anchors = [Anchor.parse(a) for a in args.anchor]
    except ValueError as exc:
        print(f"error: --anchor: {exc}", file=sys.stderr)
        return 2
    verdict = _audit_verdict(anchors)
    if verdict is None:
        return 2
    if verdict.broken is not None:
        b = verdict.broken
        print(f"audit trail BROKEN at row {b.row_id}: {b.problem}")
        if verdict.last_id is not None:
            print(f"rows up to id {verdict.last_id} verify (row_hash {verdict.last_hash})")
        return 1
    print(f"audit trail intact: {verdict.rows} rows")
    if anchors:
        print(f"it reaches the {len(anchors)} anchor(s) given")
    if verdict.last_id is not None:
        print(f"last row: id {verdict.last_id}, row_hash {verdict.last_hash}")
    return 0


def _audit_anchor(args: argparse.Namespace) -> int:
    """Verify the chain, then print its head (``ID:HASH``) on its own: keep it outside."""
    from backend.models.audit_chain import Anchor

    verdict = _audit_verdict([], on_disk=True)  # an anchor a power cut cannot take back
    if verdict is None:
        return 2
    if verdict.broken is not None:
        print(
            f"error: the audit trail is broken at row {verdict.broken.row_id} "
            f"({verdict.broken.problem}): no anchor for it; see 'reachassist audit verify'",
            file=sys.stderr,
        )
        return 1
    if verdict.last_id is None:
        print("error: the audit trail is empty: nothing to anchor yet", file=sys.stderr)
        return 1
    assert verdict.last_hash is not None  # a row's
    print(Anchor(verdict.last_id, verdict.last_hash))
    print(
        f"the audit trail's head after {verdict.rows} rows: keep this line outside the "
        "database (docs/operations.md, 'Audit anchors'); 'reachassist audit verify --anchor "
        "ID:HASH' checks the trail still reaches it",
        file=sys.stderr,
    )
    return 0


def _users_change(args: argparse.Namespace) -> int:
    """``users deactivate|reactivate|set-role|set-password``: each revokes the user's tokens."""
    from backend.services.users import (
        UnknownUserError,
        get_user_by_email,
        set_active,
        set_password,
        set_role,
    )

    password = ""
    if args.users_command == "set-password":
        given = _password_from_stdin("the new password")
        if given is None:
            return 2
        password = given
    try:
        with _migrated_db() as db:
            user = get_user_by_email(db, args.email)
            changed: dict[str, object]
            if args.users_command == "deactivate":
                revoked, done = set_active(db, user, False), "deactivated"
                changed = {"is_active": False}
            elif args.users_command == "reactivate":
                revoked, done = set_active(db, user, True), "reactivated"
                changed = {"is_active": True}
            elif args.users_command == "set-role":
                revoked, done = set_role(db, user, args.role), f"made {args.role}"
                changed = {"role": args.role}
            else:
                revoked, done = set_password(db, user, password), "given a new password"
                changed = {"password": "(reset)"}
            _audit_user_change(db, "update", user.id, {**changed, "tokens_revoked": revoked})
            db.commit()
            print(f"{user.email} {done}; {revoked} token(s) revoked")
    except (ValueError, UnknownUserError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _on_the_database(work: Callable[[Settings, Engine], T], what: str = "") -> T | None:
    """``work`` on DATABASE_URL's engine (disposed after); what went wrong said in words, with
    ``what`` before it: None."""
    from sqlalchemy.exc import SQLAlchemyError

    from backend.backup import BackupError
    from backend.core.config import get_settings
    from backend.core.db import make_engine

    settings = get_settings()
    engine = make_engine(settings)
    try:
        return work(settings, engine)
    except (BackupError, SQLAlchemyError) as exc:
        print(f"error: {what}{exc}", file=sys.stderr)
        return None
    finally:
        engine.dispose()


def _backup(args: argparse.Namespace) -> int:
    """A backup of the database and DATA_DIR into a new folder (docs/operations.md)."""
    from backend.backup import backup

    m = _on_the_database(lambda s, e: backup(s, e, Path(args.out), with_key=args.with_key))
    if m is None:
        return 1
    rows = sum(n for t, n in m.rows.items() if t != "alembic_version")
    print(
        f"backup written to {args.out}: the {m.database} database ({rows} rows), "
        f"{len(m.files) - 1} other files, manifest.json with their SHA-256"
        + ("" if m.with_key else "; the signing key not included (--with-key)")
    )
    if m.audit_anchor:
        print(f"audit anchor at the backup: {m.audit_anchor} (keep it outside, with its log)")
    return 0


def _restore(args: argparse.Namespace) -> int:
    """A backup brought back into an empty DATABASE_URL and DATA_DIR, then checked."""
    from backend.backup import restore

    done = _on_the_database(lambda s, e: restore(s, e, Path(args.folder)))
    if done is None:
        return 1
    rows = sum(n for t, n in done.rows.items() if t != "alembic_version")
    print(
        f"restored the backup of {done.manifest.created_at}: {rows} rows, as many as it holds; "
        f"{done.files} files into DATA_DIR; the audit trail verifies"
        + (" through the backup's anchor" if done.manifest.audit_anchor else "")
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="reachassist", description="ReachAssist rehabilitation session service"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    serve = sub.add_parser("serve", help="run the web service (applies migrations first)")
    serve.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="port (default 8000)")
    serve.add_argument("--no-migrate", action="store_true", help="do not apply migrations")
    serve.add_argument(
        "--demo",
        action="store_true",
        help="on an empty database, add a demo therapist and demo patients (not in production)",
    )
    serve.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )
    serve.set_defaults(func=_serve)

    db = sub.add_parser("db", help="database maintenance")
    db_sub = db.add_subparsers(dest="db_command", required=True)
    up = db_sub.add_parser("upgrade", help="apply migrations")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(func=_db_upgrade)
    demo = db_sub.add_parser(
        "demo", help="add a demo therapist and the seed-1 cohort to an empty database"
    )
    demo.set_defaults(func=_db_demo)

    sim = sub.add_parser("simulate", help="play a whole protocol on a simulated device")
    sim.add_argument("--task", required=True, choices=values(Task))
    sim.add_argument("--patient", required=True, help="cohort id: P01-P15, S01-S08, H00")
    sim.add_argument(
        "--controller",
        required=True,
        choices=["fasf_aan", "ranked", "motion_trend", "passive", "none"],
    )
    sim.add_argument(
        "--trials",
        type=int,
        default=None,
        help="trials, evaluation included (default 10); laps for circle_tracking (default 6)",
    )
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument(
        "--param",
        action="append",
        type=_parse_param,
        metavar="NAME=VALUE",
        help="controller or protocol parameter, e.g. tau0=3.0 (repeatable)",
    )
    sim.add_argument("--json", metavar="FILE", help="write the results as JSON")
    sim.add_argument("--rrd", metavar="FILE", help="write a Rerun recording")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.set_defaults(func=_simulate)

    users = sub.add_parser("users", help="user accounts")
    users_sub = users.add_subparsers(dest="users_command", required=True)
    uc = users_sub.add_parser("create", help="create a user; the password is read from stdin")
    uc.add_argument("email")
    uc.add_argument("--role", required=True, choices=["therapist", "admin"])
    uc.add_argument("--name", default=None, help="full name (default: the address)")
    uc.set_defaults(func=_users_create)
    for name, text in (
        ("deactivate", "deactivate a user (their tokens stop working at once)"),
        ("reactivate", "let a deactivated user log in again"),
        ("set-role", "change a user's role (their tokens are revoked)"),
        ("set-password", "set a user's password, read from stdin (their tokens are revoked)"),
    ):
        cmd = users_sub.add_parser(name, help=text)
        cmd.add_argument("email")
        if name == "set-role":
            cmd.add_argument("--role", required=True, choices=["therapist", "admin"])
        cmd.set_defaults(func=_users_change)

    bk = sub.add_parser(
        "backup",
        help="a consistent copy of the database and DATA_DIR into a new folder (while it runs)",
    )
    bk.add_argument("--out", required=True, help="a new (or empty) folder for the backup")
    bk.add_argument(
        "--with-key",
        action="store_true",
        help="include DATA_DIR's token signing key (keep such a backup as you keep the key)",
    )
    bk.set_defaults(func=_backup)
    rs = sub.add_parser(
        "restore", help="a backup into an empty DATABASE_URL and DATA_DIR, then checked"
    )
    rs.add_argument("folder", help="the backup's folder (with its manifest.json)")
    rs.set_defaults(func=_restore)

    au = sub.add_parser("audit", help="the audit trail")
    au_sub = au.add_subparsers(dest="audit_command", required=True)
    av = au_sub.add_parser(
        "verify", help="recompute the hash chain (DATABASE_URL); exit 1 at the first broken link"
    )
    av.add_argument(
        "--anchor",
        action="append",
        default=[],
        metavar="ID:HASH",
        help="a head 'audit anchor' printed earlier, kept outside the database: exit 1 unless "
        "the chain still passes through it (repeat for more)",
    )
    av.set_defaults(func=_audit_verify)
    an = au_sub.add_parser(
        "anchor",
        help="verify the chain and print its head (ID:HASH) to keep outside the database",
    )
    an.set_defaults(func=_audit_anchor)

    st = sub.add_parser("study", help="the papers' experiments and population studies, simulated")
    st_sub = st.add_subparsers(dest="which", required=True)
    for which in ("seed1", "seed2"):
        sp = st_sub.add_parser(which, help=f"reproduce {which}'s experiment in simulation")
        sp.add_argument("--out", required=True, help="folder for the report, figures and data")
        sp.add_argument("--quick", action="store_true", help="a representative subset (<= 60 s)")
        sp.add_argument("--seed", type=int, default=0)
        sp.add_argument(
            "--workers", type=_positive_int, default=None, help="processes (default: one a core)"
        )
        sp.add_argument("--quiet", action="store_true", help="no progress bar")
        sp.set_defaults(func=_study)
    pop = st_sub.add_parser(
        "population",
        help="N virtual post-stroke patients on the exoskeleton's tasks (resumable; local or Ray)",
    )
    pop.add_argument("--n", type=_positive_int, required=True, help="patients to draw")
    pop.add_argument("--tasks", default="pick_and_place,table_to_mouth", help="comma-separated")
    pop.add_argument("--controllers", default="fasf_aan,ranked", help="comma-separated")
    pop.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="NAME=V1,V2",
        help="a protocol parameter and its values (repeat for more: every combination runs)",
    )
    pop.add_argument(
        "--trials", type=_positive_int, default=None, help="trials a protocol (default 10)"
    )
    pop.add_argument("--seed", type=int, default=0, help="the population's and the noise's seed")
    pop.add_argument("--out", required=True, help="the study's folder (results stream there)")
    pop.add_argument("--engine", choices=["local", "ray"], default="local")
    pop.add_argument(
        "--address",
        default=None,
        help="Ray: a running cluster (auto, or HOST:PORT); none starts one",
    )
    pop.add_argument(
        "--workers", type=_positive_int, default=None, help="local: processes (default: one a core)"
    )
    pop.add_argument("--resume", action="store_true", help="continue the study in --out")
    pop.add_argument(
        "--save-every",
        type=float,
        default=15.0,
        metavar="SECONDS",
        help="write finished protocols to disk at least this often (0: each at once; default 15)",
    )
    pop.add_argument("--quiet", action="store_true", help="no progress bar")
    pop.set_defaults(func=_study_population)

    oa = sub.add_parser("openapi", help="print the API's OpenAPI schema (JSON)")
    oa.add_argument("--out", type=Path, help="write to FILE instead of standard output")
    oa.set_defaults(func=_openapi)

    coh = sub.add_parser("cohort", help="the virtual cohorts")
    coh_sub = coh.add_subparsers(dest="cohort_command", required=True)
    ls = coh_sub.add_parser("list", help="print the virtual patients")
    ls.add_argument("cohort", nargs="?", choices=["seed1", "seed1-cases", "seed2", "population"])
    ls.add_argument("--n", type=_positive_int, default=20, help="population: how many to draw")
    ls.add_argument("--seed", type=int, default=0, help="population: its seed")
    ls.set_defaults(func=_cohort_list)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
