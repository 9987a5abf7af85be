"""Users as the API shows and takes them: the administration of accounts (admins only) and a
user's change of their own password."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.schemas.common import MAX_ID, InputModel

Role = Literal["therapist", "admin"]

#: an argon2 hash costs the same for any length, but a body stays bounded; the password policy
#: itself (length, mix of characters) is backend.core.security's, answered 422 in its words
PASSWORD_MAX = 200
_POLICY = (
    "the password policy applies (at least 10 characters, letters mixed with digits or symbols)"
)


class UserPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    email: str
    full_name: str
    role: Role
    is_active: bool
    must_change_password: bool = Field(
        description="the password was set by an admin: the user must choose their own before "
        "anything but the emergency stop"
    )


class UserAdminPublic(UserPublic):
    """A user as the administration page lists them."""

    created_at: datetime
    patients: int = Field(description="patients assigned to this user (archived ones included)")


class UserCreate(InputModel):
    email: str = Field(min_length=3, max_length=254, pattern=r"^[^@\s]+@[^@\s]+$")
    full_name: str = Field(min_length=1, max_length=200)
    role: Role = "therapist"
    password: str = Field(
        min_length=1,
        max_length=PASSWORD_MAX,
        description="a temporary password: the user must change it at their first log-in; "
        + _POLICY,
    )


class UserUpdate(InputModel):
    """What an admin may change of another user (their own account: only the name)."""

    full_name: str | None = Field(default=None, min_length=1, max_length=200)
    role: Role | None = None
    is_active: bool | None = Field(
        default=None, description="false: deactivate (their tokens end at once); true: reactivate"
    )
    password: str | None = Field(
        default=None,
        min_length=1,
        max_length=PASSWORD_MAX,
        description="reset the password to this temporary one: the user must change it at "
        "their next log-in; their tokens end at once; " + _POLICY,
    )


class PatientsReassign(InputModel):
    to_user_id: int = Field(ge=1, le=MAX_ID, description="the active user who takes them over")


class PatientsReassigned(BaseModel):
    moved: int = Field(description="how many patients now belong to the other user")


class PasswordChange(InputModel):
    current_password: str = Field(min_length=1, max_length=PASSWORD_MAX)
    new_password: str = Field(
        min_length=1,
        max_length=PASSWORD_MAX,
        description="not the current one; " + _POLICY,
    )
