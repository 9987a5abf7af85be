"""Population studies: the seeded population, the study's files, a killed run resumed, and the Ray
engine (a local Ray and a real two-node cluster) row for row the same as the local engine."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from backend.sim.cohort import RATING, TABLE_7, seed1
from backend.sim.population import POST_STROKE, draw_patient, population, reference_rating
from backend.studies.population import read_trials, run_study
from backend.studies.population_spec import StudyError, StudySpec, SweepAxis

CLI = [sys.executable, "-m", "backend.cli"]
#: a small study: three patients (ratings 3, 0 and 1 with seed 1), two trials, both controllers
SMALL = [
    "--n",
    "3",
    "--trials",
    "2",
    "--tasks",
    "table_to_mouth",
    "--controllers",
    "fasf_aan,ranked",
    "--seed",
    "1",
]


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, "study", "population", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


# -- the population -------------------------------------------------------------------------------


def test_the_same_seed_gives_the_same_patients_and_a_smaller_population_is_a_prefix() -> None:
    a = population(30, seed=7)
    assert a == population(30, seed=7)
    assert population(10, seed=7) == a[:10]
    assert population(30, seed=8) != a
    assert [m.patient.id for m in a[:3]] == ["V0001", "V0002", "V0003"]
    assert draw_patient(7, 29) == a[29]


def test_the_population_follows_table_7_and_its_documented_spread() -> None:
    members = population(800, seed=0)
    ages = np.array([m.patient.age for m in members], dtype=float)
    weights = np.array([m.patient.weight_kg for m in members])
    heights = np.array([m.patient.height_m for m in members])
    t7 = np.array([(a, w) for _, a, w in TABLE_7], dtype=float)
    assert abs(ages.mean() - t7[:, 0].mean()) < 3.0
    assert abs(weights.mean() - t7[:, 1].mean()) < 4.0
    # the ranges trim the tails a little: the spread is Table 7's, a bit narrower
    assert 0.75 * t7[:, 0].std(ddof=1) < ages.std() < 1.05 * t7[:, 0].std(ddof=1)
    assert 0.75 * t7[:, 1].std(ddof=1) < weights.std() < 1.05 * t7[:, 1].std(ddof=1)
    assert np.corrcoef(ages, weights)[0, 1] < -0.15  # Table 7's -0.36, narrowed by the ranges
    assert ages.min() >= 25 and ages.max() <= 85
    assert weights.min() >= 50 and weights.max() <= 125
    assert heights.min() >= 1.50 and heights.max() <= 1.95
    counts = np.bincount([m.patient.clinical_rating for m in members], minlength=4) / len(members)
    assert np.allclose(counts, POST_STROKE.class_weights, atol=0.05)
    for m in members:
        assert m.patient.clinical_rating == reference_rating(m.level)
        assert 0.0 <= m.level <= 3.0
    # a stronger class is stronger, and faster, on the whole (the spread within a level is small)
    by = {r: [m.patient for m in members if m.patient.clinical_rating == r] for r in range(4)}
    strength = [np.median([p.strength_nm / p.weight_kg for p in by[r]]) for r in range(4)]
    pace = [np.median([p.movement_time_s for p in by[r]]) for r in range(4)]
    assert strength == sorted(strength)
    assert pace == sorted(pace, reverse=True)


def test_within_a_level_a_stronger_patient_is_also_faster() -> None:
    """The documented correlation of the strength and movement-time factors (-0.5), read back
    from patients at the scale's ends (level 0 or 3 exactly, where the clip puts many)."""
    from backend.sim.cohort import CLASSES, age_slowing
    from backend.sim.models.exoskeleton import holding_torque_nm

    members = [m for m in population(3000, seed=2) if m.level in (0.0, 3.0)]
    assert len(members) > 300
    log_s, log_t = [], []
    for m in members:
        p, c = m.patient, CLASSES[int(m.level)]
        slow = age_slowing(p.age)
        log_s.append(
            math.log(p.strength_nm / (c["strength"] * holding_torque_nm(p.weight_kg, p.height_m)))
        )
        log_t.append(math.log(p.movement_time_s / (c["movement_time_s"] * slow)))
    assert np.corrcoef(log_s, log_t)[0, 1] == pytest.approx(POST_STROKE.strength_time_corr, abs=0.1)
    assert np.std(log_s) == pytest.approx(POST_STROKE.strength_time_log_sd, rel=0.15)


def test_the_reference_rating_is_the_cohorts_rule() -> None:
    for p in seed1():
        assert reference_rating(float(RATING[int(p.id[1:])])) == p.clinical_rating
    assert [reference_rating(x) for x in (0.0, 0.49, 0.5, 1.5, 2.49, 3.0)] == [0, 0, 1, 2, 2, 3]
    for bad in (-0.1, 3.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="level"):
            reference_rating(bad)


