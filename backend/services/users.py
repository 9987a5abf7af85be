"""Users: creation (the first admin included), authentication, and the changes that end a
user's tokens (deactivation, role, password)."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.core.security import (
    check_password_policy,
    hash_password,
    verify_dummy,
    verify_password,
)
from backend.models import ROLES, User
from backend.services.tokens import revoke_user_tokens


class UserExistsError(ValueError):
    """A user with that e-mail address exists already."""


class UnknownUserError(LookupError):
    """No user has that e-mail address."""


def normalise_email(email: str) -> str:
    e = email.strip().lower()
    if "@" not in e or e.startswith("@") or e.endswith("@") or " " in e:
        raise ValueError(f"not an e-mail address: {email!r}")
    return e


def create_user(db: Session, email: str, password: str, role: str, full_name: str = "") -> User:
    """Create a user; refuses an unknown role, a weak password or an existing address."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    address = normalise_email(email)
    check_password_policy(password)
    if db.scalar(select(func.count()).select_from(User).where(User.email == address)):
        raise UserExistsError(f"a user {address} exists already")
    user = User(
        email=address,
        full_name=full_name or address,
        role=role,
        hashed_password=hash_password(password),
    )
    db.add(user)
    db.flush()
    return user


def authenticate(db: Session, email: str, password: str) -> User | None:
    """The active user with this address and password, or None.

    An unknown address or an inactive account costs one argon2 verification too (against a
    dummy hash), so the time of the answer does not tell whether an account exists."""
    try:
        address = normalise_email(email)
    except ValueError:
        verify_dummy(password)
        return None
    user = db.scalar(select(User).where(User.email == address))
    if user is None:
        verify_dummy(password)
        return None
    if not verify_password(password, user.hashed_password) or not user.is_active:
        return None
    return user


def get_user_by_email(db: Session, email: str) -> User:
    address = normalise_email(email)
    user = db.scalar(select(User).where(User.email == address))
    if user is None:
        raise UnknownUserError(f"no user {address}")
    return user


def set_active(db: Session, user: User, active: bool) -> int:
    """Deactivate (``active=False``) or reactivate a user; either way every token the user holds
    is revoked (the caller commits). How many tokens were revoked."""
    user.is_active = active
    db.flush()
    return revoke_user_tokens(db, user.id, "reactivated" if active else "deactivated")


def set_role(db: Session, user: User, role: str) -> int:
    """Change a user's role and revoke every token they hold (the caller commits)."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    user.role = role
    db.flush()
    return revoke_user_tokens(db, user.id, "role_changed")


def set_password(db: Session, user: User, password: str) -> int:
    """Set a new password (the policy applies) and revoke every token the user holds (the
    caller commits)."""
    check_password_policy(password)
    user.hashed_password = hash_password(password)
    db.flush()
    return revoke_user_tokens(db, user.id, "password_changed")
