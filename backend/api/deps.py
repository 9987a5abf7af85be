"""Dependencies of the routes: the database session and the authenticated user."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterator
from typing import Annotated, Any

import jwt
from fastapi import Depends, HTTPException, Request, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection
from starlette.responses import Response

from backend.api.denied import audit_bad_token
from backend.core.audit import audit
from backend.core.config import Settings
from backend.core.security import decode_access_token
from backend.models import User

oauth2_scheme = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token")


def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_db(request: Request) -> Iterator[Session]:
    with request.app.state.sessionmaker() as db:
        yield db


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
SessionDep = Annotated[Session, Depends(get_db)]
TokenDep = Annotated[str, Depends(oauth2_scheme)]

_UNAUTHORISED = HTTPException(
    status_code=status.HTTP_401_UNAUTHORIZED,
    detail="Not authenticated: log in again",
    headers={"WWW-Authenticate": "Bearer"},
)


def user_for_token(db: Session, token: str, secret_key: str) -> User | None:
    """The active user a bearer token belongs to, or None (invalid, expired, unknown, inactive)."""
    try:
        claims = decode_access_token(token, secret_key)
        user_id = int(claims["sub"])
    except (jwt.InvalidTokenError, KeyError, ValueError):
        return None
    user = db.get(User, user_id)
    if user is None or not user.is_active:
        return None
    return user


def get_current_user(
    request: Request, db: SessionDep, token: TokenDep, settings: SettingsDep
) -> User:
    user = user_for_token(db, token, settings.secret_key)
    if user is None:
        audit_bad_token(request)
        raise _UNAUTHORISED
    return user


CurrentUser = Annotated[User, Depends(get_current_user)]


def client_addr(request: HTTPConnection) -> str | None:
    return request.client.host if request.client else None


def record(
    request: HTTPConnection,
    db: Session,
    user: User,
    *,
    action: str,
    resource_type: str,
    resource_id: str | None = None,
    outcome: str = "ok",
    detail: dict[str, Any] | None = None,
) -> None:
    """Audit what ``user`` did from this request's address, and commit the transaction."""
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
    user: User,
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
