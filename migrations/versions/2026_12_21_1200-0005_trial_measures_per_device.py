"""trial: each device's own results (and the session's task and controller checked like its
device). ``device`` says whose trial it is and ``measures`` holds the
device's result fields (backend.sim.results: an exoskeleton trial's FA and torques, a circle
lap's path error and forces) instead of the exoskeleton's columns for every device.

Existing exoskeleton trials keep every value (moved into ``measures`` under the same names).
Circle laps stored before this revision were scored with the exoskeleton's fields; their lap
time and completion are kept, their path measures were never stored and stay empty (the
signals are kept: re-run the session's recording to see them).

Revision ID: 0005_trial_measures
Revises: 0004_auth_tokens
Create Date: 2026-12-21 12:00:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_trial_measures"
down_revision: str | None = "0004_auth_tokens"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

EXO_COLUMNS = (
    ("completion_time_s", sa.Float()),
    ("q_rms", sa.Float()),
    ("theta_t", sa.Float()),
    ("theta_p", sa.Float()),
    ("fa", sa.Float()),
    ("time_level", sa.Integer()),
    ("qom_level", sa.Integer()),
    ("ranked_level", sa.Integer()),
    ("tau_aan_nm", sa.Float()),
    ("mean_torque_nm", sa.Float()),
    ("peak_torque_nm", sa.Float()),
    ("torque_pct", sa.Float()),
    ("mean_torque_trial_nm", sa.Float()),
    ("assisted_time_s", sa.Float()),
)
DEVICES = ("exoskeleton", "end_effector")
#: the session's task and controller, checked like its device (backend.vocabulary.kinds)
TASKS = ("pick_and_place", "table_to_mouth", "circle_tracking")
CONTROLLERS = ("fasf_aan", "ranked", "motion_trend", "passive", "none")


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN (" + ", ".join(repr(v) for v in values) + ")"


def upgrade() -> None:
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.add_column(sa.Column("device", sa.String(length=20), nullable=True))
        batch_op.add_column(sa.Column("measures", sa.JSON(), nullable=True))
    conn = op.get_bind()
    trial = sa.table(
        "trial",
        sa.column("id", sa.Integer()),
        sa.column("session_id", sa.Integer()),
        sa.column("index", sa.Integer()),
        sa.column("kind", sa.String()),
        sa.column("completed", sa.Boolean()),
        sa.column("device", sa.String()),
        sa.column("measures", sa.JSON()),
        *(sa.column(n, t) for n, t in EXO_COLUMNS),
    )
    session = sa.table("session", sa.column("id", sa.Integer()), sa.column("device", sa.String()))
    rows = conn.execute(
        sa.select(trial, session.c.device.label("session_device")).join(
            session, session.c.id == trial.c.session_id
        )
    ).mappings()
    for r in list(rows):
        device = r["session_device"]
        if r["kind"] == "in_progress":
            measures: dict[str, object] = {}
        elif device == "exoskeleton":
            measures = {
                "index": r["index"],
                "kind": r["kind"],
                "completed": r["completed"],
                **{n: r[n] for n, _ in EXO_COLUMNS},
            }
        else:
            measures = {
                "index": r["index"],
                "kind": r["kind"],
                "completed": r["completed"],
                "lap_time_s": r["completion_time_s"],
            }
        conn.execute(
            sa.update(trial).where(trial.c.id == r["id"]).values(device=device, measures=measures)
        )
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.alter_column("device", existing_type=sa.String(length=20), nullable=False)
        batch_op.alter_column("measures", existing_type=sa.JSON(), nullable=False)
        batch_op.create_check_constraint("device", _in("device", DEVICES))
        for name, _ in EXO_COLUMNS:
            batch_op.drop_column(name)
    with op.batch_alter_table("session", schema=None) as batch_op:
        batch_op.create_check_constraint("task", _in("task", TASKS))
        batch_op.create_check_constraint("controller", _in("controller", CONTROLLERS))


def downgrade() -> None:
    with op.batch_alter_table("session", schema=None) as batch_op:
        batch_op.drop_constraint("controller", type_="check")
        batch_op.drop_constraint("task", type_="check")
    with op.batch_alter_table("trial", schema=None) as batch_op:
        for name, type_ in EXO_COLUMNS:
            batch_op.add_column(sa.Column(name, type_, nullable=True))
    conn = op.get_bind()
    trial = sa.table(
        "trial",
        sa.column("id", sa.Integer()),
        sa.column("measures", sa.JSON()),
        *(sa.column(n, t) for n, t in EXO_COLUMNS),
    )
    for r in list(conn.execute(sa.select(trial.c.id, trial.c.measures)).mappings()):
        m = r["measures"] or {}
        old = {n: m[n] for n, _ in EXO_COLUMNS if n in m}
        if "lap_time_s" in m:  # a lap: its time was stored as the completion time
            old["completion_time_s"] = m["lap_time_s"]
        if old:
            conn.execute(sa.update(trial).where(trial.c.id == r["id"]).values(**old))
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.drop_constraint("device", type_="check")
        batch_op.drop_column("measures")
        batch_op.drop_column("device")
