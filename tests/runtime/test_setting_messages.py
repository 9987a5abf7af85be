"""A setting changed between trials crosses every boundary a loop message does: the worker's
spool (written whole, read back the same) and the relay between service instances (its payload
checked again on arrival)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from backend.runtime.relay import RelayedCommand, SettingPayload
from backend.runtime.spool import SpoolHeader, read_spool, write_spool
from backend.sim.messages import SettingApplied


def test_a_setting_applied_survives_the_spool(tmp_path: Path) -> None:
    items = [
        SettingApplied(4, "tau0", 3.5, 2.0, 3, 41.25),
        SettingApplied(5, "tau0", None, 25.0, 3, 41.25, "tau0 must lie from 0 (exclusive) to 10"),
    ]
    header = SpoolHeader(1, 1, 99, "test", 41.3, time.time())
    path = write_spool(tmp_path, header, items)
    assert read_spool(path).items == items


def test_a_relayed_change_carries_its_setting_and_is_checked_on_arrival() -> None:
    cmd = RelayedCommand(7, "change", "t@c.example", "a", SettingPayload(12, "tau0", 2.5))
    assert RelayedCommand.parse(cmd.payload()) == cmd
    bad = cmd.payload().replace("2.5", '"2.5"')
    with pytest.raises(ValueError, match="must be a number"):
        RelayedCommand.parse(bad)
    plain = RelayedCommand(7, "estop", "t@c.example", "a")
    assert RelayedCommand.parse(plain.payload()) == plain


def test_the_recording_draws_the_new_limit_once_the_loop_has_taken_it(tmp_path: Path) -> None:
    from backend.devices.exoskeleton import view
    from backend.runtime.live import SessionRecording

    rec = SessionRecording(1, tmp_path / "s.rrd", view("table_to_mouth", "P12", {"tau0": 3.5}))
    rec.setting(SettingApplied(1, "tau0", 3.5, 25.0, 2, 10.0, "refused"))  # refused: as it was
    assert getattr(rec.view, "tau0", None) == 3.5
    rec.setting(SettingApplied(2, "tau0", 3.5, 2.0, 2, 10.0))
    assert getattr(rec.view, "tau0", None) == 2.0
