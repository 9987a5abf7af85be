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
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr

from backend.devices.registry import device_of_task
from backend.sim.events import Event
from backend.sim.messages import SettingApplied
from backend.sim.results import TrialRecord
from backend.viz import recording as viz
from backend.viz.views import DeviceView
from backend.vocabulary.kinds import SessionStatus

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
    view: DeviceView | None  # what the device's recording draws (its registry entry)
    stream: rr.RecordingStream | None = None
    error: str | None = None
    #: where the live part begins: the bytes of the file's header, blueprint and static scene,
    #: written before the first sample (a viewer opening the session late gets these, then the
    #: live edge: :func:`live_edge`), and when they were written (``time.monotonic()``)
    preamble_bytes: int = 0
    opened_at: float = 0.0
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

    def ended(self, status: str, reason: str | None) -> None:
        """The session has ended (``status``, a SessionStatus value): the end marked at its
        last sample, where a live view shows it at once."""
        if self.view is None:
            return
        t_s = max(self._t_last.values(), default=0.0)
        end = SessionStatus(status)
        done = end == SessionStatus.COMPLETED
        self._guard(
            "the session's end", viz.log_session_end, self.view.plot, t_s, end.words, reason, done
        )

    def close(self) -> None:
        if self.view is not None and self.error is None:
            # the file as an ended session's recording: its blueprint shows the whole session
            self._guard("the recorded view", self.view.finish)
        rec = self.stream
        if rec is not None:
            # still "being written" until all of it is on the disk: a live stream that sees
            # it closed reads the rest of the file once more, and gets the end and the view
            try:
                viz.close_stream(rec)
            finally:
                self.stream = None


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
            view.start(out.stream, live=True)
            out.stream.flush()  # the preamble on the disk, whole, before the first sample
            out.preamble_bytes = path.stat().st_size
            out.opened_at = time.monotonic()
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

    def live_part(self, session_id: int) -> tuple[int, float] | None:
        """Of a session whose recording is being written: its preamble's bytes and when it was
        written (``time.monotonic()``); None for any other."""
        with self._lock:
            rec = self._open.get(session_id)
        if rec is None or rec.stream is None or rec.preamble_bytes <= 0:
            return None
        return rec.preamble_bytes, rec.opened_at

    def error(self, session_id: int) -> str | None:
        with self._lock:
            rec = self._open.get(session_id)
        return rec.error if rec is not None else None

    def shutdown(self) -> None:
        with self._lock:
            items = list(self._open.values())
        for rec in items:
            self.close(rec)


#: how much of a live session a viewer opening it late is sent before the live edge (s): enough
#: to draw at once, little enough to decode at once (the rest of the session is in its recording)
LIVE_LEAD_S = 2.0
#: an .rrd (after its 12-byte header: "RRF2", version, options) is messages, each a 16-byte
#: header (kind and length, little-endian u64) and its payload; kind 0 ends the stream
_MESSAGE_HEADER_BYTES = 16
_MAX_MESSAGE_BYTES = 256 * 1024 * 1024


def live_edge(f: Any, preamble_bytes: int, written_for_s: float, size: int) -> int:
    """Where a viewer opening a live recording late goes on after its preamble: the start of the
    first whole message (at or after the preamble) within the last :data:`LIVE_LEAD_S` of it, by
    the rate the file has grown at since the preamble (``written_for_s`` seconds for ``size`` -
    ``preamble_bytes`` bytes). ``f``: the file, open for reading (its position is moved). Never
    beyond the last whole message: the stream goes on from there as the file grows."""
    grown = size - preamble_bytes
    if grown <= 0 or written_for_s <= LIVE_LEAD_S:
        return preamble_bytes
    target = size - grown / written_for_s * LIVE_LEAD_S
    at = preamble_bytes
    while at + _MESSAGE_HEADER_BYTES <= size:
        f.seek(at)
        head = f.read(_MESSAGE_HEADER_BYTES)
        kind = int.from_bytes(head[:8], "little")
        length = int.from_bytes(head[8:], "little")
        if kind == 0 or length > _MAX_MESSAGE_BYTES:
            break  # the end of the stream, or not understood: go on from here
        if at >= target:
            return at
        nxt = at + _MESSAGE_HEADER_BYTES + length
        if nxt > size:  # being written: the stream goes on from its start
            return at
        at = nxt
    return at
