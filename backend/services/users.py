"""Users: creation (the first admin included) and authentication."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.core.security import check_password_policy, hash_password, verify_password
from backend.models import ROLES, User


class UserExistsError(ValueError):
    """A user with that e-mail address exists already."""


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
    """The active user with this address and password, or None."""
    try:
        address = normalise_email(email)
    except ValueError:
        return None
    user = db.scalar(select(User).where(User.email == address))
    if user is None or not user.is_active or not verify_password(password, user.hashed_password):
        return None
    return user
