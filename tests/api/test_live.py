"""Watching sessions through the real app: the live status socket, the Rerun viewer (live and
replayed) and the saved recording, on both databases."""

from __future__ import annotations

import shutil
import subprocess
from typing import Any

import pytest
from starlette.websockets import WebSocketDisconnect

from tests.api.helpers import body, wait_for


def test_finished_session_has_a_recording_and_shows_it(ctx: tuple) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    v0 = c.get(f"/api/v1/sessions/{sid}/viewer", headers=h["t1"]).json()
    assert v0["mode"] == "unavailable" and "not run" in v0["message"]
    assert c.get(f"/api/v1/sessions/{sid}/recording.rrd", headers=h["t1"]).status_code == 404
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    wait_for(c, h["t1"], sid, {"completed"})

    r = c.get(f"/api/v1/sessions/{sid}/recording.rrd", headers=h["t1"])
    assert r.status_code == 200 and r.content[:4] == b"RRF2" and len(r.content) > 10_000
    rerun_cli = shutil.which("rerun")  # the SDK's own checker, installed with rerun-sdk
    assert rerun_cli is not None
    path = c.app.state.settings.data_dir / "recordings" / f"session-{sid}.rrd"
    out = subprocess.run([rerun_cli, "rrd", "verify", str(path)], capture_output=True)
    assert out.returncode == 0, out.stderr.decode()[-2000:]
    assert c.get(f"/api/v1/sessions/{sid}/recording.rrd").status_code == 401
    assert c.get(f"/api/v1/sessions/{sid}/recording.rrd", headers=h["t2"]).status_code == 404

    v = c.get(f"/api/v1/sessions/{sid}/viewer", headers=h["t1"]).json()
    assert v["mode"] == "recording", v
    assert v["recording_url"] == f"/api/v1/sessions/{sid}/recording.rrd"
    assert v["sdk_version"] == __import__("rerun").__version__
    assert v["source_url"] == f"/api/v1/sessions/{sid}/recording/stream"
    assert v["viewer_url"] == f"/viewer/rerun-{v['sdk_version']}"
    # a finished session's stream is its whole file, and it ends
    streamed = c.get(v["source_url"], headers=h["t1"])
    assert streamed.status_code == 200 and streamed.content == path.read_bytes()
    assert c.get(f"/api/v1/sessions/{sid}/viewer", headers=h["t2"]).status_code == 404


def _messages(ws: Any, until: set[str], limit: int = 400) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for _ in range(limit):
        msg = ws.receive_json()
        out.append(msg)
        if msg.get("status") in until and not msg.get("live", True):
            break
    return out


