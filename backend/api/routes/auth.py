"""Log in (OAuth2 password flow, limited against guessing), log out, and who am I."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Response, status
from fastapi.security import OAuth2PasswordRequestForm
from pydantic import BaseModel

from backend.api.deps import (
    CurrentToken,
    CurrentUser,
    SessionDep,
    SettingsDep,
    client_addr,
    record,
    signing_key,
)
from backend.api.routing import api_router
from backend.core.audit import audit
from backend.core.config import Settings
from backend.core.security import WeakPasswordError
from backend.models import Actor, User
from backend.schemas.user import PasswordChange, UserPublic
from backend.services.tokens import issue_token, revoke_token
from backend.services.users import WrongPasswordError, authenticate, change_own_password

router = api_router(prefix="/auth", tags=["auth"])


class Token(BaseModel):
    access_token: str
    token_type: str = "bearer"
    expires_in: int


@dataclass
class _Key:
    """Failures of one key within the window, and its lockout (``strikes``: lockouts in a row,
    each twice as long as the last, up to the cap)."""

    failures: deque[float] = field(default_factory=deque)
    locked_until: float = 0.0
    strikes: int = 0


@dataclass(frozen=True)
class LoginLimits:
    per_address_account: int = 5
    per_account: int = 20
    per_address: int = 50
    window_s: float = 300.0
    lockout_s: float = 60.0
    lockout_max_s: float = 900.0

    @classmethod
    def of(cls, settings: Settings) -> LoginLimits:
        return cls(
            per_address_account=settings.login_failures_per_address_account,
            per_account=settings.login_failures_per_account,
            per_address=settings.login_failures_per_address,
            window_s=float(settings.login_window_seconds),
            lockout_s=float(settings.login_lockout_seconds),
            lockout_max_s=float(settings.login_lockout_max_seconds),
        )


class LoginLimiter:
    """Failed log-ins under three keys: (address, account), the account from any address, and
    the address across accounts (spraying user names). ``limit`` failures of a key within the
    window lock it for ``lockout_s * 2**k`` seconds (capped; ``k`` lockouts of the key in a
    row), after which it is free again: a stranger can delay the real user but never lock them
    out for good. Attempts refused while locked do not count. A success clears the (address,
    account) key only. In process memory, bounded (``max_keys``, the idlest dropped first)."""

    def __init__(
        self,
        limits: LoginLimits | None = None,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = 100_000,
    ) -> None:
        self.limits = limits or LoginLimits()
        self._clock = clock
        self._max_keys = max_keys
        self._lock = threading.Lock()
        self._keys: dict[tuple[str, ...], _Key] = {}

    def _of(self, addr: str, account: str) -> list[tuple[tuple[str, ...], int]]:
        lim = self.limits
        return [
            (("address+account", addr, account), lim.per_address_account),
            (("account", account), lim.per_account),
            (("address", addr), lim.per_address),
        ]

    def retry_after(self, addr: str, account: str) -> float:
        """Seconds until a log-in of ``account`` from ``addr`` is accepted again (0: now)."""
        return max(self.waits(addr, account))

    def waits(self, addr: str, account: str) -> tuple[float, float]:
        """Seconds until a log-in of ``account`` from ``addr`` is accepted again (0: now): by
        this address (its own failures with the account, or its spraying of accounts), and by
        the account's lock from any addresses."""
        now = self._clock()
        with self._lock:
            own, by_account, by_address = (
                max(0.0, k.locked_until - now) if (k := self._keys.get(key)) is not None else 0.0
                for key, _ in self._of(addr, account)
            )
        return max(own, by_address), by_account

    def clean(self, addr: str, account: str) -> bool:
        """``addr`` has not failed with ``account`` (no failure, no lockout, in memory)."""
        with self._lock:
            return ("address+account", addr, account) not in self._keys

    def failed(self, addr: str, account: str) -> None:
        now = self._clock()
        lim = self.limits
        with self._lock:
            for key, limit in self._of(addr, account):
                k = self._keys.pop(key, None) or _Key()
                self._keys[key] = k  # most recently used last (dicts keep insertion order)
                if k.strikes and now - k.locked_until > lim.lockout_max_s:
                    k.strikes = 0  # quiet for a whole cap since the last lockout: forgiven
                while k.failures and now - k.failures[0] > lim.window_s:
                    k.failures.popleft()
                k.failures.append(now)
                if len(k.failures) >= limit:
                    k.locked_until = now + min(lim.lockout_s * 2**k.strikes, lim.lockout_max_s)
                    k.strikes += 1
                    k.failures.clear()
            self._forget_idle(now)

    def succeeded(self, addr: str, account: str) -> None:
        with self._lock:
            self._keys.pop(("address+account", addr, account), None)

    def _forget_idle(self, now: float) -> None:
        lim = self.limits
        while len(self._keys) > self._max_keys:
            self._keys.pop(next(iter(self._keys)))
        # the oldest keys first: stop at the first one still in use
        for key in list(self._keys)[:64]:
            k = self._keys[key]
            last = max(k.failures[-1] if k.failures else 0.0, k.locked_until)
            if now - last <= lim.window_s + lim.lockout_max_s:
                break
            del self._keys[key]


