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

from backend.devices.registry import device_of_task
from backend.sim.messages import Event, SettingApplied
from backend.sim.results import TrialRecord
from backend.viz import recording as viz

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LiveSettings:
    data_dir: Path
    enabled: bool = True


def recording_path(data_dir: Path, session_id: int) -> Path:
    return data_dir / "recordings" / f"session-{session_id}.rrd"


@dataclass
class SessionRecording:
    """One session's Rerun stream, written to its ``.rrd`` file as the session runs."""

    session_id: int
    path: Path
    view: viz.DeviceView | None  # what the device's recording draws (its registry entry)
    stream: rr.RecordingStream | None = None
    error: str | None = None
    _sent: dict[int, int] = field(default_factory=dict)
    _t_last: dict[int, float] = field(default_factory=dict)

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
        if self.view is not None:
            self._guard("signals", self.view.block, block, offset)

    def event(self, ev: Event) -> None:
        self._guard("an event", viz.log_event, asdict(ev))

    def setting(self, applied: SettingApplied) -> None:
        """A setting changed between trials: what the view draws follows it (the limit)."""
        if self.view is not None and applied.refused is None:
            self.view = self.view.changed(applied.name, applied.new)

    def trial(self, rec: TrialRecord) -> None:
        """A finished trial or lap, as the device's view shows it (a trial's FA, a lap's
        behaviour on the phase timeline)."""
        if self.view is not None and rec.index in self._t_last:
            t_end = self._t_last[rec.index]
            self._guard("a result", self.view.result, rec.index, rec.t_start, t_end, rec.result)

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
        spec = device_of_task(task)
        view = spec.view(task, patient_id, params or {}) if spec.view is not None else None
        out = SessionRecording(session_id, path, view)
        try:
            if view is None:
                raise RuntimeError(f"the {spec.label.lower()} has no recording")
            out.stream = viz.open_stream(f"session-{session_id}", rr.FileSink(str(path)))
            view.start(out.stream)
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
