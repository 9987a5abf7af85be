"""An exoskeleton trial's "Assistance given" is the help over the whole trial (issue 32): the
measures ``assistance_nm`` (the device's assistive torque averaged over the whole trial, nothing
while it did not assist) and ``assistance_pct`` (the same as a share of the maximum). Trials
stored before them get them from what they stored: ``mean_torque_nm`` and ``torque_pct`` are the
torque while it assisted, ``assisted_time_pct`` the share of the trial it assisted, so the whole
trial's are their product (exactly what a trial computes now). A trial stored before
``assisted_time_pct`` existed gets neither. Nothing else changes; the downgrade removes them.

Revision ID: 0011_trial_assistance_pct
Revises: 0010_session_change_replaced
Create Date: 2026-12-25 13:00:00.000000
"""

import json
from collections.abc import Callable, Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011_trial_assistance_pct"
down_revision: str | None = "0010_session_change_replaced"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

trial = sa.table("trial", sa.column("id", sa.Integer), sa.column("measures", sa.JSON))
BATCH = 500


NEW = ("assistance_nm", "assistance_pct")


def _whole_trial(m: dict[str, object]) -> dict[str, float] | None:
    values = [m.get(k) for k in ("mean_torque_nm", "torque_pct", "assisted_time_pct")]
    numbers = [float(v) for v in values if isinstance(v, int | float)]
    if len(numbers) != 3:  # not an exoskeleton trial, or one with a measure missing
        return None
    nm, pct, on = numbers
    return {"assistance_nm": nm * on / 100.0, "assistance_pct": pct * on / 100.0}


def _rewrite(change: Callable[[dict[str, object]], dict[str, object] | None]) -> None:
    conn = op.get_bind()
    last = 0
    while True:
        rows = conn.execute(
            sa.select(trial.c.id, trial.c.measures)
            .where(trial.c.id > last)
            .order_by(trial.c.id)
            .limit(BATCH)
        ).all()
        if not rows:
            return
        for tid, measures in rows:
            m = json.loads(measures) if isinstance(measures, str) else dict(measures or {})
            new = change(m)
            if new is not None:
                conn.execute(sa.update(trial).where(trial.c.id == tid).values(measures=new))
        last = rows[-1][0]


def upgrade() -> None:
    def add(m: dict[str, object]) -> dict[str, object] | None:
        if all(k in m for k in NEW):
            return None
        whole = _whole_trial(m)
        return None if whole is None else {**m, **whole}

    _rewrite(add)


def downgrade() -> None:
    def drop(m: dict[str, object]) -> dict[str, object] | None:
        if not any(k in m for k in NEW):
            return None
        return {k: v for k, v in m.items() if k not in NEW}

    _rewrite(drop)
