"""Rerun for the service: one recording per session, saved as ``.rrd`` under the data directory
and served live to the SDK's own web viewer through one gRPC server per session.

What rerun-notes.md found on these machines, and what this module does about it:

- a gRPC server on a busy port raises nothing and drops data, and ``port=0`` does not say which
  port it got: ports come from a :class:`PortPool` that checks each one is free before use and
  that it listens afterwards;
- a closed stream leaks threads unless cleaned up: :func:`backend.viz.recording.close_stream`;
- one gRPC server shows every recording on it: one server per session, never shared;
- ``server_memory_limit`` defaults to 1 GiB: set lower (``RERUN_MEMORY_LIMIT``);
- the server reports 0.0.0.0: the browser URL is built from the request's host.

Nothing here runs on the control thread: the session's writer thread feeds the recording with the
blocks it has just stored. A recording that fails is switched off (with the reason shown to the
viewer); it never stops a session.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import rerun as rr

from backend.sim.anthropometry import arm_segments
from backend.sim.cohort import by_id
from backend.sim.tasks import CIRCLE_CENTER, CIRCLE_RADIUS
from backend.viz import recording as viz

log = logging.getLogger(__name__)

#: the shoulder's height above the floor in the exoskeleton scene (table top 0.72 m)
TABLE_TOP_M = 0.72
REPLAY_TTL_S = 600.0


class NoPortError(RuntimeError):
    """Every port of the live-view pool is in use."""


def parse_ports(spec: str) -> range:
    """``"9876-9899"`` -> range(9876, 9900); ``"9876"`` -> one port."""
    lo, _, hi = spec.partition("-")
    first = int(lo)
    last = int(hi) if hi else first
    if not (1024 <= first <= last <= 65535):
        raise ValueError(f"a port range must lie in 1024-65535 and be ordered, got {spec!r}")
    return range(first, last + 1)


def port_is_free(port: int, host: str = "0.0.0.0") -> bool:
    """True when nothing listens on ``port`` (binding it succeeds). SO_REUSEADDR, as the servers
    themselves use, so that connections in TIME_WAIT do not count as busy."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def port_listens(port: int, timeout_s: float = 2.0) -> bool:
    """True once something accepts connections on 127.0.0.1:``port`` (waits up to ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)


class PortPool:
    """The ports the service may give to per-session gRPC servers."""

    def __init__(self, ports: range) -> None:
        self.ports = ports
        self._used: set[int] = set()
        self._lock = threading.Lock()

    def acquire(self) -> int:
        with self._lock:
            for port in self.ports:
                if port not in self._used and port_is_free(port):
                    self._used.add(port)
                    return port
        raise NoPortError(
            f"all {len(self.ports)} live-view ports ({self.ports.start}-{self.ports.stop - 1}) "
            "are in use or taken by other programs"
        )

    def release(self, port: int) -> None:
        with self._lock:
            self._used.discard(port)

    @property
    def in_use(self) -> int:
        return len(self._used)


@dataclass(frozen=True)
class LiveSettings:
    data_dir: Path
    ports: range
    web_port: int
    memory_limit: str = "128MiB"
    cors_origins: tuple[str, ...] = ()
    enabled: bool = True


def recording_path(data_dir: Path, session_id: int) -> Path:
    return data_dir / "recordings" / f"session-{session_id}.rrd"


def geometry_for(task: str, patient_id: str) -> viz.ArmGeometry | viz.CircleGeometry:
    """What the recording draws for a task and a virtual patient."""
    if task == "circle_tracking":
        return viz.CircleGeometry(CIRCLE_CENTER, CIRCLE_RADIUS)
    patient = by_id(patient_id)
    seg = arm_segments(patient.weight_kg, patient.height_m)
    return viz.ArmGeometry(
        seg["upper_arm"].length,
        seg["forearm"].length,
        seg["hand"].length,
        (0.0, 0.0, TABLE_TOP_M + seg["upper_arm"].length),
    )


def start_recording(rec: rr.RecordingStream, geom: viz.ArmGeometry | viz.CircleGeometry) -> None:
    if isinstance(geom, viz.CircleGeometry):
        viz.start_circle_recording(rec, geom)
    else:
        viz.start_exo_recording(rec, geom)


@dataclass
class SessionRecording:
    """One session's Rerun stream: the ``.rrd`` archive and, when a port was free, a live server."""

    session_id: int
    path: Path
    geom: viz.ArmGeometry | viz.CircleGeometry
    port: int | None
    stream: rr.RecordingStream | None = None
    error: str | None = None
    _sent: dict[int, int] = field(default_factory=dict)
    _t_last: dict[int, float] = field(default_factory=dict)

    @property
    def circle(self) -> bool:
        return isinstance(self.geom, viz.CircleGeometry)

    def _guard(self, what: str, fn: Any, *args: Any) -> None:
        if self.stream is None:
            return
        try:
            fn(self.stream, *args)
        except Exception as exc:  # the recording must never stop a session
            self.error = f"the recording failed while logging {what}: {exc}"
            log.warning("session %s: %s", self.session_id, self.error)
            self.close()

    def block(self, trial_index: int, block: dict[str, Any]) -> None:
        offset = self._sent.get(trial_index, 0)
        self._sent[trial_index] = offset + len(block["t"])
        if len(block["t"]):
            self._t_last[trial_index] = float(block["t"][-1])
        if self.circle:
            self._guard("signals", viz.log_circle_block, block, offset)
        else:
            self._guard("signals", viz.log_exo_block, block, offset)

    def event(self, ev: dict[str, Any]) -> None:
        self._guard("an event", viz.log_event, ev)

    def trial(self, index: int, fa: float | None) -> None:
        """A trial's FA, at the time of its last sample."""
        if fa is not None and index in self._t_last:
            self._guard("FA", viz.log_fa, [self._t_last[index]], [fa])

    def close(self) -> None:
        rec, self.stream = self.stream, None
        if rec is not None:
            viz.close_stream(rec)


