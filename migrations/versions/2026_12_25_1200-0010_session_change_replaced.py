"""session_change.status may be 'replaced': two changes of one setting asked during the same
trial are both taken at its end, and only the later one holds; the earlier one never held.

Revision ID: 0010_session_change_replaced
Revises: 0009_session_change
Create Date: 2026-12-25 12:00:00.000000
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0010_session_change_replaced"
down_revision: str | None = "0009_session_change"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD = "status IN ('asked', 'applied', 'refused', 'not_applied')"
NEW = "status IN ('asked', 'applied', 'refused', 'not_applied', 'replaced')"


def _check(condition: str) -> None:
    with op.batch_alter_table("session_change") as batch:
        batch.drop_constraint(op.f("session_change_status_check"), type_="check")
        batch.create_check_constraint(op.f("session_change_status_check"), condition)


def upgrade() -> None:
    _check(NEW)


def downgrade() -> None:
    op.execute("UPDATE session_change SET status = 'applied' WHERE status = 'replaced'")
    _check(OLD)
