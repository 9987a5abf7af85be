"""User administration (admins only): list, create, change, deactivate and reactivate, reset a
password, hand a user's patients to another. Every change is audited (never a password)."""

from __future__ import annotations

from fastapi import HTTPException, Request, status

from backend.api.deps import AdminUser, SessionDep, record
from backend.api.params import UserId
from backend.api.routing import api_router
from backend.core.security import WeakPasswordError
from backend.models import User
from backend.schemas.user import (
    PatientsReassign,
    PatientsReassigned,
    UserAdminPublic,
    UserCreate,
    UserUpdate,
)
from backend.services import users as svc
from backend.services.errors import ConflictError

router = api_router(
    prefix="/users",
    tags=["users"],
    responses={403: {"description": "only an admin may manage users"}},
)


def _admin_public(u: User, patients: int) -> UserAdminPublic:
    return UserAdminPublic(
        id=u.id,
        email=u.email,
        full_name=u.full_name,
        role=u.role,  # type: ignore[arg-type]  # the column's check constraint holds it to Role
        is_active=u.is_active,
        must_change_password=u.must_change_password,
        created_at=u.created_at,
        patients=patients,
    )


@router.get("", response_model=list[UserAdminPublic])
def read_users(request: Request, db: SessionDep, admin: AdminUser) -> list[UserAdminPublic]:
    """Every user, by e-mail address, with their number of patients."""
    rows = svc.list_users(db)
    record(request, db, admin, action="list", resource_type="user", detail={"count": len(rows)})
    return [_admin_public(u, n) for u, n in rows]


@router.post(
    "",
    response_model=UserAdminPublic,
    status_code=status.HTTP_201_CREATED,
    responses={409: {"description": "a user with this e-mail address exists"}},
)
def create_user(
    request: Request, db: SessionDep, admin: AdminUser, body: UserCreate
) -> UserAdminPublic:
    """A new therapist or admin with a temporary password, which they must change at their
    first log-in."""
    try:
        u = svc.create_user(
            db, body.email, body.password, body.role, body.full_name, must_change_password=True
        )
    except svc.UserExistsError as exc:
        raise ConflictError(str(exc)) from None
    except (WeakPasswordError, ValueError) as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(exc)) from None
    record(
        request,
        db,
        admin,
        action="create",
        resource_type="user",
        resource_id=str(u.id),
        detail={"role": u.role},
    )
    return _admin_public(u, 0)


@router.get("/{user_id}", response_model=UserAdminPublic)
def read_user(
    request: Request, db: SessionDep, admin: AdminUser, user_id: UserId
) -> UserAdminPublic:
    u = svc.get_user(db, user_id)
    record(request, db, admin, action="read", resource_type="user", resource_id=str(u.id))
    return _admin_public(u, svc.patient_count(db, u))


@router.patch(
    "/{user_id}",
    response_model=UserAdminPublic,
    responses={
        409: {
            "description": "the last active admin cannot be deactivated or made a therapist; "
            "an admin changes their own role, state or password elsewhere"
        }
    },
)
def update_user(
    request: Request, db: SessionDep, admin: AdminUser, user_id: UserId, body: UserUpdate
) -> UserAdminPublic:
    """Rename, change the role, deactivate (``is_active: false``) or reactivate, or reset the
    password (``password``: a temporary one the user must change at their next log-in). A
    change of role, state or password ends the user's tokens at once."""
    u = svc.get_user(db, user_id)
    fields = body.model_dump(exclude_unset=True, exclude_none=True)
    if u.id == admin.id and fields.keys() & {"role", "is_active", "password"}:
        # the last-admin rule speaks first: it is the reason a lone admin would need to hear
        svc.keep_an_admin(
            db, u, active=fields.get("is_active", u.is_active), role=fields.get("role", u.role)
        )
        raise ConflictError(
            "your own role and state are changed by another admin, and your own password "
            "under 'Change password'"
        )
    if body.role is not None and body.role != u.role:
        svc.keep_the_estop(db, u, "a change of role")
    if body.is_active is False and u.is_active:
        svc.keep_the_estop(db, u, "deactivating them")
    if body.password is not None:
        svc.keep_the_estop(db, u, "a password reset")
    try:
        if body.full_name is not None:
            u.full_name = body.full_name
        if body.role is not None and body.role != u.role:
            svc.set_role(db, u, body.role)
        if body.is_active is not None and body.is_active != u.is_active:
            svc.set_active(db, u, body.is_active)
        if body.password is not None:
            svc.set_password(db, u, body.password, temporary=True)
    except WeakPasswordError as exc:
        db.rollback()
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(exc)) from None
    except ConflictError:
        db.rollback()
        raise
    # which fields changed, never their values for a password
    detail = {k: ("(reset)" if k == "password" else v) for k, v in fields.items()}
    record(
        request,
        db,
        admin,
        action="update",
        resource_type="user",
        resource_id=str(u.id),
        detail=detail,
    )
    db.refresh(u)
    return _admin_public(u, svc.patient_count(db, u))


@router.post(
    "/{user_id}/patients/reassign",
    response_model=PatientsReassigned,
    responses={
        404: {"description": "no such user (either one)"},
        409: {"description": "the user taking them over is deactivated, or is the same user"},
    },
)
def reassign_patients(
    request: Request, db: SessionDep, admin: AdminUser, user_id: UserId, body: PatientsReassign
) -> PatientsReassigned:
    """Hand every patient of this user (archived ones too) to another active user: before a
    therapist leaves, or to share the load."""
    source = svc.get_user(db, user_id)
    target = svc.get_user(db, body.to_user_id)
    moved = svc.reassign_patients(db, source, target)
    record(
        request,
        db,
        admin,
        action="reassign",
        resource_type="user",
        resource_id=str(source.id),
        detail={"to_user_id": target.id, "patients": moved},
    )
    return PatientsReassigned(moved=moved)
