"""The service's commands: ``serve``, ``openapi``, ``db upgrade``, ``db demo``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from backend.core.config import Settings


def openapi_schema() -> dict[str, object]:
    """The API's OpenAPI document, built without a database or a running server."""
    from backend.core.config import Settings
    from backend.main import create_app

    return create_app(Settings(), migrate=False).openapi()


def openapi(args: argparse.Namespace) -> int:
    text = json.dumps(openapi_schema(), indent=2, sort_keys=True) + "\n"
    if args.out:
        args.out.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


def serve(args: argparse.Namespace) -> int:
    import uvicorn

    from backend.core.config import get_settings
    from backend.core.db import upgrade_database
    from backend.core.logs import uvicorn_log_config
    from backend.core.memory import limit_arenas
    from backend.main import create_app

    # before the service's threads exist: fewer malloc arenas, less fragmentation (memory.py)
    limit_arenas()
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


def db_upgrade(args: argparse.Namespace) -> int:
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


def db_demo(args: argparse.Namespace) -> int:
    from backend.core.config import get_settings
    from backend.core.db import upgrade_database

    settings = get_settings()
    if settings.environment == "production":
        print("error: demo data is not created when ENVIRONMENT=production", file=sys.stderr)
        return 2
    upgrade_database(settings)
    return _demo_data(settings)
