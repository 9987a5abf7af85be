"""The FastAPI application factory."""

from __future__ import annotations

import gc
import logging
import os
import socket
import sys
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as SQLAlchemyTimeoutError
from sqlalchemy.orm import sessionmaker

from backend import __version__, native
from backend.api import API_PREFIX
from backend.api.deps import RequestSessions
from backend.api.hardening import ERROR_RESPONSES
from backend.api.metrics import ServiceMetrics
from backend.api.routes import (
    assessments,
    auth,
    devices,
    health,
    live,
    metrics,
    patients,
    protocols,
    reports,
    sessions,
    trials,
    users,
)
from backend.api.routing import OneHopRoute, mount_flat
from backend.core.config import Settings, get_settings
from backend.core.db import WRITER_POOL, make_engine, upgrade_database, wal_sync

log = logging.getLogger(__name__)

#: the GIL's switch interval in the service's process and its device workers (Python's: 5 ms)
SWITCH_INTERVAL_S = 0.001


def create_app(settings: Settings | None = None, *, migrate: bool = True) -> FastAPI:
    """Build the ReachAssist API (``settings`` default: from the environment / ``.env``).

    On start-up the database is migrated (unless ``migrate`` is False), the session manager is
    built and sessions left running by a crash are marked interrupted; on shutdown every running
    session is stopped and its data stored.
    """
    from backend.api.routes.auth import LoginLimiter, LoginLimits
    from backend.api.routes.live import STREAM_LIMITS, LiveStreams
    from backend.core.secret import resolve_secret_key
    from backend.core.security import warm_dummy_hash
    from backend.reports.preload import preload
    from backend.runtime.live import LiveSettings, LiveViews
    from backend.runtime.manager import SessionManager
    from backend.runtime.process_run import warm_workers
    from backend.runtime.relay import CommandRelay
    from backend.runtime.spool import spool_dir
    from backend.runtime.units import UnitLocks

    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # the one signing key, for the API and the live socket alike (never logged)
        app.state.secret_key = resolve_secret_key(settings)
        warm_dummy_hash()
        if migrate:
            upgrade_database(settings)
        loop = native.status()
        # the Python loop is correct but slower: real-time sessions miss more pacing windows
        # (uvicorn's logger: the one `reachassist serve` prints)
        logging.getLogger("uvicorn.error").log(
            logging.INFO if loop.active else logging.WARNING, loop.describe()
        )
        engine = make_engine(settings)
        factory = sessionmaker(engine, expire_on_commit=False)
        # the reads' audit rows, committed without waiting for the disk, flushed within 0.5 s
        disk_sync = wal_sync(engine)
        if disk_sync is not None:
            disk_sync.start()
        # the session runtime's own engine: its writers never wait for a request's connection
        runtime_engine = make_engine(settings, WRITER_POOL)
        runtime_factory = sessionmaker(runtime_engine, expire_on_commit=False)
        views = LiveViews(LiveSettings(data_dir=settings.data_dir, enabled=settings.live_view))
        # the device units, shared with other instances through PostgreSQL advisory locks
        locks = UnitLocks(settings.sim_device_units, runtime_engine)
        manager = SessionManager(
            runtime_factory,
            views=views,
            runtime=settings.session_runtime,
            spool_dir=spool_dir(settings.data_dir),
            locks=locks,
            worker_hold_s=settings.worker_hold_s,
        )
        manager.recover()
        if locks.shared:  # other instances may share the database: relay their commands
            instance = f"{socket.gethostname()}:{os.getpid()}:{settings.port}"
            manager.share(CommandRelay(runtime_engine, instance, manager.take_relayed))
        if settings.session_runtime == "process":  # the fork server loads the loop meanwhile
            threading.Thread(target=warm_workers, name="warm-device-workers", daemon=True).start()
        app.state.engine = engine
        app.state.sessionmaker = factory
        app.state.sessions = manager
        app.state.live_streams = LiveStreams(
            "viewers", STREAM_LIMITS.recordings, STREAM_LIMITS.recordings_per_user
        )
        app.state.status_sockets = LiveStreams(
            "live status connections", STREAM_LIMITS.sockets, STREAM_LIMITS.sockets_per_user
        )
        app.state.login_limiter = LoginLimiter(LoginLimits.of(settings))
        # the ~290 000 objects of start-up (modules, the app, the ORM's metadata) are never
        # scanned by the garbage collector again: a full collection of them took 150-290 ms
        # here, and the API and its heartbeats to the device workers stood still meanwhile
        preload()  # the exports' libraries: loaded on a first export, they stalled the service
        gc.collect()
        gc.freeze()
        # no loop in this process: hand the GIL on every 1 ms instead of 5, so a request (an
        # e-stop among them) waiting to run again after each database call waits behind the
        # session writers 5x less (bench/README.md: e-stop p99 31 -> 17 ms, 8 sessions running).
        # The thread runtime keeps Python's 5 ms: more switching costs its loops windows.
        if settings.session_runtime == "process":
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:
            yield
        finally:
            manager.shutdown()
            runtime_engine.dispose()
            engine.dispose()
            if disk_sync is not None:
                disk_sync.stop()

    app = FastAPI(
        title="ReachAssist",
        version=__version__,
        description="Assist-as-needed robotic arm rehabilitation: sessions, trials, scores.",
        lifespan=lifespan,
        openapi_url=f"{API_PREFIX}/openapi.json",
        # the API reference is the dashboard build's own Swagger UI (_serve_api_docs): FastAPI's
        # pages load their scripts and fonts from a CDN
        docs_url=None,
        redoc_url=None,
        # FastAPI's own OpenTelemetry (spans, metrics, logs of validation errors with their
        # messages) off, whatever the environment says: nothing about a request leaves the
        # service but through its own routes (its metrics are GET /metrics)
        telemetry={"tracing": False, "metrics": False, "logs": False, "auto_configure": False},
    )
    app.router.route_class = OneHopRoute  # the dashboard's and the viewer's routes too
    app.state.settings = settings
    # innermost of the middlewares: a request's ORM session is closed once its answer is out
    app.add_middleware(RequestSessions)
    app.state.metrics = ServiceMetrics(app)
    app.state.metrics.install(app, API_PREFIX)
    for routes in (
        health,
        auth,
        users,
        patients,
        assessments,
        sessions,
        live,
        trials,
        devices,
        protocols,
        reports,
        metrics,
    ):
        mount_flat(app, routes.router, prefix=API_PREFIX, responses=ERROR_RESPONSES)

    from backend.api import hardening
    from backend.services.errors import ConflictError, ForbiddenError, NotFoundError, Refusal

    def _audit_refusal(request: Request, refusal: Refusal) -> None:
        from backend.api.denied import audit_denied

        audit_denied(
            request,
            user_id=refusal.user_id,
            action="read" if request.method in ("GET", "HEAD") else "write",
            resource_type=refusal.resource_type,
            resource_id=refusal.resource_id,
            detail=refusal.detail,
        )

    @app.exception_handler(NotFoundError)
    async def _not_found(request: Request, exc: NotFoundError) -> JSONResponse:
        if exc.refusal is not None:  # an access check refused the record: audit it
            await run_in_threadpool(_audit_refusal, request, exc.refusal)
        return JSONResponse(status_code=404, content={"detail": str(exc.args[0])})

    @app.exception_handler(ConflictError)
    async def _conflict(_request: Request, exc: ConflictError) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    @app.exception_handler(ForbiddenError)
    async def _forbidden(_request: Request, exc: ForbiddenError) -> JSONResponse:
        return JSONResponse(status_code=403, content={"detail": str(exc)})

    def _try_again(detail: str) -> JSONResponse:
        """503 with Retry-After: nothing was done, the client may ask again in a moment."""
        return JSONResponse(
            status_code=503, content={"detail": detail}, headers={"Retry-After": "1"}
        )

    @app.exception_handler(SQLAlchemyTimeoutError)
    async def _busy(_request: Request, _exc: SQLAlchemyTimeoutError) -> JSONResponse:
        return _try_again("the service is busy: try again in a moment")

    @app.exception_handler(OperationalError)
    async def _database_unavailable(request: Request, exc: OperationalError) -> JSONResponse:
        # the database waited too long for a lock (SQLite's busy timeout, PostgreSQL's lock or
        # statement timeout) or went away: nothing was written; the client may ask again
        log.warning(
            "database error on %s %s: %s",
            request.method,
            request.url.path,
            # the first line only (an empty message has none)
            str(exc.orig).partition("\n")[0][:200] if exc.orig is not None else type(exc).__name__,
        )
        return _try_again("the database is busy or not answering: try again in a moment")

    hardening.install(
        app, API_PREFIX, settings.max_body_bytes, hsts=settings.environment == "production"
    )

    from backend.api import viewer

    viewer.install(app)  # ahead of the dashboard's catch-all page route
    _serve_api_docs(app, settings.frontend_dist)
    _serve_dashboard(app, settings.frontend_dist)
    return app


