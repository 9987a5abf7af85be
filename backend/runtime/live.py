"""Rerun for the service: one recording per session, written as an ``.rrd`` file under the data
directory, and read back by the browser through the app's own authorized routes.

No Rerun server runs: no gRPC server, no web-viewer port. The dashboard serves the Rerun web
viewer's files itself (``backend/api/viewer.py``) and feeds it the session's recording over an
authorized HTTP response that follows the file as it grows (``GET /sessions/{id}/recording/
stream``). So nothing of a session is reachable but through the API's access rule, and nothing a
browser sends can add to a recording: there is nothing to send it to.

What rerun-notes.md found on these machines, and what this module does about it: a closed stream
leaks threads unless cleaned up (:func:`backend.viz.recording.close_stream`). Nothing here runs
on the control thread: the session's writer thread feeds the recording with the blocks it has just
stored. A recording that fails is switched off (with the reason shown to the viewer); it never
stops a session.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr

from backend.sim.anthropometry import arm_segments
from backend.sim.cohort import by_id
from backend.sim.messages import Event
from backend.sim.results import TrialRecord
from backend.sim.tasks import CIRCLE_CENTER, CIRCLE_RADIUS
from backend.viz import recording as viz

log = logging.getLogger(__name__)

#: the shoulder's height above the floor in the exoskeleton scene (table top 0.72 m)
TABLE_TOP_M = 0.72


@dataclass(frozen=True)
class LiveSettings:
    data_dir: Path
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


@dataclass(frozen=True)
class ViewLimits:
    """What the view draws as limits, from the session's settings: the exoskeleton's maximum
    assistance tau0 (N·m); the end effector's force limit (N) and free band r_s (m)."""

    tau0: float | None = None
    force_limit_n: float | None = None
    r_s_m: float | None = None

    @classmethod
    def of(cls, task: str, params: dict[str, Any]) -> ViewLimits:
        if task == "circle_tracking":
            return cls(force_limit_n=float(params["force_limit_n"]), r_s_m=float(params["r_s"]))
        return cls(tau0=float(params["tau0"]))


def start_recording(
    rec: rr.RecordingStream, geom: viz.ArmGeometry | viz.CircleGeometry, limits: ViewLimits
) -> None:
    if isinstance(geom, viz.CircleGeometry):
        viz.start_circle_recording(rec, geom, limits.force_limit_n, limits.r_s_m)
    else:
        viz.start_exo_recording(rec, geom, tau0=limits.tau0)


@dataclass
class SessionRecording:
    """One session's Rerun stream, written to its ``.rrd`` file as the session runs."""

    session_id: int
    path: Path
    geom: viz.ArmGeometry | viz.CircleGeometry
    limits: ViewLimits = field(default_factory=ViewLimits)
    stream: rr.RecordingStream | None = None
    error: str | None = None
    _sent: dict[int, int] = field(default_factory=dict)
    _t_last: dict[int, float] = field(default_factory=dict)

    @property
    def circle(self) -> bool:
        return isinstance(self.geom, viz.CircleGeometry)

    def _guard(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> None:
        if self.stream is None:
            return
        try:
            fn(self.stream, *args, **kwargs)
        except Exception as exc:  # the recording must never stop a session
            self.error = f"the recording failed while logging {what}: {exc}"
            log.warning("session %s: %s", self.session_id, self.error)
            self.close()

    def block(self, trial_index: int, block: dict[str, Any]) -> None:
        offset = self._sent.get(trial_index, 0)
        self._sent[trial_index] = offset + len(block["t"])
        if len(block["t"]):
            self._t_last[trial_index] = float(block["t"][-1])
        lim = self.limits
        if self.circle:
            self._guard(
                "signals",
                viz.log_circle_block,
                block,
                offset,
                force_limit_n=lim.force_limit_n,
                r_s_m=lim.r_s_m,
            )
        else:
            self._guard("signals", viz.log_exo_block, block, offset, tau0=lim.tau0)

    def event(self, ev: Event) -> None:
        self._guard("an event", viz.log_event, asdict(ev))

    def trial(self, rec: TrialRecord) -> None:
        """A trial's FA (a device whose results have one), at the time of its last sample."""
        fa = getattr(rec.result, "fa", None)
        if isinstance(fa, float) and rec.index in self._t_last:
            self._guard("FA", viz.log_fa, [self._t_last[rec.index]], [fa])

    def close(self) -> None:
        rec, self.stream = self.stream, None
        if rec is not None:
            viz.close_stream(rec)


class LiveViews:
    """The recordings of the sessions running in this process."""

    def __init__(self, settings: LiveSettings) -> None:
        self.settings = settings
        self._open: dict[int, SessionRecording] = {}
        self._lock = threading.Lock()

    def open(
        self, session_id: int, task: str, patient_id: str, params: dict[str, Any] | None = None
    ) -> SessionRecording:
        """Start a session's recording (its ``.rrd`` file); ``params`` give the limits drawn."""
        path = recording_path(self.settings.data_dir, session_id)
        path.parent.mkdir(parents=True, exist_ok=True)
        geom = geometry_for(task, patient_id)
        limits = ViewLimits.of(task, params) if params else ViewLimits()
        out = SessionRecording(session_id, path, geom, limits)
        try:
            out.stream = viz.open_stream(f"session-{session_id}", rr.FileSink(str(path)))
            start_recording(out.stream, geom, limits)
        except Exception as exc:
            out.error = f"the recording could not start: {exc}"
            out.close()
        with self._lock:
            self._open[session_id] = out
        return out

    def close(self, recording: SessionRecording) -> None:
        recording.close()
        with self._lock:
            if self._open.get(recording.session_id) is recording:
                del self._open[recording.session_id]

    def is_recording(self, session_id: int) -> bool:
        """True while the session's recording is being written (its file still grows)."""
        with self._lock:
            rec = self._open.get(session_id)
        return rec is not None and rec.stream is not None

    def error(self, session_id: int) -> str | None:
        with self._lock:
            rec = self._open.get(session_id)
        return rec.error if rec is not None else None

    def shutdown(self) -> None:
        with self._lock:
            items = list(self._open.values())
        for rec in items:
            self.close(rec)
