"""A therapist changes the maximum assistance (tau0) between trials (issue 16, point 5): the loop
takes the change only when no trial is under way, the next trials' assistance follows seed 1's
eq. 7 with the new tau0 on the last FA, the safety envelope's limit follows it, and a change the
declaration does not allow is refused with its reason and changes nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backend.devices.play import ProtocolResult, run_protocol
from backend.sim.events import Event
from backend.sim.loop import LoopHooks, SettingChange, SettingsBox
from backend.sim.messages import SettingApplied
from backend.sim.params import ExoParams
from backend.sim.results import TrialRecord
from backend.vocabulary.declare import ProtocolError

N_LEVELS = 4  # the FA scale (0-4)


def _run_with_change(
    value: float, *, ask_when: str = "after_trial_2", patient: str = "P12", trials: int = 5
) -> tuple[ProtocolResult, list[SettingApplied]]:
    box = SettingsBox()
    applied: list[SettingApplied] = []

    def on_trial(rec: TrialRecord) -> None:
        if ask_when == "after_trial_2" and rec.result.index == 2:
            box.ask(SettingChange(7, "tau0", value))

    def on_event(ev: Event) -> None:
        # trial 3 has just begun: the change waits for its end
        if ask_when == "during_trial_3" and ev.trial == 3 and ev.from_state == "Q0":
            box.ask(SettingChange(8, "tau0", value))

    hooks = LoopHooks(on_trial=on_trial, on_event=on_event, settings=box, on_setting=applied.append)
    result = run_protocol("table_to_mouth", patient, "fasf_aan", trials=trials, hooks=hooks)
    return result, applied


def test_a_lower_maximum_holds_for_the_trials_after_the_change() -> None:
    result, applied = _run_with_change(2.0)
    assert result.status == "completed"
    assert len(applied) == 1
    a = applied[0]
    assert (a.change_id, a.name, a.old, a.new, a.refused) == (7, "tau0", 3.5, 2.0, None)
    assert a.from_trial == 3
    rows = [t.result for t in result.trials]
    fa2 = rows[1].fa
    # eq. 7 (k = 1, no friction term in tau_AAN): the next trial's torque from the last FA
    assert rows[2].tau_aan_nm == pytest.approx(2.0 * (1.0 - fa2 / N_LEVELS))
    assert rows[1].tau_aan_nm == pytest.approx(3.5 * (1.0 - rows[0].fa / N_LEVELS))
    for rec in result.trials[2:]:
        # the envelope's limit followed: no command above the new maximum
        assert float(np.max(np.abs(rec.signals["tau_ref"]))) <= 2.0 + 1e-9
        # "% of maximum" is of the maximum in force
        r = rec.result
        if r.mean_torque_nm > 0:
            assert r.torque_pct == pytest.approx(100.0 * r.mean_torque_nm / 2.0)
    before = [float(np.max(np.abs(rec.signals["tau_ref"]))) for rec in result.trials[:2]]
    assert max(before) > 2.0  # the severe patient got more than 2 N·m before the change


def test_a_change_asked_during_a_trial_waits_for_its_end() -> None:
    result, applied = _run_with_change(5.0, ask_when="during_trial_3")
    assert [a.from_trial for a in applied] == [4]
    rows = [t.result for t in result.trials]
    assert rows[2].tau_aan_nm == pytest.approx(3.5 * (1.0 - rows[1].fa / N_LEVELS))
    assert rows[3].tau_aan_nm == pytest.approx(5.0 * (1.0 - rows[2].fa / N_LEVELS))


def test_a_change_outside_the_declared_bounds_is_refused_and_changes_nothing() -> None:
    box = SettingsBox()
    applied: list[SettingApplied] = []
    asked = {1: 25.0, 2: math.nan, 3: 0.0, 4: math.inf}

    def on_trial(rec: TrialRecord) -> None:
        if rec.result.index == 1:
            for cid, value in asked.items():
                box.ask(SettingChange(cid, "tau0", value))

    hooks = LoopHooks(on_trial=on_trial, settings=box, on_setting=applied.append)
    result = run_protocol("table_to_mouth", "P12", "fasf_aan", trials=2, hooks=hooks)
    assert [a.change_id for a in applied] == [1, 2, 3, 4]
    words = ["must lie from 0 (exclusive) to 10", "finite", "must lie", "finite"]
    for a, w in zip(applied, words, strict=True):
        assert a.refused is not None and w in a.refused, a
        assert a.old is None and a.from_trial == 2
    rows = [t.result for t in result.trials]
    assert rows[1].tau_aan_nm == pytest.approx(3.5 * (1.0 - rows[0].fa / N_LEVELS))


def test_only_declared_settings_change_between_trials() -> None:
    params = ExoParams()
    assert set(ExoParams.between_trials("table_to_mouth")) == {"tau0"}
    assert params.changed("table_to_mouth", "tau0", 2.5).tau0 == 2.5
    with pytest.raises(ProtocolError, match="cannot be changed during a session"):
        params.changed("table_to_mouth", "k", 2.0)


def test_the_end_effector_takes_no_change_during_a_session() -> None:
    """Its laps follow one another with no rest: the loop never takes a change (and the API
    refuses one before it gets here: the device declares no setting that may change)."""
    box = SettingsBox()
    box.ask(SettingChange(3, "tau0", 2.0))
    applied: list[SettingApplied] = []
    hooks = LoopHooks(settings=box, on_setting=applied.append)
    result = run_protocol("circle_tracking", "S01", "motion_trend", trials=1, hooks=hooks)
    assert result.status == "completed"
    assert applied == [] and box.waiting


def test_a_change_asked_during_the_last_trial_is_never_taken() -> None:
    """No trial is left for it: it stays waiting, and the service records it as not applied."""
    box = SettingsBox()
    applied: list[SettingApplied] = []

    def on_event(ev: Event) -> None:
        if ev.trial == 2 and ev.from_state == "Q0":  # the last trial has begun
            box.ask(SettingChange(9, "tau0", 4.0))

    hooks = LoopHooks(on_event=on_event, settings=box, on_setting=applied.append)
    result = run_protocol("table_to_mouth", "P12", "fasf_aan", trials=2, hooks=hooks)
    assert result.status == "completed"
    assert applied == [] and box.waiting