#: the dashboard page's security headers: its own scripts only, connections to this origin
#: only, no frame but the Rerun viewer's (this service's, ``backend.api.viewer.FRAME_CSP``), and
#: no page of another origin may frame it
PAGE_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; script-src 'self'; "
        "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
        "connect-src 'self'; worker-src 'self' blob:; frame-src 'self'; object-src 'none'; "
        "base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}


_API_DOCS_PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>ReachAssist API reference</title>
<link rel="icon" href="/api-docs/favicon-32x32.png">
<link rel="stylesheet" href="/api-docs/swagger-ui.css">
</head>
<body>
<div id="swagger-ui"></div>
<script src="/api-docs/swagger-ui-bundle.js"></script>
<script src="/api-docs/init.js"></script>
</body>
</html>
"""


def _serve_api_docs(app: FastAPI, dist: Path) -> None:
    """``/docs``: the API reference (Swagger UI on ``/api/v1/openapi.json``), its files from the
    dashboard's build (``frontend/dist/api-docs``, from the swagger-ui-dist package): nothing
    from another origin, under the dashboard page's Content-Security-Policy."""
    from fastapi.responses import HTMLResponse

    built = (dist / "api-docs" / "swagger-ui-bundle.js").is_file

    @app.get("/docs", include_in_schema=False, response_model=None, name="api_docs")
    async def api_docs() -> HTMLResponse:
        if not built():
            return HTMLResponse(
                "<!doctype html><title>ReachAssist API reference</title><p>The API reference "
                "comes with the dashboard's build: run <code>make run</code> (it builds "
                "<code>frontend/</code>). The schema itself is at "
                f'<a href="{API_PREFIX}/openapi.json">{API_PREFIX}/openapi.json</a>.</p>',
                status_code=503,
                headers=PAGE_HEADERS,
            )
        return HTMLResponse(_API_DOCS_PAGE, headers={"Cache-Control": "no-cache", **PAGE_HEADERS})


