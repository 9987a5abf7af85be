"""Passwords (argon2 through pwdlib) and short-lived bearer tokens (JWT, HS256)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import jwt
from pwdlib import PasswordHash

ALGORITHM = "HS256"
MIN_PASSWORD_LENGTH = 10

_hasher = PasswordHash.recommended()  # argon2id with the library's current parameters


class WeakPasswordError(ValueError):
    """A password that does not meet the minimum policy."""


def check_password_policy(password: str) -> None:
    """At least ``MIN_PASSWORD_LENGTH`` characters, not all of one kind of character."""
    if len(password) < MIN_PASSWORD_LENGTH:
        raise WeakPasswordError(f"the password needs at least {MIN_PASSWORD_LENGTH} characters")
    if password.isdigit() or password.isalpha():
        raise WeakPasswordError("the password must mix letters with digits or symbols")


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password: str, hashed: str) -> bool:
    try:
        return bool(_hasher.verify(password, hashed))
    except Exception:  # a malformed stored hash never authenticates
        return False


def create_access_token(
    subject: str, secret: str, minutes: int = 30, extra: dict[str, Any] | None = None
) -> str:
    """A bearer token for ``subject`` that expires after ``minutes``."""
    now = datetime.now(UTC)
    claims: dict[str, Any] = {"sub": subject, "iat": now, "exp": now + timedelta(minutes=minutes)}
    if extra:
        claims.update(extra)
    return jwt.encode(claims, secret, algorithm=ALGORITHM)


def decode_access_token(token: str, secret: str) -> dict[str, Any]:
    """The token's claims; raises ``jwt.InvalidTokenError`` (expired, forged, malformed)."""
    return dict(jwt.decode(token, secret, algorithms=[ALGORITHM], options={"require": ["exp"]}))
