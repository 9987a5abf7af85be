"""Migration 0011: an exoskeleton trial stored before "Assistance given" meant the help over the
whole trial gets ``assistance_pct`` from what it stored (the share while the device assisted,
scaled by the whole trial's mean torque over the mean while it assisted), 0 where the device
never assisted; a lap and every other value are untouched; the downgrade takes it away again."""

from __future__ import annotations

import json

import pytest
from alembic import command
from alembic.config import Config
from sqlalchemy import text

from backend.core.config import Settings
from backend.core.db import ROOT, make_engine, upgrade_database
from tests.db.test_trial_measures_migration import _insert, therapist_and_patient

SEVERE = {"fa": 0.4, "mean_torque_nm": 1.99, "torque_pct": 56.8, "assisted_time_pct": 0.15}
NEVER = {"fa": 2.0, "mean_torque_nm": 0.0, "torque_pct": 0.0, "assisted_time_pct": 0.0}
OLDER = {"fa": 2.5, "mean_torque_nm": 0.9, "torque_pct": 25.7}  # before assisted_time_pct
LAP = {"mae_mm": 12.5, "anaf_n": 1.2}


def _measures(conn) -> list[dict[str, object]]:  # type: ignore[no-untyped-def]
    rows = conn.execute(text("select measures from trial order by id")).scalars().all()
    return [m if isinstance(m, dict) else json.loads(m) for m in rows]


def test_old_trials_get_the_whole_trials_share_and_lose_nothing(database_url: str) -> None:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings, "0010_session_change_replaced")
    engine = make_engine(settings)
    with engine.begin() as conn:
        uid, pid = therapist_and_patient(conn)
        sid = _insert(
            conn,
            "insert into session (patient_id, therapist_id, device, task, controller, params,"
            " trials, speed, status, seed, controller_version, params_hash,"
            " sim_model_version, created_at) values (:p, :u, 'exoskeleton', 'table_to_mouth',"
            " 'fasf_aan', '{}', 3, 'realtime', 'completed', 0, '1', 'h', 'v', CURRENT_TIMESTAMP)",
            p=pid,
            u=uid,
        )
        for i, (device, m) in enumerate(
            [
                ("exoskeleton", SEVERE),
                ("exoskeleton", NEVER),
                ("exoskeleton", OLDER),
                ("end_effector", LAP),
            ],
            start=1,
        ):
            conn.execute(
                text(
                    'insert into trial (session_id, "index", kind, completed, t_start_s,'
                    " controller, controller_version, params_hash, sim_model_version, seed,"
                    " created_at, device, measures) values (:s, :i, 'assisted', true, 0, 'c',"
                    " '1', 'h', 'v', 0, CURRENT_TIMESTAMP, :d, :m)"
                ),
                {"s": sid, "i": i, "d": device, "m": json.dumps(m)},
            )
    engine.dispose()
    upgrade_database(settings)
    engine = make_engine(settings)
    with engine.connect() as conn:
        severe, never, older, lap = _measures(conn)
    engine.dispose()
    # the severe patient's trial: 56.8 % of the maximum while it assisted, 0.15 % of the time
    assert severe.pop("assistance_pct") == pytest.approx(56.8 * 0.0015)
    assert severe.pop("assistance_nm") == pytest.approx(1.99 * 0.0015)
    assert severe == SEVERE
    assert never.pop("assistance_pct") == 0.0 and never.pop("assistance_nm") == 0.0
    assert never == NEVER
    assert older == OLDER  # not known how long it assisted: nothing made up
    assert lap == LAP  # a lap has no such measure

    cfg = Config(str(ROOT / "alembic.ini"))
    cfg.set_main_option("script_location", str(ROOT / "migrations"))
    cfg.set_main_option("sqlalchemy.url", settings.sqlalchemy_url.replace("%", "%%"))
    command.downgrade(cfg, "0010_session_change_replaced")
    engine = make_engine(settings)
    with engine.connect() as conn:
        assert _measures(conn) == [SEVERE, NEVER, OLDER, LAP]
    engine.dispose()
