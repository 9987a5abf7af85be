"""patient.sim_profile: the virtual patient (a cohort id such as ``P07``) the simulation plays
for the patient; a new session preselects it and warns before another is used.

The demo patients (``DEMO-P01`` ... ``DEMO-P15``) are linked to their cohort entries.

Revision ID: 0006_patient_sim_profile
Revises: 0005_trial_measures
Create Date: 2026-12-22 12:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006_patient_sim_profile"
down_revision: str | None = "0005_trial_measures"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: the demo patients' MRNs and the cohort entries they were made from (backend.services.demo)
DEMO = [(f"DEMO-P{i:02d}", f"P{i:02d}") for i in range(1, 16)]


def upgrade() -> None:
    with op.batch_alter_table("patient") as batch:
        batch.add_column(sa.Column("sim_profile", sa.String(16), nullable=True))
    patient = sa.table("patient", sa.column("mrn", sa.String), sa.column("sim_profile", sa.String))
    for mrn, cohort_id in DEMO:
        op.execute(patient.update().where(patient.c.mrn == mrn).values(sim_profile=cohort_id))


def downgrade() -> None:
    with op.batch_alter_table("patient") as batch:
        batch.drop_column("sim_profile")
