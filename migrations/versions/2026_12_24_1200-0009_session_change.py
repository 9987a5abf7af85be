"""session_change: a setting the therapist changed during a session, for the trials to come
(the maximum assistance between trials): who asked and when, the value before and after, and
from which trial it held once the loop took it.

Revision ID: 0009_session_change
Revises: 0008_user_must_change_password
Create Date: 2026-12-24 12:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009_session_change"
down_revision: str | None = "0008_user_must_change_password"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "session_change",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=40), nullable=False),
        sa.Column("old_value", sa.Float(), nullable=True),
        sa.Column("new_value", sa.Float(), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("from_trial", sa.Integer(), nullable=True),
        sa.Column("t_s", sa.Float(), nullable=True),
        sa.Column("requested_by_id", sa.Integer(), nullable=False),
        sa.Column("requested_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("applied_at", sa.DateTime(timezone=True), nullable=True),
        sa.CheckConstraint(
            "status IN ('asked', 'applied', 'refused', 'not_applied')",
            name=op.f("session_change_status_check"),
        ),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["session.id"],
            name=op.f("session_change_session_id_fkey"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["requested_by_id"], ["user.id"], name=op.f("session_change_requested_by_id_fkey")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("session_change_pkey")),
    )
    op.create_index(
        op.f("session_change_session_id_idx"), "session_change", ["session_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("session_change_session_id_idx"), table_name="session_change")
    op.drop_table("session_change")
