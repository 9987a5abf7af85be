"""The live-view port pool and recordings: busy ports skipped, exhaustion reported, ports freed."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from backend.runtime.live import (
    LiveSettings,
    LiveViews,
    NoPortError,
    PortPool,
    parse_ports,
    port_is_free,
    port_listens,
)


def test_parse_ports() -> None:
    assert parse_ports("9876-9878") == range(9876, 9879)
    assert parse_ports("9876") == range(9876, 9877)
    with pytest.raises(ValueError, match="port range"):
        parse_ports("9900-9800")


def test_pool_skips_a_port_another_program_listens_on_and_reports_exhaustion() -> None:
    with socket.socket() as other:
        other.bind(("0.0.0.0", 19950))
        other.listen()
        pool = PortPool(range(19950, 19952))
        assert pool.acquire() == 19951  # 19950 is taken by "another program"
        with pytest.raises(NoPortError, match="in use"):
            pool.acquire()
        pool.release(19951)
        assert pool.acquire() == 19951


def test_a_recording_without_a_free_port_is_saved_but_not_live(tmp_path: Path) -> None:
    with socket.socket() as other:
        other.bind(("0.0.0.0", 19960))
        other.listen()
        views = LiveViews(LiveSettings(tmp_path, range(19960, 19961), 19961))
        rec = views.open(1, "table_to_mouth", "P03")
    assert rec.port is None and rec.error is not None and "not shown live" in rec.error
    t = np.arange(100) * 1e-3
    block = {
        n: np.zeros(100)
        for n in ("q", "qd", "tau_ref", "tau_applied", "tau_patient", "state", "assist")
    }
    block["t"] = t
    rec.block(1, block)
    views.close(rec)
    assert rec.path.stat().st_size > 1000 and rec.path.read_bytes()[:4] == b"RRF2"


def test_a_live_recording_listens_and_frees_its_port_when_closed(tmp_path: Path) -> None:
    views = LiveViews(LiveSettings(tmp_path, range(19970, 19972), 19973))
    rec = views.open(2, "circle_tracking", "S01")
    assert rec.port is not None and rec.error is None and port_listens(rec.port)
    port = rec.port
    views.close(rec)
    assert views.pool.in_use == 0 and port_is_free(port)
