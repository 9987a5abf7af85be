"""Auditing refused requests (outcome ``denied``): a bad or forged bearer token, and a record
the user may not see (answered 404 like a missing one). The row is written in a session of its
own, since the request's transaction is rolled back; it names the method and the route's path
template, never the token, the query string or the request's body."""

from __future__ import annotations

import logging
from typing import Any

from starlette.requests import HTTPConnection

from backend.api import API_PREFIX
from backend.core.audit import audit

log = logging.getLogger(__name__)


def route_of(conn: HTTPConnection) -> str:
    """The matched route's path template (``/api/v1/patients/{patient_id}``), else ``?``."""
    path = getattr(conn.scope.get("route"), "path", None)
    if not path:
        return "?"
    if conn.scope.get("path", "").startswith(API_PREFIX) and not path.startswith(API_PREFIX):
        return API_PREFIX + str(path)  # routers are mounted under the API prefix
    return str(path)


def audit_denied(
    conn: HTTPConnection,
    *,
    user_id: int | None,
    action: str,
    resource_type: str,
    resource_id: str | None = None,
    detail: dict[str, Any] | None = None,
) -> None:
    """Write and commit a ``denied`` row for this request (HTTP or WebSocket)."""
    method = conn.scope.get("method") or conn.scope.get("type", "?").upper()
    try:
        with conn.app.state.sessionmaker() as db:
            audit(
                db,
                user_id=user_id,
                action=action,
                resource_type=resource_type,
                resource_id=resource_id,
                outcome="denied",
                client_addr=conn.client.host if conn.client else None,
                detail={"method": method, "route": route_of(conn), **(detail or {})},
            )
            db.commit()
    except Exception:  # the refusal stands; the failure to record it is logged loudly
        log.exception("could not audit a denied %s of %s %s", action, resource_type, resource_id)


def audit_bad_token(conn: HTTPConnection) -> None:
    """A request whose bearer token is invalid, expired, forged or of no active user."""
    audit_denied(conn, user_id=None, action="authenticate", resource_type="user")
