"""Passwords (argon2 through pwdlib) and short-lived bearer tokens (JWT, HS256)."""

from __future__ import annotations

import secrets
import time
from datetime import UTC, datetime, timedelta
from functools import cache, lru_cache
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


@cache
def _dummy_hash() -> str:
    """A hash of a random password nobody knows, made with the same parameters as real ones."""
    return _hasher.hash(secrets.token_urlsafe(32))


def warm_dummy_hash() -> None:
    """Compute the dummy hash now (at start-up), not during the first log-in."""
    _dummy_hash()


def verify_dummy(password: str) -> bool:
    """Spend what a real verification costs, for an account that does not exist or is inactive,
    so that the answer's timing does not tell whether it does. Always False."""
    verify_password(password, _dummy_hash())
    return False


def new_token_id() -> str:
    """A token's ``jti``: 128 random bits, URL-safe."""
    return secrets.token_urlsafe(16)


def create_access_token(
    subject: str,
    secret: str,
    minutes: int = 30,
    extra: dict[str, Any] | None = None,
    *,
    jti: str | None = None,
    now: datetime | None = None,
) -> str:
    """A bearer token for ``subject`` that expires after ``minutes`` (``jti``: its id, which the
    server records to revoke it; a token without one is refused by the API)."""
    now = now or datetime.now(UTC)
    claims: dict[str, Any] = {"sub": subject, "iat": now, "exp": now + timedelta(minutes=minutes)}
    if jti is not None:
        claims["jti"] = jti
    if extra:
        claims.update(extra)
    return jwt.encode(claims, secret, algorithm=ALGORITHM)


#: how many verified tokens a process remembers (each ~1 KiB: a few clinics' worth of log-ins)
VERIFIED_TOKENS = 4096


@lru_cache(maxsize=VERIFIED_TOKENS)
def _verified_claims(token: str, secret: str) -> dict[str, Any]:
    """The claims of a token whose signature and claims PyJWT has checked, once per token and
    key (the same bytes under the same key verify the same way every time). A token that fails
    raises, and is not remembered."""
    return dict(jwt.decode(token, secret, algorithms=[ALGORITHM], options={"require": ["exp"]}))


def decode_access_token(token: str, secret: str) -> dict[str, Any]:
    """The token's claims; raises ``jwt.InvalidTokenError`` (expired, forged, malformed).

    The signature is verified the first time a process sees the token; its expiry, at every
    call (a remembered token that has expired since is refused as PyJWT refuses it)."""
    claims = _verified_claims(token, secret)
    if not isinstance(claims["exp"], int | float) or claims["exp"] <= time.time():
        raise jwt.ExpiredSignatureError("Signature has expired")
    return dict(claims)
