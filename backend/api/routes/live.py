"""Watching a session: the live status WebSocket, the Rerun viewer's data, the saved recording.

The viewer's data: ``GET /sessions/{id}/recording/stream`` answers an ended session's ``.rrd``
whole, and a running session's from its live edge (the recording's preamble, then its last
``LIVE_LEAD_S``), following it as the session runs (the dashboard's viewer reads it with
``fetch`` and the bearer header); ``GET /sessions/{id}/recording.rrd`` downloads the file. No
Rerun server runs.

``WS /sessions/{id}/live`` pushes the status panel's data 10-20 times a second. A browser cannot
set headers on a WebSocket and tokens never go into URLs, so the token comes in one of three ways:
an ``Authorization: Bearer`` header (scripts), the subprotocols ``["bearer", TOKEN]`` (browsers),
or a first message ``{"token": TOKEN}`` within 5 s. Refusals close the socket with a code:
4401 not authenticated, 4404 no such session (or not yours), 4422 a bad ``hz``, 4429 too many
open (``STREAM_LIMITS``). A reader that stops reading for ``STALL_S`` loses its stream.
"""

from __future__ import annotations

import asyncio
import functools
import hashlib
import json
import logging
import os
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Literal

import anyio
import rerun as rr
from fastapi import (
    HTTPException,
    Query,
    Request,
    WebSocket,
    WebSocketDisconnect,
    status,
)
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, StreamingResponse
from pydantic import BaseModel, Field
from sqlalchemy import select
from starlette.background import BackgroundTask
from starlette.types import Send

from backend.api.denied import audit_bad_token, audit_denied
from backend.api.deps import (
    CurrentUser,
    SessionDep,
    TokenDep,
    record,
    signing_key,
    user_for_token,
)
from backend.api.params import SessionId
from backend.api.routing import api_router
from backend.api.viewer import VIEWER_PATH
from backend.models import Session, Trial
from backend.runtime.live import live_edge, recording_path
from backend.runtime.manager import ACTIVE
from backend.services import sessions as svc
from backend.services.errors import NotFoundError
from backend.vocabulary.kinds import IN_PROGRESS

router = api_router(prefix="/sessions", tags=["live"])
log = logging.getLogger(__name__)

AUTH_TIMEOUT_S = 5.0


class ViewerInfo(BaseModel):
    """What the session page needs to show the Rerun viewer (all of it from this service)."""

    session_id: int
    mode: Literal["live", "recording", "unavailable"]
    viewer_url: str | None = Field(
        description="where the Rerun web viewer's files are served (this service's origin)"
    )
    source_url: str | None = Field(
        description="the session's recording as it grows: GET it with the bearer header"
    )
    recording_url: str | None
    sdk_version: str
    message: str | None = None


