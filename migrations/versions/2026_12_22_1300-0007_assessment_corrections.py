"""clinical_assessment: corrections and voiding that keep the original.

A correction is a new entry naming the one it replaces (``replaces_id``); the replaced entry
keeps its values and is marked ``superseded_at`` / ``superseded_by_id``. A voided entry keeps
its values with ``voided_at`` / ``voided_by_id`` / ``void_reason``. Nothing is deleted.

Revision ID: 0007_assessment_corrections
Revises: 0006_patient_sim_profile
Create Date: 2026-12-22 13:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007_assessment_corrections"
down_revision: str | None = "0006_patient_sim_profile"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("clinical_assessment") as batch:
        batch.add_column(sa.Column("replaces_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("superseded_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("superseded_by_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("voided_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("voided_by_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("void_reason", sa.Text(), nullable=True))
        batch.create_foreign_key(
            "clinical_assessment_replaces_id_fkey",
            "clinical_assessment",
            ["replaces_id"],
            ["id"],
        )
        batch.create_foreign_key(
            "clinical_assessment_superseded_by_id_fkey", "user", ["superseded_by_id"], ["id"]
        )
        batch.create_foreign_key(
            "clinical_assessment_voided_by_id_fkey", "user", ["voided_by_id"], ["id"]
        )


def downgrade() -> None:
    with op.batch_alter_table("clinical_assessment") as batch:
        batch.drop_constraint("clinical_assessment_voided_by_id_fkey", type_="foreignkey")
        batch.drop_constraint("clinical_assessment_superseded_by_id_fkey", type_="foreignkey")
        batch.drop_constraint("clinical_assessment_replaces_id_fkey", type_="foreignkey")
        for name in (
            "void_reason",
            "voided_by_id",
            "voided_at",
            "superseded_by_id",
            "superseded_at",
            "replaces_id",
        ):
            batch.drop_column(name)