# -- what a study refuses -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("tau0", "NAME=V1"),
        ("=1,2", "NAME=V1"),
        ("tau0=1,x", "not a number"),
        ("tau0=1,nan", "finite"),
        ("tau0=1,1", "twice"),
    ],
)
def test_a_bad_sweep_is_refused_in_words(text: str, message: str) -> None:
    with pytest.raises(StudyError, match=message):
        SweepAxis.parse(text)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"n": 0}, "--n"),
        ({"tasks": ("circle_tracking",)}, "exoskeleton"),
        ({"tasks": ("juggling",)}, "unknown task"),
        ({"controllers": ("pid",)}, "pid"),
        ({"sweep": (SweepAxis("tau0", (3.5, 99.0)),)}, "tau0"),
        ({"sweep": (SweepAxis("volume", (1.0,)),)}, "volume"),
        ({"tasks": ("pick_and_place", "pick_and_place")}, "twice"),
    ],
)
def test_a_study_that_cannot_run_is_refused_before_anything_runs(
    changes: dict[str, object], message: str, tmp_path: Path
) -> None:
    fields: dict[str, object] = {
        "n": 2,
        "seed": 0,
        "tasks": ("pick_and_place",),
        "controllers": ("fasf_aan",),
    }
    fields.update(changes)
    spec = StudySpec(**fields)  # type: ignore[arg-type]
    with pytest.raises(StudyError, match=message):
        run_study(spec, tmp_path / "out", quiet=True)
    assert not (tmp_path / "out").exists()