def _chunked_sha256(path: Any) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@router.get(
    "/{session_id}/recording.rrd",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def download_recording(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> FileResponse:
    """The session's Rerun recording (.rrd; open it with the Rerun viewer of the same version)."""
    row = svc.get_session(db, user, session_id)
    path = recording_path(request.app.state.settings.data_dir, row.id)
    if not path.is_file():
        raise NotFoundError(f"session {row.id} has no recording (it has not run)")
    record(
        request,
        db,
        user,
        action="export",
        resource_type="session",
        resource_id=str(row.id),
        detail={"format": "rrd", "sha256": _chunked_sha256(path)},
    )
    return FileResponse(
        path, media_type="application/octet-stream", filename=f"session-{row.id}.rrd"
    )


@router.get("/{session_id}/viewer", response_model=ViewerInfo)
def viewer(
    request: Request, db: SessionDep, user: CurrentUser, session_id: SessionId
) -> ViewerInfo:
    """What the page shows in its Rerun viewer: the running session as it is recorded, or the
    saved recording of a finished one; the viewer's files and the data both come from here."""
    row = svc.get_session(db, user, session_id)
    views = request.app.state.sessions.views
    has_file = recording_path(request.app.state.settings.data_dir, row.id).is_file()
    info = ViewerInfo(
        session_id=row.id,
        mode="unavailable",
        viewer_url=VIEWER_PATH,
        source_url=None,
        recording_url=f"/api/v1/sessions/{row.id}/recording.rrd" if has_file else None,
        sdk_version=rr.__version__,
    )
    if views is None or not views.settings.enabled:
        info.viewer_url = None
        info.message = "the live view is switched off on this server (LIVE_VIEW=false)"
    elif views.is_recording(row.id):
        info.mode = "live"
        info.source_url = f"/api/v1/sessions/{row.id}/recording/stream"
    elif has_file:
        info.mode = "recording"
        info.source_url = f"/api/v1/sessions/{row.id}/recording/stream"
        info.message = views.error(row.id)
    elif row.status in ("running", "paused"):
        info.message = views.error(row.id) or "the session runs, but its recording is not written"
    else:
        info.message = "nothing to show yet: the session has not run"
    return info


#: how often a live stream looks for new bytes in the session's file
STREAM_POLL_S = 0.1
#: how long a stream of a session that just started waits for its file to appear
STREAM_WAIT_FOR_FILE_S = 5.0
STREAM_CHUNK = 256 * 1024


async def _follow(
    path: Any,
    growing: Any,
    slot: StreamSlot,
    allowed: Callable[[], bool],
    live_part: Callable[[], tuple[int, float] | None] = lambda: None,
) -> AsyncIterator[bytes]:
    """The file's bytes from the start, then what is appended while ``growing()`` says the
    recording is written; ends when it is closed, the client leaves, or ``allowed()`` (asked
    every ``REAUTHORISE_S``) says the viewer may no longer see it. A recording being written
    (``live_part()``: its preamble's bytes and when they were written) is sent from its live
    edge: the preamble (header, blueprint, static scene), then its last ``LIVE_LEAD_S``
    (:func:`backend.runtime.live.live_edge`): a viewer opened late shows the session as it is
    now, not a replay from its start."""
    checked = time.monotonic()
    try:
        waited = 0.0
        while not path.is_file():
            if not growing() or waited >= STREAM_WAIT_FOR_FILE_S:
                return
            await asyncio.sleep(STREAM_POLL_S)
            waited += STREAM_POLL_S
        with open(path, "rb") as f:
            edge = live_part()
            if edge is not None:
                preamble, opened_at = edge
                data = await anyio.to_thread.run_sync(f.read, preamble)
                if data:
                    yield data
                if len(data) == preamble:  # (a file shorter than its preamble is not cut)

                    def skip() -> None:
                        size = os.fstat(f.fileno()).st_size
                        f.seek(live_edge(f, preamble, time.monotonic() - opened_at, size))

                    await anyio.to_thread.run_sync(skip)
            while True:
                if time.monotonic() - checked >= REAUTHORISE_S:
                    if not await anyio.to_thread.run_sync(allowed):
                        return
                    checked = time.monotonic()
                data = await anyio.to_thread.run_sync(f.read, STREAM_CHUNK)
                if data:
                    yield data
                    continue
                if not growing():
                    rest = await anyio.to_thread.run_sync(f.read)
                    if rest:
                        yield rest
                    return
                await asyncio.sleep(STREAM_POLL_S)
    finally:
        slot.release()


@router.get(
    "/{session_id}/recording/stream",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {"application/octet-stream": {}},
            "description": "the session's Rerun recording: an ended session's whole; a running "
            "session's from its live edge (its preamble, then its last seconds), followed as it "
            "grows; it ends when the session's recording ends",
        }
    },
)
def stream_recording(
    request: Request, db: SessionDep, user: CurrentUser, token: TokenDep, session_id: SessionId
) -> StreamingResponse:
    """The session's recording for the dashboard's viewer (read-only, same access rule as the
    rest of the API); every viewing is audited."""
    row = svc.get_session(db, user, session_id)
    views = request.app.state.sessions.views
    streams: LiveStreams = request.app.state.live_streams
    path = recording_path(request.app.state.settings.data_dir, row.id)
    live = views is not None and views.is_recording(row.id)
    if not live and not path.is_file():
        raise NotFoundError(f"session {row.id} has no recording (it has not run)")
    try:
        slot = streams.reserve(user.id)
    except StreamRefusedError as exc:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc), headers={"Retry-After": "5"}
        ) from None
    try:
        record(
            request,
            db,
            user,
            action="view",
            resource_type="session",
            resource_id=str(row.id),
            detail={"mode": "live" if live else "recording", "patient_id": row.patient_id},
        )
    except BaseException:
        slot.release()
        raise

    def growing() -> bool:
        return views is not None and views.is_recording(row.id)

    app = request.app

    def allowed() -> bool:
        return token is not None and still_allowed(app, token, row.id)

    return _FollowedRecording(
        _follow(path, growing, slot, allowed, lambda: views.live_part(row.id) if live else None),
        row.id,
        media_type="application/octet-stream",
        headers={"X-Accel-Buffering": "no"},  # a proxy must pass it on as it comes
        # a viewer gone before the stream began: its slot is freed all the same
        background=BackgroundTask(slot.release),
    )


