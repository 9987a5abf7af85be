"""The ``reachassist`` command line: its parser here, its commands by what they work on
(``serving``, ``simulation``, ``study``, ``records``)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from backend.cli import records, serving, simulation, study
from backend.cli.serving import openapi_schema
from backend.cli.simulation import parse_param
from backend.cli.study import positive_int
from backend.vocabulary.kinds import Task, values

__all__ = ["build_parser", "main", "openapi_schema"]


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
    serve.set_defaults(func=serving.serve)

    db = sub.add_parser("db", help="database maintenance")
    db_sub = db.add_subparsers(dest="db_command", required=True)
    up = db_sub.add_parser("upgrade", help="apply migrations")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(func=serving.db_upgrade)
    demo = db_sub.add_parser(
        "demo", help="add a demo therapist and the seed-1 cohort to an empty database"
    )
    demo.set_defaults(func=serving.db_demo)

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
        type=parse_param,
        metavar="NAME=VALUE",
        help="controller or protocol parameter, e.g. tau0=3.0 (repeatable)",
    )
    sim.add_argument("--json", metavar="FILE", help="write the results as JSON")
    sim.add_argument("--rrd", metavar="FILE", help="write a Rerun recording")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.set_defaults(func=simulation.simulate)

    users = sub.add_parser("users", help="user accounts")
    users_sub = users.add_subparsers(dest="users_command", required=True)
    uc = users_sub.add_parser("create", help="create a user; the password is read from stdin")
    uc.add_argument("email")
    uc.add_argument("--role", required=True, choices=["therapist", "admin"])
    uc.add_argument("--name", default=None, help="full name (default: the address)")
    uc.set_defaults(func=records.users_create)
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
        cmd.set_defaults(func=records.users_change)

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
    bk.set_defaults(func=records.backup)
    rs = sub.add_parser(
        "restore", help="a backup into an empty DATABASE_URL and DATA_DIR, then checked"
    )
    rs.add_argument("folder", help="the backup's folder (with its manifest.json)")
    rs.set_defaults(func=records.restore)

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
    av.set_defaults(func=records.audit_verify)
    an = au_sub.add_parser(
        "anchor",
        help="verify the chain and print its head (ID:HASH) to keep outside the database",
    )
    an.set_defaults(func=records.audit_anchor)

    st = sub.add_parser("study", help="the papers' experiments and population studies, simulated")
    st_sub = st.add_subparsers(dest="which", required=True)
    for which, what in (
        ("seed1", "reproduce seed1's experiment in simulation"),
        ("seed2", "reproduce seed2's experiment in simulation"),
        ("response", "each seed-1 patient's FA and time at constant assistance, 0-3.5 N·m"),
    ):
        sp = st_sub.add_parser(which, help=what)
        sp.add_argument("--out", required=True, help="folder for the report, figures and data")
        sp.add_argument("--quick", action="store_true", help="a representative subset (<= 60 s)")
        sp.add_argument("--seed", type=int, default=0)
        sp.add_argument(
            "--workers", type=positive_int, default=None, help="processes (default: one a core)"
        )
        sp.add_argument("--quiet", action="store_true", help="no progress bar")
        sp.set_defaults(func=study.study)
    pop = st_sub.add_parser(
        "population",
        help="N virtual post-stroke patients on the exoskeleton's tasks (resumable; local or Ray)",
    )
    pop.add_argument("--n", type=positive_int, required=True, help="patients to draw")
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
        "--trials", type=positive_int, default=None, help="trials a protocol (default 10)"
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
        "--workers", type=positive_int, default=None, help="local: processes (default: one a core)"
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
    pop.set_defaults(func=study.study_population)

    oa = sub.add_parser("openapi", help="print the API's OpenAPI schema (JSON)")
    oa.add_argument("--out", type=Path, help="write to FILE instead of standard output")
    oa.set_defaults(func=serving.openapi)

    coh = sub.add_parser("cohort", help="the virtual cohorts")
    coh_sub = coh.add_subparsers(dest="cohort_command", required=True)
    ls = coh_sub.add_parser("list", help="print the virtual patients")
    ls.add_argument("cohort", nargs="?", choices=["seed1", "seed1-cases", "seed2", "population"])
    ls.add_argument("--n", type=positive_int, default=20, help="population: how many to draw")
    ls.add_argument("--seed", type=int, default=0, help="population: its seed")
    ls.set_defaults(func=simulation.cohort_list)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))
