"""Population studies: every (patient, task, controller, sweep point) protocol on N patients.

``reachassist study population --n N --tasks ... --controllers ... [--sweep tau0=2.5,3.5]
--seed S --out DIR [--engine local|ray] [--address ADDR] [--resume]``

The study's layout in DIR:

``study.json``     what was asked (the :class:`StudySpec`) and the model and controller versions;
                   ``--resume`` refuses a DIR whose study differs
``patients.parquet``  the population: id, level, reference rating and every model parameter
``trials/``        the results, a Parquet dataset of one row per trial with the API's field names
                   and units (``GET /trials/{id}``) and the protocol's own columns; each part
                   file holds whole protocols and appears at once (written aside, then renamed),
                   so a run stopped at any moment leaves only whole protocols, and ``--resume``
                   runs the ones missing
``summary.json``, ``report.md``, ``*.png``  written at the end (``population_report``)

The simulation seed of a protocol depends on the study's seed, the patient and the task only, so
the controllers and the sweep points of one patient meet the same sensor noise and the same
patient (common random numbers: their differences are the controllers', paired by patient).
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import itertools
import json
import logging
import math
import os
import resource
import sys
import time
from collections.abc import Generator, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from backend.devices.registry import device_of_task
from backend.sim.population import (
    POPULATION_VERSION,
    POST_STROKE,
    draw_patient,
    population,
)
from backend.studies.population_spec import (
    PATIENTS_FILE,
    STUDY_FILE,
    TRIALS_DIR,
    Engine,
    Point,
    RunStats,
    StudyError,
    StudySpec,
    one_line,
    point_label,
)
from backend.studies.workers import study_pool
from backend.vocabulary.declare import measures_of, python_type

#: worker processes of one run, at most
MAX_WORKERS = 256
#: results are written at least this often (protocols, seconds): a stop loses no more
FLUSH_PROTOCOLS = 32
FLUSH_SECONDS = 15.0


@dataclass(frozen=True)
class ProtocolJob:
    """One protocol of a study: all a worker needs to run it, on any machine."""

    protocol_id: str
    population_seed: int
    patient_index: int
    task: str
    controller: str
    point: Point
    trials: int | None
    sim_seed: int


def sim_seed(study_seed: int, patient_index: int, task: str) -> int:
    """The simulation seed of a protocol: the same for every controller and sweep point of one
    patient and task (common random numbers)."""
    digest = hashlib.blake2b(
        f"{study_seed}|{patient_index}|{task}".encode(), digest_size=4
    ).digest()
    return int.from_bytes(digest, "big") & 0x7FFFFFFF


def protocol_id(patient_id: str, task: str, controller: str, point: Point) -> str:
    return "|".join((patient_id, task, controller, point_label(point) or "-"))


def jobs(spec: StudySpec) -> Iterator[ProtocolJob]:
    """The study's protocols, patient by patient (a stopped run has whole patients done)."""
    points = spec.points()
    for i in range(spec.n):
        pid = f"V{i + 1:04d}"
        for task in spec.tasks:
            seed = sim_seed(spec.seed, i, task)
            for controller in spec.controllers:
                for point in points:
                    yield ProtocolJob(
                        protocol_id(pid, task, controller, point),
                        spec.seed,
                        i,
                        task,
                        controller,
                        point,
                        spec.trials,
                        seed,
                    )


# -- the rows -------------------------------------------------------------------------------------

_ARROW = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}
#: the API's common trial fields (``TrialBase``) this dataset carries, in its names and units
_API_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("device", pa.string()),
    ("t_start_s", pa.float64()),
    ("controller", pa.string()),
    ("controller_version", pa.string()),
    ("params_hash", pa.string()),
    ("sim_model_version", pa.string()),
    ("seed", pa.int64()),
)
_PROTOCOL_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("protocol_id", pa.string()),
    ("patient", pa.string()),
    ("patient_index", pa.int64()),
    ("level", pa.float64()),
    ("rating", pa.int64()),
    ("task", pa.string()),
    ("sweep_point", pa.string()),
    ("protocol_status", pa.string()),
    ("population", pa.string()),
)


def trial_schema(spec: StudySpec) -> pa.Schema:
    """The trial rows' schema: the protocol's columns, each swept parameter (its device name),
    the API's trial fields and the exoskeleton's measures (``GET /trials/{id}``)."""
    result = device_of_task(spec.tasks[0]).result
    cols = [*_PROTOCOL_COLUMNS]
    cols += [(a.name, pa.float64()) for a in spec.sweep]
    cols += [*_API_COLUMNS]
    cols += [(m.name, _ARROW[python_type(m)]) for m in measures_of(result)]
    return pa.schema(cols)