class StreamSlot:
    """One viewer's place among the open streams, given back once (by whichever comes first:
    the stream's end or the response's end)."""

    def __init__(self, streams: LiveStreams, user_id: int) -> None:
        self._streams: LiveStreams | None = streams
        self.user_id = user_id

    def release(self) -> None:
        streams, self._streams = self._streams, None
        if streams is not None:
            streams.closed(self.user_id)


class StreamRefusedError(Exception):
    """No place for another stream: why, in words (answered 429, or a socket closed 4429)."""


class LiveStreams:
    """The open streams of one kind (the recordings, or the status sockets), bounded: each holds
    a connection, a file or a worker-thread call a second. A place is taken when the request is
    accepted, so a burst cannot pass the bounds:

    - ``per_user``: one user's streams, at most (several tabs and a second screen fit);
    - ``limit``: the service's, at most, for a user who holds one already. A user who holds none
      is never refused: one account cannot keep the others out. The total stays bounded, by
      ``limit`` and one more per account."""

    def __init__(self, what: str, limit: int, per_user: int) -> None:
        self.what = what
        self.limit = limit
        self.per_user = per_user
        self.open = 0
        self._held: dict[int, int] = {}
        self._lock = threading.Lock()

    def reserve(self, user_id: int) -> StreamSlot:
        """A place for ``user_id``'s stream (StreamRefusedError in words if there is none)."""
        with self._lock:
            held = self._held.get(user_id, 0)
            if held >= self.per_user:
                raise StreamRefusedError(
                    f"you have {held} {self.what} open, the most one person may: close one "
                    "(another tab or window) and retry"
                )
            if held and self.open >= self.limit:
                raise StreamRefusedError(
                    f"{self.open} {self.what} are open on this service: close one and retry"
                )
            self._held[user_id] = held + 1
            self.open += 1
        return StreamSlot(self, user_id)

    def held(self, user_id: int) -> int:
        with self._lock:
            return self._held.get(user_id, 0)

    def closed(self, user_id: int) -> None:
        with self._lock:
            self.open -= 1
            left = self._held.get(user_id, 0) - 1
            if left > 0:
                self._held[user_id] = left
            else:
                self._held.pop(user_id, None)


@dataclass(frozen=True)
class StreamLimits:
    """How many streams of each kind may be open: the service's and one person's. A live page
    holds one of each (its viewer and its status); a therapist may have a few pages open."""

    recordings: int = 32
    recordings_per_user: int = 4
    sockets: int = 64
    sockets_per_user: int = 8


STREAM_LIMITS = StreamLimits()