def test_the_cli_says_what_is_wrong_in_one_line(tmp_path: Path) -> None:
    r = _cli("--n", "2", "--sweep", "tau0=2.5,40", "--out", str(tmp_path / "x"))
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and "tau0" in r.stderr
    assert len(r.stderr) < 400
    r = _cli("--n", "-3", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "at least 1" in r.stderr


# -- a run, its files, and a killed run resumed ---------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small study, run once without a stop on the local engine."""
    out = tmp_path_factory.mktemp("population") / "ref"
    r = _cli(*SMALL, "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def test_a_study_writes_the_trials_with_the_apis_names_a_summary_a_report_and_figures(
    reference: Path,
) -> None:
    from backend.api.routes.trials import TRIAL_MODELS

    trials = read_trials(reference)
    assert trials.num_rows == 3 * 2 * 2  # patients x controllers x trials
    api = set(TRIAL_MODELS["exoskeleton"].model_fields) - {"id", "session_id"}
    assert api <= set(trials.column_names)
    rows = trials.to_pylist()
    assert {r["controller"] for r in rows} == {"fasf_aan", "ranked"}
    assert {r["kind"] for r in rows if r["index"] == 1} == {"evaluation"}
    assert all(r["device"] == "exoskeleton" and 0.0 <= r["fa"] <= 4.0 for r in rows)
    # common random numbers: one patient's controllers share the seed and the unassisted trial
    for pid in ("V0001", "V0002", "V0003"):
        first = [r for r in rows if r["patient"] == pid and r["index"] == 1]
        assert len({r["seed"] for r in first}) == 1
        assert len({r["fa"] for r in first}) == 1
    patients = pq.read_table(reference / "patients.parquet").to_pylist()
    assert [p["id"] for p in patients] == ["V0001", "V0002", "V0003"]
    assert [p["clinical_rating"] for p in patients] == [
        r["rating"] for r in rows if r["index"] == 1
    ][::2]
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["patients"] == 3 and summary["protocols"] == 6
    cond = summary["conditions"][0]
    for key in (
        "evaluation_fa_by_rating",
        "fa_by_rating",
        "torque_pct_by_rating",
        "alternating_fraction",
    ):
        assert key in cond
    comp = summary["controller_comparison"]
    assert {c["measure"] for c in comp} == {
        "mean_fa",
        "torque_pct",
        "torque_nm",
        "completed_share",
        "mean_time_s",
    }
    for c in comp:
        if c["n"] >= 3 and math.isfinite(c["ci_low"]):
            assert c["ci_low"] <= c["mean"] <= c["ci_high"]
    report = (reference / "report.md").read_text()
    for heading in (
        "## Functional ability and assistance by rating",
        "## Controller against controller",
        "## Patients who alternate",
    ):
        assert heading in report
    for fig in summary["figures"]:
        assert (reference / fig).stat().st_size > 5000


def test_a_finished_study_is_not_overwritten_and_resuming_it_runs_nothing(
    reference: Path, tmp_path: Path
) -> None:
    r = _cli(*SMALL, "--out", str(reference), "--quiet")
    assert r.returncode == 2 and "--resume" in r.stderr
    r = _cli(*SMALL, "--out", str(reference), "--quiet", "--resume")
    assert r.returncode == 0 and "0 protocols run, 6 already done" in r.stdout
    other = [*SMALL[:-1], "2"]  # another seed
    r = _cli(*other, "--out", str(reference), "--quiet", "--resume")
    assert r.returncode == 2 and "other settings" in r.stderr
    (tmp_path / "stray.txt").write_text("x")
    r = _cli(*SMALL, "--out", str(tmp_path), "--quiet")
    assert r.returncode == 2 and "not empty" in r.stderr


def test_a_run_killed_half_way_resumes_where_it_stopped(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            *CLI,
            "study",
            "population",
            *SMALL,
            "--out",
            str(out),
            "--quiet",
            "--save-every",
            "0",
            "--workers",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not list(out.glob("trials/*.parquet")):  # the first protocol is on disk
            assert proc.poll() is None, "the run ended before it was killed"
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    saved = {r["protocol_id"] for r in read_trials(out).to_pylist()}
    assert 1 <= len(saved) < 6
    r = _cli(*SMALL, "--out", str(out), "--quiet", "--resume")
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"{6 - len(saved)} protocols run, {len(saved)} already done" in r.stdout
    assert read_trials(out).equals(read_trials(reference))


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads Linux's /proc")
def test_a_coordinator_killed_alone_takes_its_workers_with_it_and_resume_goes_on(
    reference: Path, tmp_path: Path
) -> None:
    """kill -9 of the run alone (not its process group): its two workers end within 3 s, and
    ``--resume`` continues at once (no "another run is writing") to the reference's rows."""
    out = tmp_path / "orphaned"
    proc = subprocess.Popen(
        [*CLI, "study", "population", *SMALL, "--out", str(out), "--quiet", "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        workers: list[int] = []
        while len(workers) < 2:  # both workers started (a multiprocessing helper may be a third)
            assert proc.poll() is None, "the run ended before it was killed"
            assert time.monotonic() < deadline
            time.sleep(0.1)
            workers = _children(proc.pid)
        time.sleep(1.0)  # at work on their protocols
        assert proc.poll() is None, "the run ended before it was killed"
        proc.kill()
        proc.wait()
        gone_by = time.monotonic() + 3.0
        while any(_alive(w) for w in workers) and time.monotonic() < gone_by:
            time.sleep(0.05)
        assert not [w for w in workers if _alive(w)], "workers outlived their run"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    r = _cli(*SMALL, "--out", str(out), "--quiet", "--resume")
    assert r.returncode == 0, r.stderr[-2000:]
    assert read_trials(out).equals(read_trials(reference))


def test_a_sweep_on_both_tasks_has_its_columns_its_effect_and_its_figure(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    r = _cli(
        "--n", "1", "--trials", "2", "--tasks", "pick_and_place,table_to_mouth",
        "--controllers", "fasf_aan", "--sweep", "tau0=2.5,3.5", "--seed", "1",
        "--out", str(out), "--quiet",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    rows = read_trials(out).to_pylist()
    assert len(rows) == 2 * 2 * 2
    assert {(r["task"], r["tau0"], r["sweep_point"]) for r in rows} == {
        (t, v, f"tau0={v!r}") for t in ("pick_and_place", "table_to_mouth") for v in (2.5, 3.5)
    }
    # a protocol at the sweep point really ran with it: the envelope's limit is tau0
    for row in rows:
        assert row["peak_torque_nm"] <= row["tau0"] + 1e-9
    summary = json.loads((out / "summary.json").read_text())
    effect = summary["sweep_effect"]
    assert {(e["task"], e["value"]) for e in effect} == {
        (t, v) for t in ("pick_and_place", "table_to_mouth") for v in (2.5, 3.5)
    }
    assert all(e["difference_from_first"] is None for e in effect if e["value"] == 2.5)
    assert all(e["difference_from_first"]["n"] == 1 for e in effect if e["value"] == 3.5)
    assert "sweep.png" in summary["figures"] and (out / "sweep.png").stat().st_size > 5000
    assert "## The sweep's effect" in (out / "report.md").read_text()
    assert "NaN" not in (out / "summary.json").read_text()


# -- Ray ------------------------------------------------------------------------------------------


def test_the_local_engine_needs_no_ray_and_the_ray_engine_says_how_to_get_it(
    tmp_path: Path,
) -> None:
    """Ray made unimportable, as on an install without the extra."""
    prog = (
        "import sys; sys.modules['ray'] = None; from backend.cli import main; "
        "sys.exit(main(sys.argv[1:]))"
    )
    base = [
        "study",
        "population",
        "--n",
        "1",
        "--trials",
        "1",
        "--tasks",
        "table_to_mouth",
        "--controllers",
        "fasf_aan",
        "--quiet",
    ]
    r = subprocess.run(
        [sys.executable, "-c", prog, *base, "--out", str(tmp_path / "a")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert read_trials(tmp_path / "a").num_rows == 1
    r = subprocess.run(
        [sys.executable, "-c", prog, *base, "--out", str(tmp_path / "b"), "--engine", "ray"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2 and "--extra ray" in r.stderr
    assert not (tmp_path / "b").exists()  # refused before anything was written


def test_the_ray_engine_gives_the_local_engines_rows(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    r = _cli(*SMALL, "--out", str(out), "--quiet", "--engine", "ray")
    assert r.returncode == 0, r.stderr[-2000:]
    assert read_trials(out).equals(read_trials(reference))
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run["engine"] == "ray" and run["extra"]["ray_nodes"] == 1


def test_a_real_two_node_ray_cluster_gives_the_local_engines_rows(
    reference: Path, tmp_path: Path
) -> None:
    """``ray start --head`` and a second ``ray start --address`` on this machine, one CPU each
    (bench/ray_nodes.py): the protocols run on both nodes, and the rows are the local engine's."""
    from bench.ray_nodes import local_cluster

    out = tmp_path / "cluster"
    with local_cluster(nodes=2):
        # "auto": the cluster `ray start` made on this machine
        r = _cli(*SMALL, "--out", str(out), "--quiet", "--engine", "ray", "--address", "auto")
    assert r.returncode == 0, r.stderr[-2000:]
    assert read_trials(out).equals(read_trials(reference))
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run["extra"]["ray_nodes"] == 2
    per_node = run["extra"]["protocols_per_node"]
    assert len(per_node) == 2 and sum(per_node.values()) == 6


def test_one_run_at_a_time_writes_into_a_study_and_a_file_is_no_folder(tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / "busy"
    out.mkdir()
    with (out / ".lock").open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a run under way holds it
        r = _cli(*SMALL, "--out", str(out), "--quiet")
    assert r.returncode == 2 and "another run" in r.stderr
    assert [p.name for p in out.iterdir()] == [".lock"]
    (tmp_path / "file").write_text("x")
    r = _cli(*SMALL, "--out", str(tmp_path / "file"), "--quiet")
    assert r.returncode == 2 and "not a folder" in r.stderr


def _protocol_rows(kinds_fa: list[tuple[str, float]]) -> list[dict[str, Any]]:
    return [
        {
            "index": i,
            "kind": kind,
            "fa": fa,
            "completed": fa >= 2.0,
            "completion_time_s": 5.0,
            "torque_pct": 40.0,
            "mean_torque_nm": 1.0,
            "patient_index": 1,
            "rating": 0,
            "level": 0.2,
            "task": "table_to_mouth",
            "controller": "fasf_aan",
            "sweep_point": "",
            "protocol_status": "completed",
        }
        for i, (kind, fa) in enumerate(kinds_fa, start=1)
    ]


def test_alternation_counts_only_patients_with_enough_assisted_trials_to_show_it() -> None:
    from backend.studies.population_stats import figures_of

    swing = [("evaluation", 0.0), ("assisted", 0.0), ("assisted", 3.0), ("assisted", 0.0)]
    steady = [("evaluation", 0.0), ("assisted", 2.0), ("assisted", 2.1), ("assisted", 2.0)]
    assert figures_of(_protocol_rows(swing), ()).alternates == 1.0
    assert figures_of(_protocol_rows(steady), ()).alternates == 0.0
    # one or two assisted trials cannot swing twice: not counted (was counted as "no")
    for short in (swing[:1], swing[:2], swing[:3]):
        assert math.isnan(figures_of(_protocol_rows(short), ()).alternates)


def test_a_study_of_one_trial_a_protocol_says_it_has_no_assisted_trials(tmp_path: Path) -> None:
    out = tmp_path / "one"
    r = _cli(
        *("--n", "2", "--trials", "1", "--tasks", "table_to_mouth", "--controllers", "fasf_aan"),
        *("--seed", "1", "--out", str(out), "--quiet"),
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    cond = summary["conditions"][0]
    assert cond["alternating_fraction"]["n"] == 0 and cond["alternating_fraction"]["mean"] is None
    assert all(d["n"] == 0 for d in cond["alternating_fraction_by_rating"].values())
    assert sum(d["n"] for d in cond["evaluation_fa_by_rating"].values()) == 2
    report = (out / "report.md").read_text()
    alternation = report.split("## Patients who alternate")[1]
    row = next(line for line in alternation.splitlines() if line.startswith("| Table to mouth"))
    assert [c.strip() for c in row.strip("|").split("|")][3:] == ["-"] * 4  # ratings 0-3
    for fig in summary["figures"]:
        assert (out / fig).stat().st_size > 5000
