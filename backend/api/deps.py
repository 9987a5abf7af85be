"""Dependencies of the routes: the database session and the authenticated user."""

from __future__ import annotations

import functools
import hashlib
import ipaddress
import re
from dataclasses import dataclass
from typing import Annotated, Any

import anyio
import anyio.to_thread
from fastapi import Depends, HTTPException, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection
from starlette.responses import Response
from starlette.types import ASGIApp, Receive, Scope, Send

from backend.api.denied import audit_bad_token
from backend.api.routing import Deferred, after_route, defer
from backend.core.audit import READ_ACTIONS, audit
from backend.core.config import Settings
from backend.core.db import relax_commit
from backend.models import Actor, AuthToken
from backend.services.tokens import active_record, active_token, token_claims, token_record

# auto_error off: a request without a token is answered (401) and audited by _caller
oauth2_scheme = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)


# Every request's work that touches the database runs in worker threads, each call one hop
# from the event loop and back (~0.3 ms of CPU here: bench/README.md, "Where a read's CPU
# goes"). A request takes one: its route's, which also authenticates the caller
# (backend.api.routing). The dependencies are coroutines, run on the loop without a hop.


async def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


async def get_db(request: Request) -> Session:
    """The request's ORM session: one a request (FastAPI keeps a dependency's value for the
    request), made here without I/O and closed by :class:`RequestSessions` once the answer
    has gone out. A plain coroutine, not a generator: FastAPI enters and exits a generator
    dependency through an exit stack of its own, ~5 % of a read's CPU (bench/README.md)."""
    held: list[Session] | None = request.scope.get(_SESSIONS)
    if held is None:  # outside RequestSessions (a test's bare app): closed by nobody
        raise RuntimeError("the request's database session needs RequestSessions installed")
    if held:
        return held[0]
    db: Session = request.app.state.sessionmaker()
    held.append(db)
    return db


_SESSIONS = "reachassist.db"


async def close_session(db: Session) -> None:
    """Close a request's session. Closing one that holds no connection does no I/O: on the
    loop. One that still holds a connection (a transaction left open: rolled back) does, and
    runs off the event loop in a thread of its own, never waiting for one of the requests'
    worker threads: those may all be waiting for a connection, the very one this session
    holds. Shielded: a request cancelled (its client gone) still gives its connection back."""
    if not db.in_transaction():
        db.close()
        return
    with anyio.CancelScope(shield=True):
        await anyio.to_thread.run_sync(db.close, limiter=anyio.CapacityLimiter(1))


class RequestSessions:
    """ASGI middleware: a place in each request's scope for its ORM session (:func:`get_db`),
    and the session closed (:func:`close_session`) when the request's answer (a stream's
    last byte, a WebSocket's close) is done, whatever happened in it."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        held: list[Session] = []
        scope[_SESSIONS] = held
        try:
            await self.app(scope, receive, send)
        finally:
            for db in held:
                await close_session(db)


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
SessionDep = Annotated[Session, Depends(get_db)]
TokenDep = Annotated[str | None, Depends(oauth2_scheme)]

_UNAUTHORISED = HTTPException(
    status_code=status.HTTP_401_UNAUTHORIZED,
    detail="Not authenticated: log in again",
    headers={"WWW-Authenticate": "Bearer"},
)


def signing_key(conn: HTTPConnection) -> str:
    """The app's one token signing key (``SECRET_KEY`` or ``DATA_DIR/secret_key``, resolved at
    start-up by ``backend.core.secret``)."""
    key: str = conn.app.state.secret_key
    return key


def user_for_token(db: Session, token: str, secret_key: str) -> Actor | None:
    """The active user a bearer token belongs to, or None (invalid, expired, revoked, unknown,
    inactive)."""
    return active_token(db, token, secret_key)


@dataclass(frozen=True, slots=True)
class Caller:
    """Who is asking: their token's ``jti`` (valid now) and its active user."""

    jti: str
    user: Actor


def _refused(request: HTTPConnection) -> HTTPException:
    """A missing, bad, expired or revoked token: audited as denied (without the token)."""
    audit_bad_token(request)
    return _UNAUTHORISED


async def _caller(request: Request, db: Session, token: str | None) -> Deferred[Caller]:
    """The caller, authenticated: the token's signature and expiry here, on the loop (a bad one
    is answered 401 at once); its record and user (revoked? active?) in one query, in the
    route's own worker-thread call (:class:`backend.api.routing.Deferred`). Once a request:
    the user and the token of one request are one look-up's."""
    found: Deferred[Caller] | None = request.scope.get(_CALLER)
    if found is not None:
        return found
    claims = token_claims(token, signing_key(request)) if token else None
    if claims is None:
        raise await run_in_threadpool(_refused, request)

    def look_up() -> Caller:
        user = active_record(db, claims)
        if user is None:
            raise _refused(request)
        return Caller(claims["jti"], user)

    request.scope[_CALLER] = caller = defer(request, look_up)
    after_route(request, lambda failed: end_transaction(db, failed))
    return caller


def end_transaction(db: Session, failed: bool) -> None:
    """The request's transaction ended in its route's worker-thread call, once the route is
    done: the look-up and the route's reads are one transaction (one connection taken from
    the pool, not two), and the session closes on the loop without another hop. A route that
    failed has its transaction rolled back; one that succeeded has committed what it changed
    (with its audit row): what is left open only read, and is committed. ORM changes left
    unflushed are left as they are, for the session's close to roll back, as before."""
    if not db.in_transaction():
        return
    if failed:
        db.rollback()
    elif not (db.new or db.dirty or db.deleted):
        db.commit()