def _serve_dashboard(app: FastAPI, dist: Path) -> None:
    """The built dashboard (frontend/dist) at ``/``: files as they are, index.html for the
    app's own paths (client-side routes), JSON 404 under the API prefix."""
    from fastapi.responses import FileResponse, HTMLResponse, Response

    root = dist.resolve()
    index = root / "index.html"

    from starlette.exceptions import HTTPException as StarletteHTTPException

    from backend.api.hardening import allowed_methods

    @app.get("/{path:path}", include_in_schema=False, response_model=None, name="dashboard")
    def dashboard(request: Request, path: str) -> Response:
        if path == "api" or path.startswith("api/"):
            if allowed_methods(app, request.scope):  # the path exists, for other methods
                raise StarletteHTTPException(405)
            return JSONResponse(status_code=404, content={"detail": f"no route /{path[:120]}"})
        if "\x00" in path or len(path) > 1024:
            return JSONResponse(status_code=404, content={"detail": "no such page"})
        if not index.is_file():
            return HTMLResponse(
                "<!doctype html><title>ReachAssist</title><p>The dashboard is not built: "
                "run <code>make run</code> (it builds <code>frontend/</code>). The API is at "
                '<a href="/docs">/docs</a>.</p>',
                status_code=503,
            )
        target = (root / path).resolve()
        if path and target.is_file() and target.is_relative_to(root):
            cache = (
                "public, max-age=31536000, immutable" if path.startswith("assets/") else "no-cache"
            )
            return FileResponse(
                target, headers={"Cache-Control": cache, "X-Content-Type-Options": "nosniff"}
            )
        if path.startswith("assets/"):  # a build file that is not there is not a page
            return JSONResponse(status_code=404, content={"detail": "no such file"})
        return FileResponse(index, headers={"Cache-Control": "no-cache", **PAGE_HEADERS})
