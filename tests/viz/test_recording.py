"""The recordings a therapist reads: blueprint, series styles, limits and phase in words, read back
from the .rrd files with rerun's own reader; the functions live.py calls keep their old form."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.chunk import RrdReader

from backend.viz import circle, exo
from backend.viz import recording as viz

GEOM = exo.ArmGeometry(0.30, 0.26, 0.08, (0.0, 0.0, 1.05))
CIRCLE = circle.CircleGeometry((0.0, 0.5, -0.05), 0.13)


def _exo_signals(t0: float, n: int = 400) -> dict[str, np.ndarray]:
    t = t0 + np.arange(n) * 1e-3
    z = np.zeros(n)
    return {
        "t": t,
        "q": np.linspace(0.0, 1.2, n),
        "qd": np.ones(n),
        "tau_ref": np.full(n, 1.5),
        "tau_applied": np.full(n, 1.4),
        "tau_patient": np.full(n, -0.8),
        "state": np.full(n, 4.0),
        "assist": np.ones(n),
        "q_shoulder": z,
        "q_elbow": np.linspace(0.0, 1.2, n),
    }


def _circle_signals(t0: float, n: int = 200) -> dict[str, np.ndarray]:
    a = np.linspace(0.0, 1.0, n)
    keys = ("k_ani", "k_ati", "fh_x", "fh_y", "fh_z", "f_ha", "f_ht", "f_htd")
    return {
        "t": t0 + np.arange(n) * 0.008,
        "x": 0.13 * np.cos(a),
        "y": 0.5 + 0.13 * np.sin(a),
        "z": np.full(n, -0.05),
        "d": np.full(n, 0.02),
        "f_an": np.full(n, 3.0),
        "f_at": np.full(n, 0.5),
        **{k: np.zeros(n) for k in keys},
    }


def _components(batch: pa.RecordBatch) -> list[dict[str, Any]]:
    """The component columns of a chunk (its time columns left out: nanosecond timestamps)."""
    keep = [f.name for f in batch.schema if ":" in f.name and not pa.types.is_timestamp(f.type)]
    return batch.select(keep).to_pylist()


def _rows(path: Path) -> dict[tuple[str, bool], list[dict[str, Any]]]:
    out: dict[tuple[str, bool], list[dict[str, Any]]] = {}
    for c in RrdReader(path).stream():
        out.setdefault((c.entity_path, c.is_static), []).extend(_components(c.to_record_batch()))
    return out


def _blueprint_components(path: Path) -> dict[str, list[Any]]:
    reader = RrdReader(path)
    out: dict[str, list[Any]] = {}
    for c in reader.stream(store=reader.blueprints()[0]):
        for row in _components(c.to_record_batch()):
            for k, v in row.items():
                out.setdefault(k, []).append(v)
    return out


def _ranges(bp: dict[str, list[Any]]) -> set[tuple[float, ...]]:
    """The fixed y ranges of the blueprint's time series views (rounded)."""
    vals = [r for k, v in bp.items() if k.endswith("ScalarAxis:range") for r in v if r]
    return {tuple(round(x, 6) for x in r[0]) for r in vals}


def _column(rows: list[dict[str, Any]], suffix: str) -> list[Any]:
    return [v for r in rows for k, v in r.items() if k.endswith(suffix) and v is not None]