def _locked(what: str, wait_s: float) -> HTTPException:
    """The 429 of a locked key: when to retry, in words and in ``Retry-After`` (whole s)."""
    seconds = max(1, math.ceil(wait_s))
    return HTTPException(
        status.HTTP_429_TOO_MANY_REQUESTS,
        detail=f"{what}: try again in {seconds} s",
        headers={"Retry-After": str(seconds)},
    )


#: the part of a user name that keys the limiter (an e-mail address is at most 254 characters)
_ACCOUNT_MAX = 254


@router.post(
    "/token",
    response_model=Token,
    responses={429: {"description": "Too many failed log-ins: retry after `Retry-After` s"}},
)
def login_access_token(
    request: Request,
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    db: SessionDep,
    settings: SettingsDep,
) -> Token:
    """Exchange an e-mail address and password for a bearer token."""
    limiter: LoginLimiter = request.app.state.login_limiter
    addr = client_addr(request)
    key_addr = addr or "unknown"
    account = form.username.strip().lower()[:_ACCOUNT_MAX]
    own_wait, account_wait = limiter.waits(key_addr, account)

    def rate_limited(wait: float) -> HTTPException:
        audit(
            db,
            user_id=None,
            action="login",
            resource_type="user",
            outcome="rate_limited",
            client_addr=addr,
        )
        db.commit()
        return _locked("Too many failed log-in attempts", wait)

    if own_wait > 0:
        raise rate_limited(max(own_wait, account_wait))
    # the account locked by failures from other addresses: an address that never failed with
    # it may still try, so that strangers cannot keep its owner out (docs/security.md); the
    # right password lets the owner in, a wrong one counts against this address and is refused
    if account_wait > 0 and not limiter.clean(key_addr, account):
        raise rate_limited(account_wait)
    user = authenticate(db, form.username, form.password)
    if user is None and account_wait > 0:
        limiter.failed(key_addr, account)
        raise rate_limited(account_wait)
    if user is None:
        limiter.failed(key_addr, account)
        audit(
            db,
            user_id=None,
            action="login",
            resource_type="user",
            outcome="denied",
            client_addr=addr,
        )
        db.commit()
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="Incorrect e-mail or password",
            headers={"WWW-Authenticate": "Bearer"},
        )
    limiter.succeeded(key_addr, account)
    minutes = settings.access_token_minutes
    token = issue_token(db, user, signing_key(request), minutes)
    audit(
        db,
        user_id=user.id,
        action="login",
        resource_type="user",
        resource_id=str(user.id),
        client_addr=addr,
    )
    db.commit()
    return Token(access_token=token, expires_in=minutes * 60)


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(request: Request, db: SessionDep, record: CurrentToken) -> Response:
    """End the caller's token: from now on it answers 401 everywhere."""
    revoke_token(db, record, "logout")
    audit(
        db,
        user_id=record.user_id,
        action="logout",
        resource_type="user",
        resource_id=str(record.user_id),
        client_addr=client_addr(request),
    )
    db.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/me", response_model=UserPublic)
def read_me(user: CurrentUser) -> UserPublic:
    """The logged-in user."""
    return _public(user)


@router.get("/therapists", response_model=list[UserPublic])
def read_therapists(db: SessionDep, user: CurrentUser) -> list[UserPublic]:
    """Who a patient may be assigned to: every active therapist for an admin; a therapist
    assigns their own patients only, so they get themselves."""
    from sqlalchemy import select

    if user.role != "admin":
        return [_public(user)]
    rows = db.scalars(
        select(User).where(User.role == "therapist", User.is_active.is_(True)).order_by(User.email)
    ).all()
    return [_public(u) for u in rows]


@router.post(
    "/password",
    response_model=Token,
    responses={
        422: {"description": "the current password is not right, or the new one is too weak"},
        429: {"description": "too many wrong current passwords: retry after `Retry-After` s"},
    },
)
def change_password(
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    user: CurrentUser,
    body: PasswordChange,
) -> Token:
    """Choose a new password (a temporary one set by an admin must be changed so before
    anything else). Every token of the user ends, on every device; the answer is a new one."""
    limiter: LoginLimiter = request.app.state.login_limiter
    addr = client_addr(request)
    key_addr = addr or "unknown"
    wait = limiter.retry_after(key_addr, user.email)
    if wait > 0:
        raise _locked("Too many wrong passwords", wait)

    def audited(outcome: str) -> None:
        record(
            request,
            db,
            user,
            action="password_change",
            resource_type="user",
            resource_id=str(user.id),
            outcome=outcome,
        )

    try:
        own = db.get(User, user.id)  # the caller's record, to change (looked up a moment ago)
        if own is None:
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED, detail="Not authenticated: log in again"
            )
        change_own_password(db, own, body.current_password, body.new_password)
    except WrongPasswordError as exc:
        db.rollback()
        limiter.failed(key_addr, user.email)
        audited("denied")
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(exc)) from None
    except (WeakPasswordError, ValueError) as exc:
        db.rollback()
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(exc)) from None
    minutes = settings.access_token_minutes
    token = issue_token(db, user, signing_key(request), minutes)
    audited("ok")
    return Token(access_token=token, expires_in=minutes * 60)


def _public(u: User | Actor) -> UserPublic:
    return UserPublic.model_validate(u)
