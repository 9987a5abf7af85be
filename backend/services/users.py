"""Users: creation (the first admin included), authentication, and the changes that end a
user's tokens (deactivation, role, password)."""

from __future__ import annotations

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from backend.core.security import (
    check_password_policy,
    hash_password,
    verify_dummy,
    verify_password,
)
from backend.models import ROLES, Patient, User
from backend.models import Session as SessionRow
from backend.services.errors import ConflictError, NotFoundError
from backend.services.tokens import revoke_user_tokens
from backend.vocabulary.kinds import SessionStatus


class UserExistsError(ValueError):
    """A user with that e-mail address exists already."""


class UnknownUserError(LookupError):
    """No user has that e-mail address."""


class LastAdminError(ConflictError):
    """The change would leave the service without an active admin."""


class WrongPasswordError(ValueError):
    """The current password given for a change is not the user's."""


def normalise_email(email: str) -> str:
    e = email.strip().lower()
    if "@" not in e or e.startswith("@") or e.endswith("@") or " " in e:
        raise ValueError(f"not an e-mail address: {email!r}")
    return e


def create_user(
    db: Session,
    email: str,
    password: str,
    role: str,
    full_name: str = "",
    *,
    must_change_password: bool = False,
) -> User:
    """Create a user; refuses an unknown role, a weak password or an existing address.
    ``must_change_password``: the password is a temporary one (an admin's choice)."""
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
        must_change_password=must_change_password,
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


def get_user(db: Session, user_id: int) -> User:
    user = db.get(User, user_id)
    if user is None:
        raise NotFoundError(f"no user {user_id}")
    return user


def list_users(db: Session) -> list[tuple[User, int]]:
    """Every user (by e-mail address) with how many patients are assigned to them."""
    counts = (
        select(Patient.therapist_id, func.count().label("n"))
        .group_by(Patient.therapist_id)
        .subquery()
    )
    rows = db.execute(
        select(User, func.coalesce(counts.c.n, 0))
        .outerjoin(counts, counts.c.therapist_id == User.id)
        .order_by(User.email)
    ).all()
    return [(u, int(n)) for u, n in rows]


def patient_count(db: Session, user: User) -> int:
    n = db.scalar(select(func.count()).select_from(Patient).where(Patient.therapist_id == user.id))
    return int(n or 0)


def active_session_of(db: Session, user: User) -> int | None:
    """A running or paused session the user runs, or of one of their patients (its id), or None.
    While there is one, nothing may end the user's tokens or take their patients: their
    dashboard is where that session's emergency stop is."""
    active = (SessionStatus.RUNNING.value, SessionStatus.PAUSED.value)
    mine = select(Patient.id).where(Patient.therapist_id == user.id)
    sid = db.scalar(
        select(SessionRow.id)
        .where(
            SessionRow.status.in_(active),
            (SessionRow.therapist_id == user.id) | SessionRow.patient_id.in_(mine),
        )
        .order_by(SessionRow.id)
        .limit(1)
    )
    return int(sid) if sid is not None else None


def keep_the_estop(db: Session, user: User, what: str) -> None:
    """Refuse ``what`` (a deactivation, a reset...) while the user has a session running."""
    sid = active_session_of(db, user)
    if sid is not None:
        raise ConflictError(
            f"{user.full_name} has session {sid} running: {what} would log them out of its "
            "emergency stop; end the session first"
        )


def keep_an_admin(db: Session, user: User, *, active: bool, role: str) -> None:
    """Refuse a change that would leave no active admin (``active``/``role``: the user's state
    after the change)."""
    if not (user.is_active and user.role == "admin") or (active and role == "admin"):
        return
    others = db.scalar(
        select(func.count())
        .select_from(User)
        .where(User.role == "admin", User.is_active.is_(True), User.id != user.id)
    )
    if not others:
        what = "deactivated" if not active else "made a therapist"
        raise LastAdminError(
            f"{user.email} is the last active admin and cannot be {what}: "
            "make another user an admin first"
        )


def set_active(db: Session, user: User, active: bool) -> int:
    """Deactivate (``active=False``) or reactivate a user; either way every token the user holds
    is revoked (the caller commits). How many tokens were revoked. The last active admin cannot
    be deactivated (:class:`LastAdminError`)."""
    keep_an_admin(db, user, active=active, role=user.role)
    user.is_active = active
    db.flush()
    return revoke_user_tokens(db, user.id, "reactivated" if active else "deactivated")


def set_role(db: Session, user: User, role: str) -> int:
    """Change a user's role and revoke every token they hold (the caller commits)."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    keep_an_admin(db, user, active=user.is_active, role=role)
    user.role = role
    db.flush()
    return revoke_user_tokens(db, user.id, "role_changed")


def set_password(db: Session, user: User, password: str, *, temporary: bool = False) -> int:
    """Set a new password (the policy applies) and revoke every token the user holds (the
    caller commits). ``temporary``: an admin's reset, which the user must change at their next
    log-in."""
    check_password_policy(password)
    user.hashed_password = hash_password(password)
    user.must_change_password = temporary
    db.flush()
    return revoke_user_tokens(db, user.id, "password_reset" if temporary else "password_changed")


def change_own_password(db: Session, user: User, current: str, new: str) -> int:
    """A user replaces their password (a temporary one included): the current one must be
    right and the new one differ from it. Every token the user holds is revoked."""
    if not verify_password(current, user.hashed_password):
        raise WrongPasswordError("the current password is not right")
    if new == current:
        raise ValueError("the new password must differ from the current one")
    return set_password(db, user, new)


def reassign_patients(db: Session, source: User, target: User) -> int:
    """Every patient of ``source`` (archived ones too) to ``target``, an active user; how many
    moved (the caller commits)."""
    if target.id == source.id:
        raise ConflictError("the patients already belong to this user")
    if not target.is_active:
        raise ConflictError(f"{target.email} is deactivated: patients go to an active user")
    keep_the_estop(db, source, "handing their patients over")
    moving = select(func.count()).select_from(Patient).where(Patient.therapist_id == source.id)
    n = int(db.scalar(moving) or 0)
    db.execute(
        update(Patient).where(Patient.therapist_id == source.id).values(therapist_id=target.id)
    )
    db.flush()
    return n