def run_one(job: ProtocolJob) -> list[dict[str, Any]]:
    """Run one protocol (in a worker process, local or on a Ray node): its trials as rows."""
    from backend.devices.play import run_protocol

    member = draw_patient(job.population_seed, job.patient_index)
    vp = member.patient
    params: dict[str, Any] = dict(job.point)
    r = run_protocol(job.task, vp, job.controller, trials=job.trials, seed=job.sim_seed, **params)
    prov = r.provenance
    base: dict[str, Any] = {
        "protocol_id": job.protocol_id,
        "patient": vp.id,
        "patient_index": job.patient_index,
        "level": member.level,
        "rating": vp.clinical_rating,
        "task": job.task,
        "sweep_point": point_label(job.point),
        "protocol_status": r.status,
        "population": population_fingerprint(),
        **dict(job.point),
        "device": r.device,
        "controller": r.controller,
        "controller_version": prov["controller_version"],
        "params_hash": prov["params_hash"],
        "sim_model_version": prov["sim_model_version"],
        "seed": r.seed,
    }
    return [{**base, "t_start_s": t.t_start, **t.measures()} for t in r.trials]


# -- the store ------------------------------------------------------------------------------------


@dataclass
class ResultStore:
    """The study's Parquet dataset under ``DIR/trials``: whole protocols per part file."""

    root: Path
    schema: pa.Schema
    flush_protocols: int = FLUSH_PROTOCOLS
    flush_seconds: float = FLUSH_SECONDS
    _rows: list[dict[str, Any]] = field(default_factory=list)
    _pending: int = 0
    _last: float = field(default_factory=time.monotonic)
    _parts: int = 0

    @property
    def trials_dir(self) -> Path:
        return self.root / TRIALS_DIR

    def done(self) -> set[str]:
        """The protocols whose rows are on disk (a leftover ``.tmp`` is removed: not whole)."""
        self.trials_dir.mkdir(parents=True, exist_ok=True)
        for tmp in self.trials_dir.glob("*.tmp"):
            tmp.unlink()
        out: set[str] = set()
        for part in sorted(self.trials_dir.glob("*.parquet")):
            col = pq.read_table(part, columns=["protocol_id"]).column("protocol_id")
            out.update(col.to_pylist())
        return out

    def add(self, rows: list[dict[str, Any]]) -> None:
        self._rows.extend(rows)
        self._pending += 1
        if (
            self._pending >= self.flush_protocols
            or time.monotonic() - self._last >= self.flush_seconds
        ):
            self.flush()

    def flush(self) -> None:
        self._last = time.monotonic()
        if not self._pending:
            return
        rows, self._rows, self._pending = self._rows, [], 0  # never written twice
        table = pa.Table.from_pylist(rows, schema=self.schema)
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{self._parts:05d}"
        tmp = self.trials_dir / f"{name}.tmp"
        pq.write_table(table, tmp, compression="zstd")
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, self.trials_dir / f"{name}.parquet")
        self._parts += 1