#: a send the client has not taken within this time ends its stream: a reader that stopped
#: reading (a frozen tab, a script) gives its place back
STALL_S = 3.0


async def bounded_send(send: Callable[[Any], Awaitable[None]], message: Any) -> None:
    """``send(message)``, or TimeoutError once the client has left it untaken for
    :data:`STALL_S`."""
    with anyio.fail_after(STALL_S):
        await send(message)


class _FollowedRecording(StreamingResponse):
    """A streamed recording whose reader must keep reading: a chunk left untaken for
    :data:`STALL_S` ends the response and the connection (the stream's place is given back)."""

    def __init__(self, content: AsyncIterator[bytes], session_id: int, **kwargs: Any) -> None:
        super().__init__(content, **kwargs)
        self.session_id = session_id

    async def stream_response(self, send: Send) -> None:
        try:
            await super().stream_response(functools.partial(bounded_send, send))
        except TimeoutError:
            # the server closes the connection (its log adds that the response did not end)
            log.warning(
                "session %s: a viewer stopped reading its recording for %.0f s: stream ended",
                self.session_id,
                STALL_S,
            )
        finally:
            if hasattr(self.body_iterator, "aclose"):
                await self.body_iterator.aclose()  # its place is given back now


# -- the live status socket ---------------------------------------------------------------------


@dataclass
class _RefusedError(Exception):
    code: int
    reason: str


def _token_from_handshake(ws: WebSocket) -> tuple[str | None, str | None]:
    """(token, subprotocol to accept) from the header or the ``bearer`` subprotocol."""
    auth = ws.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip(), None
    protos = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",")]
    if "bearer" in protos:
        i = protos.index("bearer")
        if i + 1 < len(protos):
            return protos[i + 1], "bearer"
    return None, None


#: how often an open stream (the status socket, the recording) checks that its token still
#: holds and its user may still see the session: a log-out, a deactivation, a password reset
#: or the patient handed to another therapist ends it within this time
REAUTHORISE_S = 1.0


def still_allowed(app: Any, token: str, session_id: int) -> bool:
    """The token still holds (not revoked or expired, its user active and past a temporary
    password) and its user may still see the session."""
    with app.state.sessionmaker() as db:
        user = user_for_token(db, token, app.state.secret_key)
        if user is None or user.must_change_password:
            return False
        try:
            svc.get_session(db, user, session_id)
        except NotFoundError:
            return False
        return True


def _authorise(ws: WebSocket, token: str, session_id: int) -> int:
    """The id of the token's user, who may watch the session (audited), or a refusal."""
    app = ws.app
    with app.state.sessionmaker() as db:
        user = user_for_token(db, token, signing_key(ws))
        if user is None:
            audit_bad_token(ws)
            raise _RefusedError(4401, "not authenticated: log in again")
        if user.must_change_password:  # as every HTTP route but the few it names (deps)
            raise _RefusedError(
                4403, "choose your own password first: the one you have was set by an admin"
            )
        try:
            row = svc.get_session(db, user, session_id)
        except NotFoundError as exc:
            if exc.refusal is not None:
                r = exc.refusal
                audit_denied(
                    ws,
                    user_id=r.user_id,
                    action="watch",
                    resource_type=r.resource_type,
                    resource_id=r.resource_id,
                    detail=r.detail,
                )
            raise _RefusedError(4404, str(exc)) from None
        record(
            ws,
            db,
            user,
            action="watch",
            resource_type="session",
            resource_id=str(row.id),
        )
        return user.id