_CALLER = "reachassist.caller"


async def get_current_token(
    request: Request, db: SessionDep, token: TokenDep
) -> Deferred[AuthToken]:
    """The record of the caller's token (a temporary password is no bar: log-out uses this)."""
    caller = await _caller(request, db, token)

    def record() -> AuthToken:
        found = token_record(db, caller.value().jti)
        if found is None:  # looked up a moment ago in this very transaction
            raise _refused(request)
        return found

    return defer(request, record)


#: the route's parameter is the record itself (worked out before the route runs)
CurrentToken = Annotated[AuthToken, Depends(get_current_token)]


#: what a user whose password an admin set may still do before choosing their own: read who
#: they are, change the password, log out, and stop a session in an emergency (the banner's
#: list of running sessions included); anything else answers 403
_WITH_TEMPORARY_PASSWORD = (
    ("GET", "/auth/me"),
    ("POST", "/auth/password"),
    ("POST", "/sessions/{session_id}/estop"),
)


def _allowed_with_temporary_password(request: Request) -> bool:
    route = request.scope.get("route")
    path = getattr(route, "path", "")
    if request.method == "GET" and path.endswith("/sessions"):
        return request.query_params.get("active", "").lower() in ("true", "1")
    return any(request.method == m and path.endswith(p) for m, p in _WITH_TEMPORARY_PASSWORD)


async def get_current_user(request: Request, db: SessionDep, token: TokenDep) -> Deferred[Actor]:
    """The caller's user (403 while their password is one an admin set, but for the few
    things such a user may do)."""
    caller = await _caller(request, db, token)

    def user() -> Actor:
        user = caller.value().user
        if user.must_change_password and not _allowed_with_temporary_password(request):
            raise HTTPException(
                status.HTTP_403_FORBIDDEN,
                detail="Choose your own password first: the one you have was set by an admin",
            )
        return user

    return defer(request, user)


#: the route's parameter is the user itself (worked out before the route runs)
CurrentUser = Annotated[Actor, Depends(get_current_user)]


async def get_admin_user(
    request: Request, user: Annotated[Deferred[Actor], Depends(get_current_user)]
) -> Deferred[Actor]:
    """The caller, who must be an admin (403 otherwise: the same for every id, so it tells a
    therapist nothing about which users exist)."""

    def admin() -> Actor:
        if user.value().role != "admin":
            raise HTTPException(status.HTTP_403_FORBIDDEN, detail="Only an admin may manage users")
        return user.value()

    return defer(request, admin)


AdminUser = Annotated[Actor, Depends(get_admin_user)]

#: the ``audit_event.client_addr`` column's width
CLIENT_ADDR_MAX = 64


def client_addr(request: HTTPConnection) -> str | None:
    """The client's IP address, validated: the socket's peer, or with ``TRUSTED_PROXIES`` the
    address a trusted proxy forwarded. Anything that is not an IP address is None."""
    host = request.client.host if request.client else None
    return _valid_addr(host) if host else None


@functools.lru_cache(maxsize=1024)
def _valid_addr(host: str) -> str | None:
    """``host`` as an IP address's text, or None (parsed once an address: every request asks)."""
    try:
        text = str(ipaddress.ip_address(host))
    except ValueError:
        return None
    return text if len(text) <= CLIENT_ADDR_MAX else None


def record(
    request: HTTPConnection,
    db: Session,
    user: Actor,
    *,
    action: str,
    resource_type: str,
    resource_id: str | None = None,
    outcome: str = "ok",
    detail: dict[str, Any] | None = None,
) -> None:
    """Audit what ``user`` did from this request's address, and commit the transaction. A
    read's (:data:`READ_ACTIONS`) commit does not wait for the disk (its row is committed all
    the same: docs/security.md, "What is audited"); a change's does."""
    if (
        action in READ_ACTIONS
        and not (db.new or db.dirty or db.deleted)
        and not request.app.state.settings.audit_reads_durable
    ):
        relax_commit(db.connection())  # before the audit row: the transaction's first write
    audit(
        db,
        user_id=user.id,
        action=action,
        resource_type=resource_type,
        resource_id=resource_id,
        outcome=outcome,
        client_addr=client_addr(request),
        detail=detail,
    )
    db.commit()


_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def safe_filename(name: str) -> str:
    """A download name from a safe alphabet (letters, digits, ``-``, ``_``; one dot before the
    extension): an MRN such as ``a/../../x`` or a quote cannot reach the header or a path."""
    stem, dot, ext = name.rpartition(".")
    if not dot:
        stem, ext = name, ""
    clean = _UNSAFE.sub("_", stem).strip("_")[:120] or "download"
    ext = _UNSAFE.sub("", ext)[:10]
    return f"{clean}.{ext}" if ext else clean


def export(
    request: HTTPConnection,
    db: Session,
    user: Actor,
    *,
    body: bytes,
    media_type: str,
    filename: str | None,
    resource_type: str,
    resource_id: str,
    fmt: str,
    detail: dict[str, Any] | None = None,
) -> Response:
    """An export's response: audited with its SHA-256 (also sent as ``X-Content-SHA256``), so
    a file that left the system can be matched to the audit trail."""
    digest = hashlib.sha256(body).hexdigest()
    record(
        request,
        db,
        user,
        action="export",
        resource_type=resource_type,
        resource_id=resource_id,
        detail={"format": fmt, "sha256": digest, "bytes": len(body), **(detail or {})},
    )
    headers = {"X-Content-SHA256": digest}
    if filename:
        headers["Content-Disposition"] = f'attachment; filename="{safe_filename(filename)}"'
    return Response(body, media_type=media_type, headers=headers)