def read_trials(out: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """The study's trial rows (all parts), sorted by protocol and trial (engine-independent)."""
    parts = sorted((out / TRIALS_DIR).glob("*.parquet"))
    if not parts:
        raise StudyError(f"{out} holds no trial results")
    table = pa.concat_tables(
        [pq.read_table(p, columns=list(columns) if columns else None) for p in parts]
    )
    keys = [
        k
        for k in ("patient_index", "task", "controller", "sweep_point", "index")
        if k in table.column_names
    ]
    return table.sort_by([(k, "ascending") for k in keys])


# -- the engines ----------------------------------------------------------------------------------


Rows = list[dict[str, Any]]


def _local(jobs_: Iterable[ProtocolJob], workers: int) -> Generator[Rows, None, None]:
    """One process a core; at most two protocols a worker in flight (memory stays flat)."""
    it = iter(jobs_)
    if workers == 1:
        for job in it:
            yield run_one(job)
        return
    pool = study_pool(workers)
    finished_all = False
    try:
        running: set[Future[Rows]] = set()
        for job in itertools.islice(it, 2 * workers):
            running.add(pool.submit(run_one, job))
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                yield fut.result()
                nxt = next(it, None)
                if nxt is not None:
                    running.add(pool.submit(run_one, nxt))
        finished_all = True
    finally:
        # on a stop (Ctrl-C, an error) the protocols under way are dropped: --resume reruns them;
        # at the end the workers are waited for (their peak memory is then on record)
        pool.shutdown(wait=finished_all, cancel_futures=not finished_all)


@contextlib.contextmanager
def _ray_session(address: str | None, stats: dict[str, Any]) -> Iterator[Any]:
    """Ray, started (no address: a new local Ray for this run, never a cluster found on the
    machine) or joined (``auto``, ``HOST:PORT``) before anything is written; shut down after."""
    ray = _import_ray()
    started_here = not ray.is_initialized()
    t0 = time.perf_counter()
    if started_here:
        try:
            ray.init(
                address=address or "local",
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
            )
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            where = f"the Ray cluster at {address}" if address else "a local Ray"
            raise StudyError(f"could not start or join {where}: {one_line(exc)}") from None
    stats["ray_init_s"] = time.perf_counter() - t0  # starting or joining Ray (in the wall time)
    try:
        nodes: list[dict[str, Any]] = ray.nodes()
        stats["ray_nodes"] = len([n for n in nodes if n.get("Alive")])
        stats["ray_cpus"] = max(1, int(ray.cluster_resources().get("CPU", 1)))
        yield ray
    finally:
        if started_here:
            ray.shutdown()


def _ray(
    ray: Any, jobs_: Iterable[ProtocolJob], stats: dict[str, Any]
) -> Generator[Rows, None, None]:
    """The same protocols as Ray tasks (one CPU each), two a CPU of the cluster in flight."""
    remote = ray.remote(num_cpus=1)(_run_on_node)
    it = iter(jobs_)
    running = [remote.remote(job) for job in itertools.islice(it, 2 * stats["ray_cpus"])]
    per_node: dict[str, int] = {}
    try:
        while running:
            finished, running = ray.wait(running, num_returns=1)
            for ref in finished:
                node, rows = ray.get(ref)
                per_node[node] = per_node.get(node, 0) + 1
                stats["protocols_per_node"] = per_node
                yield rows
                nxt = next(it, None)
                if nxt is not None:
                    running.append(remote.remote(nxt))
    finally:
        for ref in running:  # a stop: what is under way is dropped (--resume reruns it)
            ray.cancel(ref, force=True)


def _import_ray() -> Any:
    # Ray's "uv run" hook (on by default when a parent process is `uv run`, as in `make test`)
    # would package this folder and start every worker through `uv run` again: workers that
    # fail to start, and source uploaded to the cluster. The workers are the same venv's
    # Python on every node (docs/operations.md); an operator may still set the variable to 1.
    os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")
    try:
        import ray
    except ImportError:
        raise StudyError(
            "--engine ray needs Ray: install the optional extra (uv sync --extra ray, or "
            "pip install 'reachassist[ray]')"
        ) from None
    return ray


def _run_on_node(job: ProtocolJob) -> tuple[str, list[dict[str, Any]]]:
    import ray

    return ray.get_runtime_context().get_node_id(), run_one(job)


# -- the study ------------------------------------------------------------------------------------


@functools.cache
def population_fingerprint() -> str:
    """The sampler's version and its distribution's figures, hashed: two studies with the same
    fingerprint and seed have the same patients."""
    blob = json.dumps({"version": POPULATION_VERSION, **asdict(POST_STROKE)}, sort_keys=True)
    return f"{POPULATION_VERSION}:{hashlib.sha256(blob.encode()).hexdigest()[:16]}"


def _versions(spec: StudySpec) -> dict[str, Any]:
    dev = device_of_task(spec.tasks[0])
    return {
        "population": population_fingerprint(),
        "sim_model_version": dev.model_version,
        "controller_versions": {c: dev.controller(c).version for c in spec.controllers},
    }


def prepare(spec: StudySpec, out: Path, *, resume: bool) -> None:
    """Check DIR against the (checked) study; write ``study.json`` and ``patients.parquet`` for
    a new one."""
    study_file = out / STUDY_FILE
    asked = {"spec": spec.to_json(), **_versions(spec)}
    if study_file.exists():
        try:
            held = json.loads(study_file.read_text())
        except (OSError, ValueError):
            raise StudyError(f"{study_file} is not a study file; use another --out") from None
        if not resume:
            raise StudyError(
                f"{out} already holds a study: add --resume to continue it, or give another --out"
            )
        if held != asked:
            raise StudyError(
                f"{out} holds a study with other settings or model versions; --resume needs "
                "the same --n, --tasks, --controllers, --sweep, --seed and code, or another --out"
            )
        return
    if any(p.name != LOCK_FILE for p in out.iterdir()):
        raise StudyError(f"{out} is not empty and holds no study; give an empty or new --out")
    members = population(spec.n, spec.seed)
    rows = [{"index": i, "level": m.level, **m.patient.to_dict()} for i, m in enumerate(members)]
    pq.write_table(pa.Table.from_pylist(rows), out / PATIENTS_FILE, compression="zstd")
    study_file.write_text(json.dumps(asked, indent=2) + "\n")


LOCK_FILE = ".lock"


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Only one run writes into a study's folder at a time (an advisory lock on ``.lock``)."""
    with (out / LOCK_FILE).open("a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StudyError(f"another run is writing into {out}; wait for it or stop it") from None
        yield


def _peak_rss_mb(who: int) -> float:
    """The peak resident memory of this process (or of its largest waited-for child), MB."""
    return resource.getrusage(who).ru_maxrss / 1024.0  # Linux: KiB


def run_study(
    spec: StudySpec,
    out: Path,
    *,
    engine: Engine = "local",
    address: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    quiet: bool = False,
    report: bool = True,
    save_every_s: float = FLUSH_SECONDS,
) -> RunStats:
    """Run (or resume) the study into ``out``; write the summary, report and figures at the end."""
    if not (math.isfinite(save_every_s) and 0.0 <= save_every_s <= 3600.0):
        raise StudyError(f"--save-every must be from 0 to 3600 s, got {save_every_s!r}")
    spec.check()  # before anything is written
    if engine != "ray" and address is not None:
        raise StudyError("--address is for --engine ray")
    if not 1 <= (workers or 1) <= MAX_WORKERS:
        raise StudyError(f"--workers must be from 1 to {MAX_WORKERS}, got {workers}")
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out} is a file, not a folder")
    extra: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:
        ray = stack.enter_context(_ray_session(address, extra)) if engine == "ray" else None
        out.mkdir(parents=True, exist_ok=True)
        stack.enter_context(_exclusive(out))
        stats = _run_locked(spec, out, engine, ray, workers, resume, quiet, save_every_s, extra)
        if report:
            from backend.studies.population_report import write_report

            write_report(spec, out, stats)
    return stats


def _run_locked(
    spec: StudySpec,
    out: Path,
    engine: Engine,
    ray: Any,
    workers: int | None,
    resume: bool,
    quiet: bool,
    save_every_s: float,
    extra: dict[str, Any],
) -> RunStats:
    """The run itself, with DIR held and Ray (if asked) up."""
    from tqdm import tqdm

    prepare(spec, out, resume=resume)
    store = ResultStore(out, trial_schema(spec), flush_seconds=save_every_s)
    done = store.done()
    todo = (j for j in jobs(spec) if j.protocol_id not in done)
    stats = RunStats(total=spec.total, skipped=len(done), engine=engine, extra=extra)
    fingerprint = population_fingerprint()
    t0 = time.perf_counter()
    n_workers = workers or max(1, os.cpu_count() or 1)
    results = _local(todo, n_workers) if ray is None else _ray(ray, todo, extra)
    with tqdm(
        total=spec.total,
        initial=len(done),
        desc="protocols",
        unit="protocol",
        file=sys.stderr,
        disable=quiet,
        smoothing=0.05,
    ) as bar:
        try:
            for rows in _checked(results, fingerprint):
                store.add(rows)
                stats.ran += 1
                bar.update(1)
        finally:
            results.close()  # a stop or an error: the workers' protocols under way are dropped
            store.flush()
    stats.wall_s = time.perf_counter() - t0
    extra["peak_rss_mb"] = _peak_rss_mb(resource.RUSAGE_SELF)
    if ray is None and n_workers > 1:
        extra["peak_worker_rss_mb"] = _peak_rss_mb(resource.RUSAGE_CHILDREN)
    return stats


def _checked(results: Iterator[Rows], fingerprint: str) -> Iterator[Rows]:
    """Each protocol's rows, or a StudyError naming what went wrong (a failed protocol, none
    of its trials, patients drawn by another sampler on a node with other code)."""
    while True:
        try:
            rows = next(results)
        except StopIteration:
            return
        except StudyError:
            raise
        except Exception as exc:
            raise StudyError(
                f"a protocol failed ({type(exc).__name__}: {one_line(exc)}); the protocols "
                "finished before it are saved: fix the cause, then --resume"
            ) from exc
        if not rows:
            raise StudyError("a protocol ended without a trial")
        if rows[0]["population"] != fingerprint:
            raise StudyError(
                f"a node drew its patients with another sampler ({rows[0]['population']}, here "
                f"{fingerprint}): every node needs the same ReachAssist version"
            )
        yield rows