def stored_status(ws: WebSocket, session_id: int) -> dict[str, Any]:
    """The status message of a session that is not running here, from the database."""
    with ws.app.state.sessionmaker() as db:
        row = db.get(Session, session_id)
        assert row is not None
        every = db.scalars(
            select(Trial).where(Trial.session_id == session_id).order_by(Trial.index)
        ).all()
        trials = [t for t in every if t.kind != IN_PROGRESS]
        last = trials[-1] if trials else None
        # a trial the stop cut short is the one the session ended in: name it, not the last
        # finished one (its result stays the last result)
        cut = next((t for t in reversed(every) if t.kind == IN_PROGRESS), None)
        current = cut or last
        return {
            "session_id": session_id,
            "status": row.status,
            "reason": row.status_reason,
            "trial": current.index if current else 0,
            "trials": row.trials,
            "trials_done": len(trials),
            "cut_short": cut is not None and row.status not in ACTIVE,
            "last_trial_index": last.index if last else None,
            "last_fa": last.measures.get("fa") if last else None,
            "last_trial": dict(last.measures) if last else None,
            "live": False,
        }


async def _push_status(
    ws: WebSocket, session_id: int, hz: float, still: Callable[[], Awaitable[None]]
) -> None:
    """The status ``hz`` times a second while the session runs here; else what the database
    says, once, or every second while another instance runs it (several instances share a
    PostgreSQL database: docs/operations.md). A message the reader leaves untaken for
    :data:`STALL_S` is a TimeoutError."""
    manager = ws.app.state.sessions
    run = next((r for r in manager.running() if r.session_id == session_id), None)
    stored = "running"  # what the database says of the session while it runs here
    while run is not None and not run.ended.is_set():
        await still()
        msg = {"session_id": session_id, "live": True, **run.live.snapshot()}
        if msg["status"] in ACTIVE:
            stored = msg["status"]
        else:
            # the loop has ended and its end is being stored: the API still says running
            # (or paused) until it is, and so does this socket; ``ending`` says how it ended
            msg["ending"], msg["status"] = msg["status"], stored
        msg["tick_misses"] = run.misses
        await bounded_send(ws.send_json, msg)
        await asyncio.sleep(1.0 / hz)
    while True:
        await still()
        msg = await run_in_threadpool(stored_status, ws, session_id)
        await bounded_send(ws.send_json, msg)
        if run is not None or msg["status"] not in ACTIVE:
            break
        await asyncio.sleep(1.0)


@router.websocket("/{session_id}/live")
async def live(ws: WebSocket, session_id: SessionId, hz: float = Query(10.0)) -> None:
    """Status, automaton state, trial, latest torque and FA of a session, ``hz`` times a second."""
    token, subprotocol = _token_from_handshake(ws)
    await ws.accept(subprotocol=subprotocol)
    try:
        if not 10.0 <= hz <= 20.0:
            raise _RefusedError(4422, f"hz must lie in [10, 20], got {hz}")
        if token is None:
            try:
                first = await asyncio.wait_for(ws.receive_text(), AUTH_TIMEOUT_S)
                token = str(json.loads(first)["token"])
            except (TimeoutError, ValueError, KeyError, TypeError):
                raise _RefusedError(
                    4401, 'not authenticated: send {"token": ...} first or a bearer header'
                ) from None
        user_id = await run_in_threadpool(_authorise, ws, token, session_id)
        try:
            slot = ws.app.state.status_sockets.reserve(user_id)
        except StreamRefusedError as exc:
            raise _RefusedError(4429, str(exc)) from None
        checked = time.monotonic()

        async def still() -> None:
            nonlocal checked
            if time.monotonic() - checked < REAUTHORISE_S:
                return
            if not await run_in_threadpool(still_allowed, ws.app, token, session_id):
                raise _RefusedError(4401, "not authenticated any more: log in again")
            checked = time.monotonic()

        try:
            await _push_status(ws, session_id, hz, still)
        except TimeoutError:  # the reader stopped reading: its place is given back
            log.warning(
                "session %s: a status socket's reader stopped reading for %.0f s: closed",
                session_id,
                STALL_S,
            )
            return
        finally:
            slot.release()
        await ws.close(code=1000)
    except _RefusedError as refusal:
        await ws.send_json({"error": refusal.reason, "code": refusal.code})
        await ws.close(code=refusal.code, reason=refusal.reason[:120])
    except WebSocketDisconnect:
        return