def test_live_session_streams_status_and_a_live_viewer_then_estop(ctx: tuple) -> None:
    c, h, pid = ctx
    sid = c.post(
        "/api/v1/sessions", json=body(pid, speed="realtime", trials=3), headers=h["t1"]
    ).json()["id"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    v = c.get(f"/api/v1/sessions/{sid}/viewer", headers=h["t1"]).json()
    assert v["mode"] == "live", v

    with c.websocket_connect(f"/api/v1/sessions/{sid}/live?hz=20", headers=h["t1"]) as ws:
        first = [ws.receive_json() for _ in range(25)]  # ~1.25 s at 20 Hz
        assert all(m["live"] and m["status"] == "running" for m in first)
        last = first[-1]
        for key in (
            "state",
            "state_name",
            "trial",
            "trials",
            "time_in_state_s",
            "assist",
            "latest_torque_nm",
            "tau_aan_nm",
            "last_fa",
            "tick_misses",
        ):
            assert key in last
        assert last["trials"] == 3 and last["trial"] == 1 and last["state"] in ("Q4", "Q5")
        assert last["t_s"] > first[0]["t_s"]  # simulated time moves in real time
        c.post(f"/api/v1/sessions/{sid}/estop", headers=h["t1"])
        tail = _messages(ws, {"e_stopped"})
        assert tail[-1]["status"] == "e_stopped" and not tail[-1]["live"]
        # the socket says the session ended only once the API does: while its end is stored
        # it says what the API says (running), with how it ended beside it
        assert all(m["status"] == "running" for m in tail if m["live"]), tail
        assert {m.get("ending") for m in tail if m["live"]} <= {None, "e_stopped"}
        got = c.get(f"/api/v1/sessions/{sid}", headers=h["t1"]).json()
        assert got["status"] == "e_stopped", got
        # the stored status names the trial the stop cut short, not the last finished one
        assert tail[-1]["trial"] == 1 and tail[-1]["cut_short"] is True, tail[-1]
        assert tail[-1]["trials_done"] == 0 and tail[-1]["last_trial_index"] is None
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 1000
    # the finished session now shows its saved recording
    assert c.get(f"/api/v1/sessions/{sid}/viewer", headers=h["t1"]).json()["mode"] == "recording"


def test_live_socket_authentication_and_refusals(ctx: tuple) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    token = h["t1"]["Authorization"].split()[1]

    # a browser: the token as the subprotocol after "bearer"; a configured session answers once
    with c.websocket_connect(f"/api/v1/sessions/{sid}/live", subprotocols=["bearer", token]) as ws:
        assert ws.accepted_subprotocol == "bearer"
        msg = ws.receive_json()
        assert msg["status"] == "configured" and msg["live"] is False

    # or as the first message
    with c.websocket_connect(f"/api/v1/sessions/{sid}/live") as ws:
        ws.send_json({"token": token})
        assert ws.receive_json()["status"] == "configured"

    def refused(url: str, code: int, **kw: Any) -> str:
        with c.websocket_connect(url, **kw) as ws:
            err = ws.receive_json()
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
            assert closed.value.code == code
            return str(err["error"])

    assert "log in" in refused(
        f"/api/v1/sessions/{sid}/live", 4401, headers={"Authorization": "Bearer nonsense"}
    )
    assert "not found, or not one of yours" in refused(
        f"/api/v1/sessions/{sid}/live", 4404, headers=h["t2"]
    )
    assert "not found, or not one of yours" in refused(
        "/api/v1/sessions/999999/live", 4404, headers=h["t1"]
    )
    assert "hz" in refused(f"/api/v1/sessions/{sid}/live?hz=50", 4422, headers=h["t1"])
    with c.websocket_connect(f"/api/v1/sessions/{sid}/live") as ws:
        ws.send_text("not json")
        assert "not authenticated" in ws.receive_json()["error"]


def _second_token(c: Any, email: str) -> dict[str, str]:
    from tests.api.helpers import PASSWORD

    r = c.post("/api/v1/auth/token", data={"username": email, "password": PASSWORD})
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def test_an_open_stream_ends_when_its_token_does(ctx: tuple) -> None:
    """Found by an attacker's probe: a status socket opened before a log-out kept streaming
    for as long as the session ran. The socket and the recording's stream now check their token
    and the session's access every second (REAUTHORISE_S); a temporary password, refused by
    every HTTP route, is refused by the socket too."""
    import threading
    import time

    from backend.api.routes.live import REAUTHORISE_S
    from backend.models import User

    c, h, pid = ctx
    sid = c.post(
        "/api/v1/sessions", json=body(pid, speed="realtime", trials=10), headers=h["t1"]
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    h2 = _second_token(c, "t1@c.example")
    with c.websocket_connect(f"/api/v1/sessions/{sid}/live?hz=10", headers=h2) as ws:
        assert ws.receive_json()["live"] is True
        assert c.post("/api/v1/auth/logout", headers=h2).status_code == 204
        after: list[dict[str, Any]] = []

        def drain() -> None:
            for _ in range(100):
                after.append(ws.receive_json())

        with pytest.raises(WebSocketDisconnect) as closed:
            drain()
        assert closed.value.code == 4401
        assert "log in" in after[-1]["error"]
        # at 10 a second, no more than the re-check's interval's worth (and one for the way)
        assert len(after) <= 10 * REAUTHORISE_S + 3, len(after)

    # the recording's stream, followed while the session runs, ends the same way
    h3 = _second_token(c, "t1@c.example")
    source = f"/api/v1/sessions/{sid}/recording/stream"

    def log_out_soon() -> None:
        time.sleep(1.5)
        c.post("/api/v1/auth/logout", headers=h3)

    threading.Thread(target=log_out_soon, daemon=True).start()
    t0 = time.monotonic()
    r = c.get(source, headers=h3)  # the test client returns once the stream has ended
    assert r.status_code == 200 and r.content[:4] == b"RRF2"
    assert time.monotonic() - t0 < 1.5 + 3 * REAUTHORISE_S + 2.0
    assert c.get(f"/api/v1/sessions/{sid}", headers=h["t1"]).json()["status"] == "running"

    # a password an admin set: the socket answers as the HTTP routes do (403), in words
    with c.app.state.sessionmaker() as db:
        user = db.query(User).filter_by(email="t1@c.example").one()
        user.must_change_password = True
        db.commit()
    with c.websocket_connect(f"/api/v1/sessions/{sid}/live", headers=h["t1"]) as ws:
        err = ws.receive_json()
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 4403 and "choose your own password" in err["error"]
    # its e-stop still answers (the one command a temporary password keeps)
    r = c.post(f"/api/v1/sessions/{sid}/estop", headers=h["t1"])
    assert r.status_code == 202 and r.json()["status"] == "e_stopped", r.text


def test_one_person_may_hold_a_few_status_sockets_and_the_rest_are_refused_in_words(
    ctx: tuple,
) -> None:
    """A therapist's status sockets are bounded (STREAM_LIMITS.sockets_per_user): one more is
    closed 4429 with words, another therapist still gets theirs, and a closed socket gives its
    place back."""
    import contextlib

    from backend.api.routes.live import STREAM_LIMITS

    c, h, pid = ctx
    sid = c.post(
        "/api/v1/sessions", json=body(pid, speed="realtime", trials=3), headers=h["t1"]
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    url = f"/api/v1/sessions/{sid}/live?hz=10"
    try:
        with contextlib.ExitStack() as held:
            for _ in range(STREAM_LIMITS.sockets_per_user):
                ws = held.enter_context(c.websocket_connect(url, headers=h["t1"]))
                assert ws.receive_json()["live"] is True
            with c.websocket_connect(url, headers=h["t1"]) as extra:
                err = extra.receive_json()
                with pytest.raises(WebSocketDisconnect) as closed:
                    extra.receive_json()
            assert closed.value.code == 4429
            assert f"you have {STREAM_LIMITS.sockets_per_user} live status" in err["error"]
            me = c.get("/api/v1/auth/me", headers=h["t1"]).json()["id"]
            assert c.app.state.status_sockets.held(me) == STREAM_LIMITS.sockets_per_user
        # all closed: a new one is taken
        with c.websocket_connect(url, headers=h["t1"]) as again:
            assert again.receive_json()["live"] is True
    finally:
        c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])
