"""The live status's "Assistance": what the device gives, off while paused, never a negative on."""

from __future__ import annotations

from backend.runtime.manager import LiveStatus


def test_paused_snapshot_says_no_assistance_whatever_the_last_block_said() -> None:
    live = LiveStatus(status="paused", assist=True, latest_torque_nm=0.25, tau_aan_nm=0.9)
    snap = live.snapshot()
    assert snap["assist"] is False and snap["assistance"] == "off"
    live.status = "running"
    assert live.snapshot()["assistance"] == "on" and live.snapshot()["assist"] is True


def test_no_assistance_engaged_is_off_even_with_a_torque_on_the_joint() -> None:
    snap = LiveStatus(assist=False, latest_torque_nm=0.14).snapshot()
    assert snap["assistance"] == "off" and snap["assist"] is False


def test_a_negative_tau_aan_is_resisting_and_a_return_phase_is_still_on() -> None:
    assert LiveStatus(assist=True, latest_torque_nm=-0.7, tau_aan_nm=-0.7).assistance() == (
        "resisting"
    )
    # returning to the table: the torque is negative along the joint but it helps the movement
    assert LiveStatus(assist=True, latest_torque_nm=-0.29, tau_aan_nm=0.3).assistance() == "on"


def test_end_effector_force_is_off_while_paused() -> None:
    live = LiveStatus(status="paused", assist=True, latest_force_n=3.2)
    assert live.snapshot()["assistance"] == "off"
    live.status = "running"
    assert live.snapshot()["assistance"] == "on"
