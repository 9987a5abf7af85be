"""Issued bearer tokens, recorded by ``jti`` so that they can be revoked before they expire."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import jwt
from sqlalchemy import bindparam, delete, select, update
from sqlalchemy.orm import Session

from backend.core.security import create_access_token, decode_access_token, new_token_id
from backend.models import ACTOR_COLUMNS, Actor, AuthToken, User

#: why a token stopped working (``auth_token.revoked_reason``)
REASONS = ("logout", "deactivated", "reactivated", "role_changed", "password_changed")


def issue_token(db: Session, user: User | Actor, secret: str, minutes: int) -> str:
    """A new bearer token for ``user``, recorded (the caller commits). Expired records are
    purged on the way (one indexed delete)."""
    now = datetime.now(UTC)
    purge_expired(db, now)
    jti = new_token_id()
    db.add(
        AuthToken(
            jti=jti, user_id=user.id, issued_at=now, expires_at=now + timedelta(minutes=minutes)
        )
    )
    db.flush()
    return create_access_token(str(user.id), secret, minutes, jti=jti, now=now)


def purge_expired(db: Session, now: datetime | None = None) -> None:
    db.execute(delete(AuthToken).where(AuthToken.expires_at < (now or datetime.now(UTC))))


def token_claims(token: str, secret: str) -> dict[str, Any] | None:
    """The claims of a well-signed, unexpired token that carries a subject and a ``jti``."""
    try:
        claims = decode_access_token(token, secret)
        int(claims["sub"])
        if not isinstance(claims["jti"], str):
            return None
    except (jwt.InvalidTokenError, KeyError, ValueError, TypeError):
        return None
    return claims


#: what a request's look-up reads of a token (by ``jti``) and of its user: whether it is revoked,
#: whose it is, and the user's :class:`~backend.models.Actor` columns (built once: every request
#: runs it; rows, not ORM objects: bench/README.md, "Third pass")
_BY_JTI = (
    select(AuthToken.revoked_at, AuthToken.user_id, *ACTOR_COLUMNS)
    .join_from(AuthToken, User, User.id == AuthToken.user_id)
    .where(AuthToken.jti == bindparam("jti"))
)


def active_token(db: Session, token: str, secret: str) -> Actor | None:
    """The active user of a token that is valid now, or None (bad signature, expired, no
    ``jti``, never issued, revoked, another user's id, user inactive). One indexed lookup on
    ``auth_token.jti`` joined to the user."""
    claims = token_claims(token, secret)
    return None if claims is None else active_record(db, claims)


def active_record(db: Session, claims: dict[str, Any]) -> Actor | None:
    """The active user of a well-signed, unexpired token (its claims, from
    :func:`token_claims`), or None (never issued, revoked, another user's id, user inactive)."""
    row = db.connection().execute(_BY_JTI, {"jti": claims["jti"]}).first()
    if row is None or row.revoked_at is not None or row.user_id != int(claims["sub"]):
        return None
    actor = Actor(*row[2:])
    return actor if actor.is_active else None


def token_record(db: Session, jti: str) -> AuthToken | None:
    """The record of the token ``jti`` (to revoke it)."""
    return db.scalar(select(AuthToken).where(AuthToken.jti == jti))


def revoke_token(db: Session, record: AuthToken, reason: str = "logout") -> None:
    """Revoke one token (the caller commits)."""
    if record.revoked_at is None:
        record.revoked_at = datetime.now(UTC)
        record.revoked_reason = reason
        db.flush()


def revoke_user_tokens(db: Session, user_id: int, reason: str) -> int:
    """Revoke every token of a user that is still in force; how many (the caller commits)."""
    result = db.execute(
        update(AuthToken)
        .where(AuthToken.user_id == user_id, AuthToken.revoked_at.is_(None))
        .values(revoked_at=datetime.now(UTC), revoked_reason=reason)
        .execution_options(synchronize_session="fetch")
    )
    return int(getattr(result, "rowcount", 0) or 0)