class LiveViews:
    """Recordings of running sessions, replays of finished ones, and the viewer's web server."""

    def __init__(self, settings: LiveSettings) -> None:
        self.settings = settings
        self.pool = PortPool(settings.ports)
        self._replays: dict[int, tuple[rr.RecordingStream, int, float]] = {}
        self._lock = threading.Lock()

    # -- recordings of running sessions --------------------------------------------------------

    def _grpc_sink(self, port: int) -> rr.GrpcServerSink:
        return rr.GrpcServerSink(
            port=port,
            server_memory_limit=self.settings.memory_limit,
            cors_allow_origin=list(self.settings.cors_origins) or None,
        )

    def open(self, session_id: int, task: str, patient_id: str) -> SessionRecording:
        """Start a session's recording; without a free port it is saved but not live."""
        path = recording_path(self.settings.data_dir, session_id)
        path.parent.mkdir(parents=True, exist_ok=True)
        geom = geometry_for(task, patient_id)
        out = SessionRecording(session_id, path, geom, None)
        sinks: list[Any] = [rr.FileSink(str(path))]
        if self.settings.enabled:
            try:
                out.port = self.pool.acquire()
                sinks.append(self._grpc_sink(out.port))
            except NoPortError as exc:
                out.error = f"{exc}; the session is recorded but not shown live"
        try:
            out.stream = viz.open_stream(f"session-{session_id}", *sinks)
            start_recording(out.stream, geom)
        except Exception as exc:
            out.error = f"the recording could not start: {exc}"
            out.close()
        if out.port is not None and out.stream is not None and not port_listens(out.port):
            out.error = f"the live view's server did not start on port {out.port}"
        return out

    def close(self, recording: SessionRecording) -> None:
        recording.close()
        if recording.port is not None:
            self.pool.release(recording.port)
            recording.port = None

    # -- replays of finished sessions ----------------------------------------------------------

    def replay(self, session_id: int) -> int:
        """A gRPC server holding a finished session's saved recording; returns its port.

        Reused while it lives; closed ``REPLAY_TTL_S`` after the last request for it."""
        self.expire()
        path = recording_path(self.settings.data_dir, session_id)
        if not path.is_file():
            raise FileNotFoundError(f"session {session_id} has no saved recording")
        with self._lock:
            if session_id in self._replays:
                rec, port, _ = self._replays[session_id]
                self._replays[session_id] = (rec, port, time.monotonic() + REPLAY_TTL_S)
                return port
        port = self.pool.acquire()
        try:
            rec = viz.open_stream(f"session-{session_id}", self._grpc_sink(port))
            rec.log_file_from_path(path)
            rec.flush()
        except Exception:
            self.pool.release(port)
            raise
        if not port_listens(port):
            viz.close_stream(rec)
            self.pool.release(port)
            raise NoPortError(f"the replay server did not start on port {port}")
        with self._lock:
            self._replays[session_id] = (rec, port, time.monotonic() + REPLAY_TTL_S)
        return port

    def expire(self, now: float | None = None, everything: bool = False) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            gone = [
                sid for sid, (_, _, until) in self._replays.items() if everything or until < now
            ]
            items = [self._replays.pop(sid) for sid in gone]
        for rec, port, _ in items:
            viz.close_stream(rec)
            self.pool.release(port)

    # -- the viewer page -----------------------------------------------------------------------

    def ensure_web_viewer(self) -> bool:
        """Serve the SDK's web viewer (once per process); False if its port is taken by another
        program."""
        return _web_viewer(self.settings.web_port)

    def viewer_url(self, host: str, grpc_port: int) -> str:
        source = f"rerun+http://{host}:{grpc_port}/proxy"
        return f"http://{host}:{self.settings.web_port}/?url={quote(source, safe='')}"

    def shutdown(self) -> None:
        self.expire(everything=True)


_web_lock = threading.Lock()
_web_ports: set[int] = set()


def _web_viewer(port: int) -> bool:
    with _web_lock:
        if port in _web_ports:
            return True
        if not port_is_free(port):
            return _serves_viewer(port)  # e.g. another ReachAssist process of the same version
        rr.serve_web_viewer(web_port=port, open_browser=False)
        ok = port_listens(port)
        if ok:
            _web_ports.add(port)
        return ok


def _serves_viewer(port: int) -> bool:
    import urllib.request

    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as resp:
            return b"Rerun" in resp.read(4096)
    except OSError:
        return False
