"""user.must_change_password: a password an admin set (a new account's, or a reset) must be
replaced by the user's own at their next log-in; until then only the emergency stop, who am I,
the password change and log-out answer.

Revision ID: 0008_user_must_change_password
Revises: 0007_assessment_corrections
Create Date: 2026-12-23 12:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008_user_must_change_password"
down_revision: str | None = "0007_assessment_corrections"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("user") as batch:
        batch.add_column(
            sa.Column(
                "must_change_password", sa.Boolean(), nullable=False, server_default=sa.false()
            )
        )


def downgrade() -> None:
    with op.batch_alter_table("user") as batch:
        batch.drop_column("must_change_password")