def test_exo_recording_has_styles_limits_phase_words_and_a_fixed_axis(tmp_path: Path) -> None:
    ev = [
        {"t": 0.0, "from_state": "Q0", "to_state": "Q4", "eps": "eps10", "trial": 1},
        {"t": 0.3, "from_state": "Q4", "to_state": "Q5", "eps": "eps12", "trial": 1},
    ]
    trace = viz.TrialTrace(1, 2.5, _exo_signals(0.0), ev)
    out = exo.write_exo_rrd(tmp_path / "exo.rrd", "t-exo", GEOM, [trace], tau0=3.0)
    rows = _rows(out)
    names = {
        p: _column(rows[(p, True)], "SeriesLines:names")
        for p in ("/assistance/device", "/assistance/patient", "/assistance/limit_upper")
    }
    assert names == {
        "/assistance/device": [["Device assistance"]],
        "/assistance/patient": [["Patient's own torque"]],
        "/assistance/limit_upper": [["Limit"]],
    }
    device = _column(rows[("/assistance/device", True)], "SeriesLines:colors")
    patient = _column(rows[("/assistance/patient", True)], "SeriesLines:colors")
    assert device != patient  # blue against orange
    upper = _column(rows[("/assistance/limit_upper", False)], "Scalars:scalars")
    lower = _column(rows[("/assistance/limit_lower", False)], "Scalars:scalars")
    assert upper == [[3.0], [3.0]] and lower == [[-3.0], [-3.0]]
    angle = np.array(_column(rows[("/angle/task_joint", False)], "Scalars:scalars")).ravel()
    assert 60.0 < angle.max() < 70.0  # degrees, not radians
    phases = _column(rows[("/phase", False)], "StateChange:state")
    assert phases == [
        ["Bringing the bottle to the mouth (trial 1)"],
        ["Back to the table (trial 1)"],
    ]
    assert _column(rows[("/trials/fa", False)], "Scalars:scalars") == [[2.5]]
    bp = _blueprint_components(out)
    assert _ranges(bp) == {(-3.6, 3.6), (0.0, 4.0)}  # +-1.2 tau0 and FA 0-4
    titles = {n[0] for n in bp["ViewBlueprint:display_name"] if n}
    assert {"Assistance: torque (N·m)", "Phase of the task", "Arm", "Joint angle (°)"} <= titles
    assert any(k.endswith("EyeControls3D:position") for k in bp)


def test_live_calls_keep_working_without_the_new_arguments(tmp_path: Path) -> None:
    """backend/runtime/live.py calls start_*_recording(rec, geom), log_exo_block(rec, block,
    offset), log_circle_block(rec, block, offset), log_event(rec, ev) and log_fa."""
    path = tmp_path / "live.rrd"
    rec = viz.open_stream("t-live", rr.FileSink(str(path)))
    try:
        exo.start_exo_recording(rec, GEOM)
        s = _exo_signals(0.0)
        exo.log_exo_block(rec, {k: v[:150] for k, v in s.items()}, 0)
        exo.log_exo_block(rec, {k: v[150:] for k, v in s.items()}, 150)
        viz.log_event(rec, {"t": 0.0, "from_state": "Q0", "to_state": "Q4", "trial": 1})
        viz.log_fa(rec, [0.4], [3.0])
    finally:
        viz.close_stream(rec)
    rows = _rows(path)
    assert ("/assistance/device", False) in rows and ("/assistance/limit_upper", False) not in rows
    path2 = tmp_path / "live-circle.rrd"
    rec = viz.open_stream("t-live-c", rr.FileSink(str(path2)))
    try:
        circle.start_circle_recording(rec, CIRCLE)
        circle.log_circle_block(rec, _circle_signals(0.0), 0)
        viz.log_event(rec, {"t": 0.0, "lap": 1, "mode": "active"})
    finally:
        viz.close_stream(rec)
    rows = _rows(path2)
    assert _column(rows[("/phase", False)], "StateChange:state") == [["Lap 1 (active)"]]
    assert ("/forces/normal", False) in rows


def test_circle_recording_draws_forces_limit_and_free_band(tmp_path: Path) -> None:
    lap = viz.TrialTrace(1, None, _circle_signals(0.0), [{"t": 0.0, "lap": 1, "mode": "active"}])
    out = circle.write_circle_rrd(
        tmp_path / "c.rrd", "t-c", CIRCLE, [lap], force_limit_n=40.0, r_s_m=0.015
    )
    rows = _rows(out)
    assert _column(rows[("/forces/normal", True)], "SeriesLines:names") == [
        ["Normal (back to the path)"]
    ]
    assert _column(rows[("/forces/tangential", True)], "SeriesLines:names") == [
        ["Tangential (along the path)"]
    ]
    assert _column(rows[("/forces/limit", False)], "Scalars:scalars") == [[40.0], [40.0]]
    band = _column(rows[("/distance/free_band", False)], "Scalars:scalars")
    assert np.allclose(np.ravel(band), 15.0)
    d = np.ravel(_column(rows[("/distance/d", False)], "Scalars:scalars"))
    assert np.allclose(d, 20.0)  # mm
    assert ("/world/free_band", True) in rows and ("/world/target", True) in rows
    bp = _blueprint_components(out)
    assert _ranges(bp) == {(0.0, 44.0), (0.0, 60.0)}  # 1.1 x the limit; 4 r_s, at least 50 mm
