"""Migration 0005: a database with trials stored in the exoskeleton's columns keeps every value,
moved into ``trial.measures`` under the same names, and says whose trial each is."""

from __future__ import annotations

from sqlalchemy import text

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database

EXO_VALUES = {
    "completion_time_s": 42.5,
    "q_rms": 0.31,
    "theta_t": 0.6,
    "theta_p": 0.7,
    "fa": 2.75,
    "time_level": 2,
    "qom_level": 2,
    "ranked_level": 2,
    "tau_aan_nm": 1.6,
    "mean_torque_nm": 0.9,
    "peak_torque_nm": 1.5,
    "torque_pct": 25.7,
    "mean_torque_trial_nm": 0.4,
    "assisted_time_s": 12.0,
}


def _insert(conn, sql: str, **values: object) -> int:  # type: ignore[no-untyped-def]
    conn.execute(text(sql), values)
    return int(conn.execute(text("select max(id) from " + sql.split()[2])).scalar())


def therapist_and_patient(conn) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """A therapist and a patient of theirs, in the columns every revision since 0004 has."""
    uid = _insert(
        conn,
        'insert into "user" (email, full_name, role, hashed_password, is_active, created_at)'
        " values (:e, 'T', 'therapist', 'x', true, CURRENT_TIMESTAMP)",
        e="t@c.example",
    )
    pid = _insert(
        conn,
        "insert into patient (mrn, display_name, birth_year, sex, weight_kg, height_cm,"
        " affected_side, diagnosis, onset_months, therapist_id, created_at, updated_at)"
        " values ('M1', 'A B', 1960, 'female', 70, 170, 'left', '', 0, :u,"
        " CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)",
        u=uid,
    )
    return uid, pid


def test_old_trials_keep_every_value(database_url: str) -> None:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings, "0004_auth_tokens")
    engine = make_engine(settings)
    with engine.begin() as conn:
        uid, pid = therapist_and_patient(conn)
        sids = {}
        for device, task, ctrl in (
            ("exoskeleton", "table_to_mouth", "fasf_aan"),
            ("end_effector", "circle_tracking", "motion_trend"),
        ):
            sids[device] = _insert(
                conn,
                "insert into session (patient_id, therapist_id, device, task, controller, params,"
                " trials, speed, status, seed, controller_version, params_hash,"
                " sim_model_version, created_at) values (:p, :u, :d, :t, :c, '{}', 1,"
                " 'realtime', 'completed', 0, '1', 'h', 'v', CURRENT_TIMESTAMP)",
                p=pid,
                u=uid,
                d=device,
                t=task,
                c=ctrl,
            )
        cols = ", ".join(EXO_VALUES)
        marks = ", ".join(f":{k}" for k in EXO_VALUES)
        common = (
            'insert into trial (session_id, "index", kind, completed, t_start_s, controller,'
            " controller_version, params_hash, sim_model_version, seed, created_at, {cols})"
            " values (:s, 1, :kind, true, 0, 'c', '1', 'h', 'v', 0, CURRENT_TIMESTAMP, {marks})"
        )
        _insert(
            conn,
            common.format(cols=cols, marks=marks),
            s=sids["exoskeleton"],
            kind="assisted",
            **EXO_VALUES,
        )
        exo_tid = int(conn.execute(text("select max(id) from trial")).scalar())
        # the trial's children: an automaton event and a signal chunk (both ON DELETE CASCADE)
        conn.execute(
            text(
                "insert into trial_event (trial_id, t, from_state, to_state, eps, created_at)"
                " values (:t, 0.0, 'Q0', 'Q4', 'eps10', CURRENT_TIMESTAMP)"
            ),
            {"t": exo_tid},
        )
        conn.execute(
            text(
                "insert into signal_chunk (trial_id, seq, t_start, t_end, n_samples, columns,"
                " data, created_at) values (:t, 0, 0.0, 0.1, 100, 't', :d, CURRENT_TIMESTAMP)"
            ),
            {"t": exo_tid, "d": b"x"},
        )
        lap = {**{k: None for k in EXO_VALUES}, "completion_time_s": 31.0, "fa": 3.1}
        _insert(
            conn,
            common.format(cols=cols, marks=marks),
            s=sids["end_effector"],
            kind="assisted",
            **lap,
        )
    engine.dispose()
    upgrade_database(settings)
    engine = make_engine(settings)
    import json

    with engine.connect() as conn:
        rows = conn.execute(
            text("select session_id, device, kind, completed, measures from trial order by id")
        ).all()
        columns = set(conn.execute(text("select * from trial")).keys())
        children = [
            conn.execute(text(f"select count(*) from {table}")).scalar()
            for table in ("trial_event", "signal_chunk", "session")
        ]
    engine.dispose()
    # rebuilding a table on SQLite must not cascade-delete its children (foreign keys off)
    assert children == [1, 1, 2]
    (exo, lap_row) = rows
    exo_m = exo.measures if isinstance(exo.measures, dict) else json.loads(exo.measures)
    lap_m = lap_row.measures if isinstance(lap_row.measures, dict) else json.loads(lap_row.measures)
    assert exo.device == "exoskeleton" and lap_row.device == "end_effector"
    assert exo_m == {"index": 1, "kind": "assisted", "completed": True, **EXO_VALUES}
    # a lap stored before kept its time and completion; it never had path measures
    assert lap_m == {"index": 1, "kind": "assisted", "completed": True, "lap_time_s": 31.0}
    assert not (set(EXO_VALUES) & columns)  # the exoskeleton's columns are gone

    # and back: the exoskeleton's values return to their columns
    from alembic import command
    from alembic.config import Config

    from backend.core.db import ROOT

    cfg = Config(str(ROOT / "alembic.ini"))
    cfg.set_main_option("script_location", str(ROOT / "migrations"))
    cfg.set_main_option("sqlalchemy.url", settings.sqlalchemy_url.replace("%", "%%"))
    command.downgrade(cfg, "0004_auth_tokens")
    engine = make_engine(settings)
    with engine.connect() as conn:
        back = conn.execute(text("select fa, completion_time_s from trial order by id")).all()
    engine.dispose()
    assert [tuple(b) for b in back] == [(2.75, 42.5), (None, 31.0)]
