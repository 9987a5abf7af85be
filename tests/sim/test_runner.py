"""The closed-loop runner on the real simulator: protocols, determinism, safety, hooks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import spearmanr

from backend.devices.play import run_protocol
from backend.sim.actuators import Fault, FaultInjector, FaultKind
from backend.sim.cohort import seed1
from backend.sim.loop import LoopHooks, StopFlag
from backend.sim.results import TrialRecord
from backend.vocabulary.declare import ProtocolError

TRIAL_KEYS = {
    "index",
    "kind",
    "completed",
    "completion_time_s",
    "q_rms",
    "theta_t",
    "theta_p",
    "fa",
    "time_level",
    "qom_level",
    "ranked_level",
    "tau_aan_nm",
    "mean_torque_nm",
    "peak_torque_nm",
    "torque_pct",
    "assistance_pct",
    "events",
}


def test_same_seed_same_result_other_seed_differs() -> None:
    a = run_protocol("table_to_mouth", "P07", "fasf_aan", trials=2, seed=5)
    b = run_protocol("table_to_mouth", "P07", "fasf_aan", trials=2, seed=5)
    c = run_protocol("table_to_mouth", "P07", "fasf_aan", trials=2, seed=6)
    da, db = a.to_dict(), b.to_dict()
    da.pop("wall_time_s"), db.pop("wall_time_s")
    assert da == db
    for ta, tb in zip(a.trials, b.trials, strict=True):
        for name, sig in ta.signals.items():
            np.testing.assert_array_equal(sig, tb.signals[name])
    assert (
        a.trials[0].signals["tau_patient"].tolist() != c.trials[0].signals["tau_patient"].tolist()
    )


@pytest.mark.parametrize("task", ["pick_and_place", "table_to_mouth"])
def test_healthy_subject_completes_unassisted_with_high_fa(task: str) -> None:
    r = run_protocol(task, "H00", "none", trials=2, seed=0)
    assert r.status == "completed"
    assert [t.result.kind for t in r.trials] == ["evaluation", "evaluation"]
    for t in r.trials:
        assert t.result.completed
        assert t.result.fa >= 3.5
        assert (
            t.result.peak_torque_nm is not None and t.result.peak_torque_nm < 0.05
        )  # nothing applied


@pytest.mark.parametrize("task", ["pick_and_place", "table_to_mouth"])
def test_severe_patient_fails_evaluation_and_completes_with_assistance(task: str) -> None:
    severe = next(p for p in seed1() if p.clinical_rating == 0)
    r = run_protocol(task, severe, "fasf_aan", trials=3, seed=0)
    first, *assisted = r.trials
    assert first.result.kind == "evaluation" and not first.result.completed
    assert first.result.tau_aan_nm == 0.0 and first.result.mean_torque_nm == 0.0
    assert any(t.result.completed for t in assisted)
    assert all(t.result.kind == "assisted" and t.result.tau_aan_nm > 1.0 for t in assisted)


def test_assistance_given_is_the_help_over_the_whole_trial() -> None:
    """Issue 32: "Assistance given" is the device's mean torque over the whole trial as a share
    of the maximum; the share while it assisted is the second measure, never the larger help: a
    severe patient helped for part of each trial gets less than the share while it helped."""
    severe = next(p for p in seed1() if p.clinical_rating == 0)
    r = run_protocol("table_to_mouth", severe, "fasf_aan", trials=3, seed=0)
    tau0 = r.to_dict()["params"]["tau0"]
    first, *assisted = r.trials
    assert first.result.assistance_pct == 0.0  # the evaluation trial: no help at all
    for t in assisted:
        res = t.result
        # how much while it assisted, times for how long: the help over the whole trial
        on = res.assisted_time_pct / 100.0
        assert res.assistance_pct == pytest.approx(res.torque_pct * on)
        assert res.assistance_nm == pytest.approx(res.mean_torque_nm * on)
        assert res.assistance_pct == pytest.approx(100.0 * res.assistance_nm / tau0)
        assert 0.0 < res.assistance_pct < res.torque_pct  # the device did not assist throughout
        assert res.assisted_time_pct < 100.0


def test_result_fields_and_json() -> None:
    r = run_protocol("pick_and_place", "P01", "fasf_aan", trials=2, seed=0)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["provenance"]["controller"] == "fasf_aan"
    assert d["provenance"]["sim_model_version"] == "exo-1"
    assert len(d["provenance"]["params_hash"]) == 16
    for trial in d["trials"]:
        assert set(trial) >= TRIAL_KEYS
    t = r.trials[0]
    assert set(t.signals) >= {"t", "q", "qd", "tau_ref", "tau_applied", "tau_patient", "state"}
    assert all(isinstance(v, np.ndarray) for v in t.signals.values())
    assert t.events[0].from_state == "Q0" and t.events[0].eps == "eps1"


@pytest.mark.parametrize("task", ["pick_and_place", "table_to_mouth"])
def test_cohort_evaluation_fa_rises_with_rating(task: str) -> None:
    fa, rating = [], []
    for p in seed1():
        r = run_protocol(task, p, "fasf_aan", trials=1, seed=0)
        fa.append(r.trials[0].result.fa)
        rating.append(p.clinical_rating)
    rho = spearmanr(fa, rating)[0]
    assert rho >= 0.8, (rho, list(zip(rating, fa, strict=True)))


@pytest.mark.parametrize("controller", ["fasf_aan", "ranked", "passive"])
def test_applied_torque_never_exceeds_the_limits(controller: str) -> None:
    tau0 = 2.5
    r = run_protocol("table_to_mouth", "P05", controller, trials=2, seed=1, tau0=tau0)
    for t in r.trials:
        s = t.signals
        assert np.abs(s["tau_ref"]).max() <= tau0 + 1e-12
        assert np.abs(s["tau_applied"]).max() <= 1.05 * tau0  # the servo's small overshoot
        assert np.abs(s["tau_applied"]).max() <= 10.0


def test_circle_tracking_assistance_by_mode() -> None:
    r = run_protocol("circle_tracking", "S01", "motion_trend", seed=0)  # six laps by default
    assert r.status == "completed"
    laps_ = [t.result for t in r.trials]
    assert [lap.subject_mode for lap in laps_] == [
        "active",
        "active",
        "poor",
        "poor",
        "slacking",
        "slacking",
    ]
    by = {
        m: [lap for lap in laps_ if lap.subject_mode == m] for m in ("active", "poor", "slacking")
    }
    anaf = {m: np.mean([lap.anaf_n for lap in laps]) for m, laps in by.items()}
    ataf = {m: np.mean([lap.ataf_n for lap in laps]) for m, laps in by.items()}
    assert anaf["active"] < anaf["poor"]
    assert ataf["active"] < ataf["slacking"]
    assert all(lap.completed for lap in laps_)
    assert len(r.trials) == 6 and laps_[0].mae_mm < laps_[2].mae_mm
    # a lap carries the end effector's own measures, none of the exoskeleton's
    assert not hasattr(laps_[0], "fa") and not hasattr(laps_[0], "q_rms")
    assert all(lap.max_deviation_mm >= lap.mae_mm for lap in laps_)


def test_emergency_stop_mid_trial_keeps_data() -> None:
    flag = StopFlag()
    seen: list[int] = []

    def pace(t: float) -> None:
        if t > 2.0:
            flag.estop("therapist")

    r = run_protocol(
        "table_to_mouth",
        "P05",
        "fasf_aan",
        trials=3,
        seed=0,
        hooks=LoopHooks(pace=pace, stop=flag, on_event=lambda e: seen.append(1)),
    )
    assert r.status == "e_stopped"
    assert "therapist" in (r.stop_reason or "")
    assert r.sim_time_s == pytest.approx(2.0, abs=0.01)
    assert seen  # the events before the stop were delivered


def test_sink_receives_blocks_and_a_full_queue_is_a_protective_stop() -> None:
    blocks: list[int] = []

    def sink(trial: int, block: dict[str, np.ndarray]) -> bool:
        blocks.append(len(block["t"]))
        return len(blocks) < 5

    r = run_protocol(
        "table_to_mouth", "P01", "fasf_aan", trials=2, seed=0, hooks=LoopHooks(sink=sink)
    )
    assert r.status == "protective_stop"
    assert "queue" in (r.stop_reason or "")
    assert blocks[0] == 100  # ~100 ms of 1 kHz samples


@pytest.mark.parametrize(
    ("task", "patient", "controller", "trials"),
    [("table_to_mouth", "P01", "fasf_aan", 2), ("circle_tracking", "S01", "motion_trend", 2)],
)
def test_the_sink_gets_every_sample_of_every_trial(
    task: str, patient: str, controller: str, trials: int
) -> None:
    got: dict[int, list[np.ndarray]] = {}

    def sink(trial: int, block: dict[str, np.ndarray]) -> bool:
        got.setdefault(trial, []).append(block["t"])
        return True

    r = run_protocol(task, patient, controller, trials=trials, seed=0, hooks=LoopHooks(sink=sink))
    assert r.status == "completed"
    assert sorted(got) == [t.index for t in r.trials]
    for t in r.trials:  # the blocks, joined, start with the trial's own signal: none held back
        joined = np.concatenate(got[t.index])
        own = t.signals["t"]
        np.testing.assert_array_equal(joined[: own.size], own)
        if task == "circle_tracking":  # laps follow each other: exactly the lap
            assert joined.size == own.size
        else:  # the exoskeleton streams the rest after a trial under that trial too
            assert joined.size > own.size


@pytest.mark.parametrize(
    ("task", "patient", "controller"),
    [("table_to_mouth", "P07", "fasf_aan"), ("circle_tracking", "S01", "motion_trend")],
)
def test_a_session_player_keeps_no_trials_signals_and_gets_the_same_results(
    task: str, patient: str, controller: str
) -> None:
    """``keep_signals=False`` (a device worker): every trial handed on and kept without its
    whole signals (the sink had them), with the same results and the same samples."""
    blocks: dict[bool, list[np.ndarray]] = {True: [], False: []}
    handed: list[TrialRecord] = []
    runs = {}
    for keep in (True, False):
        hooks = LoopHooks(
            sink=lambda k, b, keep=keep: (
                blocks[keep].append(b["tau_ref" if "tau_ref" in b else "t"]) or True
            ),
            on_trial=handed.append if not keep else None,
            keep_signals=keep,
        )
        runs[keep] = run_protocol(task, patient, controller, trials=3, seed=4, hooks=hooks)
    kept, lean = runs[True], runs[False]
    assert [t.measures() for t in lean.trials] == [t.measures() for t in kept.trials]
    assert all(t.signals for t in kept.trials)
    assert not any(t.signals for t in lean.trials) and not any(t.signals for t in handed)
    assert [t.index for t in handed] == [t.index for t in kept.trials]
    np.testing.assert_array_equal(np.concatenate(blocks[False]), np.concatenate(blocks[True]))


@pytest.mark.parametrize(
    ("fault", "reason"),
    [
        (Fault(FaultKind.NAN, "elbow_torque", 1.0, 1.1), "non_finite_sensor"),
        (Fault(FaultKind.SPIKE, "elbow_torque", 1.0, 1.1, magnitude=80.0), "sensor_out_of_range"),
        (Fault(FaultKind.DROPOUT, "all", 1.0), "sensor_stale"),
        (Fault(FaultKind.FROZEN, "elbow_torque", 1.0), "sensor_frozen"),
        (Fault(FaultKind.NAN, "elbow_angle", 1.5, 1.6), "non_finite_sensor"),
    ],
)
def test_sensor_faults_cause_a_protective_stop(fault: Fault, reason: str) -> None:
    r = run_protocol(
        "table_to_mouth", "P07", "fasf_aan", trials=2, seed=0, faults=FaultInjector([fault])
    )
    assert r.status == "protective_stop"
    assert (r.stop_reason or "").startswith(reason)
    assert r.sim_time_s < fault.t_start + 0.5


def test_bad_requests_are_refused_with_a_message() -> None:
    with pytest.raises(ProtocolError, match=r"unknown parameter.*tau_0"):
        run_protocol("table_to_mouth", "P01", "fasf_aan", tau_0=3.0)
    with pytest.raises(ProtocolError, match="tau0 must be a finite number"):
        run_protocol("table_to_mouth", "P01", "fasf_aan", tau0=math.nan)
    with pytest.raises(ProtocolError, match="does not run"):
        run_protocol("circle_tracking", "S01", "fasf_aan")
    with pytest.raises(ProtocolError, match="unknown virtual patient"):
        run_protocol("table_to_mouth", "P99", "fasf_aan")
    with pytest.raises(ProtocolError, match="onset"):
        run_protocol("table_to_mouth", "P01", "fasf_aan", onset="sometimes")
    with pytest.raises(ProtocolError, match="trials"):
        run_protocol("table_to_mouth", "P01", "fasf_aan", trials=0)
