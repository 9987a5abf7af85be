"""Log in (OAuth2 password flow) and who am I."""

from __future__ import annotations

import threading
import time
from collections import defaultdict, deque
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, status
from fastapi.security import OAuth2PasswordRequestForm
from pydantic import BaseModel

from backend.api.deps import CurrentUser, SessionDep, SettingsDep, client_addr
from backend.core.audit import audit
from backend.core.security import create_access_token
from backend.models import User
from backend.services.users import authenticate

router = APIRouter(prefix="/auth", tags=["auth"])


class Token(BaseModel):
    access_token: str
    token_type: str = "bearer"
    expires_in: int


class UserPublic(BaseModel):
    id: int
    email: str
    full_name: str
    role: str


class _FailedLogins:
    """Failed attempts per (client address, e-mail) in a sliding 5-minute window."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seen: dict[tuple[str, str], deque[float]] = defaultdict(deque)

    def count(self, key: tuple[str, str]) -> int:
        now = time.monotonic()
        with self._lock:
            q = self._seen[key]
            while q and now - q[0] > 300.0:
                q.popleft()
            return len(q)

    def add(self, key: tuple[str, str]) -> None:
        with self._lock:
            self._seen[key].append(time.monotonic())

    def clear(self, key: tuple[str, str]) -> None:
        with self._lock:
            self._seen.pop(key, None)


@router.post("/token", response_model=Token)
def login_access_token(
    request: Request,
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    db: SessionDep,
    settings: SettingsDep,
) -> Token:
    """Exchange an e-mail address and password for a bearer token."""
    failed: _FailedLogins = request.app.state.failed_logins
    addr = client_addr(request) or "?"
    key = (addr, form.username.strip().lower())
    if failed.count(key) >= settings.login_attempts_per_5_min:
        audit(
            db,
            user_id=None,
            action="login",
            resource_type="user",
            outcome="rate_limited",
            client_addr=addr,
        )
        db.commit()
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            detail="Too many failed log-in attempts: wait a few minutes",
        )
    user = authenticate(db, form.username, form.password)
    if user is None:
        failed.add(key)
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
    failed.clear(key)
    audit(
        db,
        user_id=user.id,
        action="login",
        resource_type="user",
        resource_id=str(user.id),
        client_addr=addr,
    )
    db.commit()
    minutes = settings.access_token_minutes
    return Token(
        access_token=create_access_token(str(user.id), settings.secret_key, minutes),
        expires_in=minutes * 60,
    )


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


def _public(u: User) -> UserPublic:
    return UserPublic(id=u.id, email=u.email, full_name=u.full_name, role=u.role)
