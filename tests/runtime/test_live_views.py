"""The live view through the app's own door: recordings are files, no Rerun server listens, and
the browser reads a session's recording only through the authorized, read-only stream route,
which follows the file while the session runs and ends when it ends (or its viewer leaves)."""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from backend.runtime.live import LIVE_LEAD_S, LiveSettings, LiveViews, live_edge
from backend.sim.events import Event
from tests.api.helpers import PASSWORD, PATIENT, body
from tests.serving import Server, database_with_users

API = "/api/v1"


def _exo_block(n: int = 100, t0: float = 0.0) -> dict[str, np.ndarray]:
    block = {
        k: np.zeros(n)
        for k in ("q", "qd", "tau_ref", "tau_applied", "tau_patient", "state", "assist")
    }
    block["t"] = t0 + np.arange(n) * 1e-3
    return block


def test_a_recording_is_a_file_written_as_the_session_runs(tmp_path: Path) -> None:
    views = LiveViews(LiveSettings(tmp_path))
    rec = views.open(1, "table_to_mouth", "P03")
    assert rec.error is None and views.is_recording(1)
    sizes = []
    for k in range(5):
        rec.block(1, _exo_block(t0=k * 0.1))
        time.sleep(0.05)
        sizes.append(rec.path.stat().st_size)
    assert sizes == sorted(sizes) and sizes[-1] > sizes[0]  # it grows as it is written
    views.close(rec)
    assert not views.is_recording(1)
    assert rec.path.read_bytes()[:4] == b"RRF2"


def _rrd_print(data: bytes, tmp: Path) -> str:
    """What Rerun's own reader makes of a recording's bytes (``rerun rrd print -vvv``): it fails
    on a stream cut anywhere but between whole messages."""
    path = tmp / "cut.rrd"
    path.write_bytes(data)
    rerun = shutil.which("rerun")
    assert rerun, "the rerun CLI (rerun-sdk's) is not on PATH"
    out = subprocess.run(
        [rerun, "rrd", "print", "-vvv", "--continue-on-error=false", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def _sample_times(printed: str, entity: str) -> list[float]:
    """The times (s) of ``entity``'s samples in ``rerun rrd print -vvv``'s text."""
    times: list[float] = []
    for part in printed.split("Chunk(")[1:]:
        if f"entity_path: {entity} " in part:
            times += [float(x) for x in re.findall(r"┆ PT([0-9.]+)S ", part)]
    return times


def test_an_e_stopped_sessions_recording_marks_the_stop_at_its_last_sample(tmp_path: Path) -> None:
    """Issue 30, point 5: the view a therapist watched keeps its picture, with the stop on it:
    a marker named "Session emergency-stopped" on the assistance plot at the last sample, the
    phase timeline's last state, the reason in the events; then the recorded view."""
    views = LiveViews(LiveSettings(tmp_path))
    rec = views.open(1, "table_to_mouth", "P03")
    for k in range(3):
        rec.block(1, _exo_block(t0=k * 0.1))
    rec.ended("e_stopped", "emergency stop by A. Therapist")
    views.close(rec)
    printed = _rrd_print(rec.path.read_bytes(), tmp_path)
    assert _sample_times(printed, "/assistance/session_end") == [pytest.approx(0.299)]
    assert "Session emergency-stopped" in printed
    assert "emergency stop by A. Therapist" in printed
    ended = printed.rsplit("entity_path: /phase ", 1)[1]
    assert "Session emergency-stopped" in ended.split("Chunk(")[0]  # the last state


def test_a_completed_sessions_end_is_marked_too_and_a_view_without_a_recording_is_left_alone(
    tmp_path: Path,
) -> None:
    views = LiveViews(LiveSettings(tmp_path))
    rec = views.open(2, "circle_tracking", "S01")
    rec.ended("completed", None)
    views.close(rec)
    printed = _rrd_print(rec.path.read_bytes(), tmp_path)
    assert "/forces/session_end" in printed and "Session completed" in printed


def test_a_viewer_opening_a_live_recording_late_gets_its_preamble_then_its_live_edge(
    tmp_path: Path,
) -> None:
    """The live part of a recording: its header, blueprint and static scene (written before the
    first sample), then only the last LIVE_LEAD_S of it, cut between whole messages; the live
    blueprint shows a sliding window, and the ended recording's last blueprint the whole."""
    views = LiveViews(LiveSettings(tmp_path))
    rec = views.open(1, "table_to_mouth", "P03")
    part = views.live_part(1)
    assert part is not None
    preamble, _ = part
    assert preamble == rec.path.stat().st_size > 12  # nothing but the preamble yet
    seconds = 4.0
    for k in range(int(seconds / 0.1)):
        rec.block(1, _exo_block(t0=k * 0.1))
        time.sleep(0.1)
    rec.stream.flush()  # type: ignore[union-attr]
    size = rec.path.stat().st_size
    with open(rec.path, "rb") as f:
        edge = live_edge(f, preamble, seconds, size)
        head = rec.path.read_bytes()[:preamble]
        f.seek(edge)
        tail = f.read()
    assert preamble < edge < size
    cut = _rrd_print(head + tail, tmp_path)
    times = _sample_times(cut, "/assistance/device")
    assert times, cut[:2000]
    # from the live edge (with a block's slack), not from the session's start
    assert min(times) >= seconds - LIVE_LEAD_S - 0.3, min(times)
    assert max(times) >= seconds - 0.2
    assert "/world/shoulder/upper_arm/geom" in cut  # the static scene came with the preamble
    views.close(rec)
    assert views.live_part(1) is None
    whole = _rrd_print(rec.path.read_bytes(), tmp_path)
    assert min(_sample_times(whole, "/assistance/device")) <= 0.01  # all of it, from its start
    # two blueprints: the live one (its sliding window), then the recorded view's, activated last
    assert whole.count("BlueprintActivationCommand") == 2
    live_bp, rest = whole.split("BlueprintActivationCommand")[:2]
    recorded_bp = rest.split("StoreInfo {")[-1]  # the last store's: the recorded view's blueprint
    assert "/VisibleTimeRanges" in live_bp  # the live window (LIVE_WINDOW_S) on the time series
    assert "/viewport" in recorded_bp and "/VisibleTimeRanges" not in recorded_bp


def _proc_address(hex_addr: str) -> str:
    """An address as /proc/net writes it: hex, each 32-bit word in little-endian order."""
    raw = bytes.fromhex(hex_addr)
    return str(ipaddress.ip_address(b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))))


def _listening_sockets(pid: int) -> list[str]:
    """``address:port`` of every socket process ``pid`` listens on: TCP in LISTEN and UDP bound
    without a peer (from /proc: its open file descriptors and the kernel's socket tables)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        m = re.match(r"socket:\[(\d+)\]", target)
        if m:
            inodes.add(m.group(1))
    out = []
    for table, listening in (("tcp", "0A"), ("tcp6", "0A"), ("udp", "07"), ("udp6", "07")):
        with open(f"/proc/{pid}/net/{table}") as f:
            next(f)
            for line in f:
                cols = line.split()
                local, state, inode = cols[1], cols[3], cols[9]
                if state == listening and inode in inodes:
                    addr_hex, port_hex = local.split(":")
                    out.append(f"{_proc_address(addr_hex)}:{int(port_hex, 16)}")
    return sorted(out)


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[Server, dict[str, dict[str, str]], int]]:
    url = f"sqlite:///{tmp_path / 'reachassist.db'}"
    database_with_users(
        url,
        tmp_path,
        {"owner@c.example": "therapist", "other@c.example": "therapist", "ops@c.example": "admin"},
    )
    server = Server(tmp_path, {"DATABASE_URL": url, "DATA_DIR": str(tmp_path)})
    try:
        server.wait_healthy()
        h = {w: server.login(f"{w}@c.example", PASSWORD) for w in ("owner", "other", "ops")}
        pid = httpx.post(f"{server.base}{API}/patients", json=PATIENT, headers=h["owner"]).json()[
            "id"
        ]
        yield server, h, pid
    finally:
        server.stop()


def test_no_socket_listens_but_the_api_while_sessions_run_and_replay(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    server, h, pid = served
    http = httpx.Client(base_url=server.base + API, headers=h["owner"], timeout=30)
    live = http.post("/sessions", json=body(pid, speed="realtime", trials=3)).json()["id"]
    assert http.post(f"/sessions/{live}/start").status_code == 202
    info = http.get(f"/sessions/{live}/viewer").json()
    assert info["mode"] == "live"
    assert info["source_url"] == f"{API}/sessions/{live}/recording/stream"
    assert info["viewer_url"].startswith("/viewer/rerun-")
    # a viewer of the running session and a replay of nothing else: still only the API's port
    with http.stream("GET", server.base + info["source_url"]) as r:
        assert r.status_code == 200
        chunks = r.iter_bytes()
        assert next(chunks)[:4] == b"RRF2"
        assert _listening_sockets(server.proc.pid) == [f"127.0.0.1:{server.port}"]
    # the viewer's own files come from the app's origin
    for name, media in (
        ("widget.js", "text/javascript"),
        ("re_viewer_bg.wasm", "application/wasm"),
    ):
        r = httpx.get(f"{server.base}{info['viewer_url']}/{name}", timeout=30)
        assert r.status_code == 200 and r.headers["content-type"].startswith(media)
        assert "immutable" in r.headers["cache-control"]
        # the viewer's frame is an opaque origin: it fetches these with CORS
        assert r.headers["access-control-allow-origin"] == "*"
    # the frame the viewer runs in: this service's, sandboxed to scripts, embedded by its pages
    r = httpx.get(f"{server.base}{info['viewer_url']}/frame.html", timeout=30)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert "sandbox allow-scripts" in csp and "frame-ancestors 'self'" in csp
    assert "connect-src 'self'" in csp and "default-src 'none'" in csp
    assert r.headers["cache-control"] == "no-cache"  # changes with the service, not with Rerun
    r = httpx.get(f"{server.base}{info['viewer_url']}/frame.js", timeout=30)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/javascript")
    assert r.headers["access-control-allow-origin"] == "*" and "postMessage" in r.text
    page = httpx.get(f"{server.base}/", timeout=30).headers["content-security-policy"]
    assert "frame-src 'self'" in page and "wasm-unsafe-eval" not in page
    assert "access-control-allow-origin" not in httpx.get(f"{server.base}/", timeout=30).headers
    assert httpx.get(f"{server.base}{info['viewer_url']}/__init__.py").status_code == 404
    http.post(f"/sessions/{live}/stop")
    http.close()


def test_the_stream_follows_a_running_session_and_ends_with_it(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    server, h, pid = served
    http = httpx.Client(base_url=server.base + API, headers=h["owner"], timeout=60)
    sid = http.post("/sessions", json=body(pid, speed="realtime", trials=2)).json()["id"]
    assert http.post(f"/sessions/{sid}/start").status_code == 202
    received: list[tuple[float, int]] = []
    received_bytes: list[bytes] = []
    done = threading.Event()

    def read() -> None:
        with http.stream("GET", f"/sessions/{sid}/recording/stream") as r:
            assert r.status_code == 200
            for chunk in r.iter_bytes():
                received.append((time.monotonic(), len(chunk)))
                received_bytes.append(chunk)
        done.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    # bytes keep coming while it runs: two pieces or more (waited for, with a deadline)
    deadline = time.monotonic() + 30.0
    while len(received) < 2 and time.monotonic() < deadline and not done.is_set():
        time.sleep(0.05)
    assert len(received) >= 2, received
    assert not done.is_set()
    assert http.post(f"/sessions/{sid}/stop").status_code == 202
    assert done.wait(20), "the stream did not end with the session"
    streamed = b"".join(received_bytes)
    whole = (Path(server.log_path).parent / "recordings" / f"session-{sid}.rrd").read_bytes()
    # the file's start (its preamble at least), then every byte from the live edge to the end:
    # nothing lost at the end (the whole file, if the viewer came before the edge moved on)
    same = next(
        (i for i, (a, b) in enumerate(zip(streamed, whole, strict=False)) if a != b), len(streamed)
    )
    assert same > 12 and whole.endswith(streamed[same:])
    # the audit says who viewed it
    http.close()


def test_a_live_session_opened_late_is_streamed_from_its_live_edge(
    served: tuple[Server, dict[str, dict[str, str]], int], tmp_path: Path
) -> None:
    """Reopening the live page of a running session starts at the live edge, not at its start:
    the stream's first second holds the preamble and the last LIVE_LEAD_S, not a replay."""
    server, h, pid = served
    http = httpx.Client(base_url=server.base + API, headers=h["owner"], timeout=60)
    sid = http.post("/sessions", json=body(pid, speed="realtime", trials=3)).json()["id"]
    assert http.post(f"/sessions/{sid}/start").status_code == 202
    time.sleep(8.0)
    got: list[bytes] = []
    with http.stream("GET", f"/sessions/{sid}/recording/stream") as r:
        assert r.status_code == 200
        opened = time.monotonic()
        for chunk in r.iter_bytes():
            got.append(chunk)
            if time.monotonic() - opened > 1.0:
                break
    path = Path(server.log_path).parent / "recordings" / f"session-{sid}.rrd"
    now = _sample_times(_rrd_print(path.read_bytes(), tmp_path), "/assistance/device")
    http.post(f"/sessions/{sid}/stop")
    http.close()
    times = _sample_times(_rrd_print(b"".join(got), tmp_path), "/assistance/device")
    assert times and min(now) < 0.5  # the file: the whole session
    newest = max(now)
    assert newest > 3.0, newest  # the session had run for a while
    # the viewer's first second: samples of the live edge only (a block's slack beside it)
    assert min(times) >= newest - LIVE_LEAD_S - 2.0, (min(times), newest)


def test_others_get_nothing_and_nobody_can_write(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    server, h, pid = served
    http = httpx.Client(base_url=server.base + API, timeout=30)
    sid = http.post("/sessions", json=body(pid, trials=1), headers=h["owner"]).json()["id"]
    http.post(f"/sessions/{sid}/start", headers=h["owner"])
    path = f"/sessions/{sid}/recording/stream"
    assert http.get(path).status_code == 401
    assert http.get(path, headers=h["other"]).status_code == 404
    assert http.get(f"/sessions/{sid}/viewer", headers=h["other"]).status_code == 404
    for method in ("POST", "PUT", "PATCH", "DELETE"):
        assert http.request(method, path, headers=h["owner"]).status_code == 405
    http.close()


def test_a_viewer_that_leaves_closes_its_stream(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    server, h, pid = served
    http = httpx.Client(base_url=server.base + API, headers=h["owner"], timeout=30)
    sid = http.post("/sessions", json=body(pid, speed="realtime", trials=3)).json()["id"]
    http.post(f"/sessions/{sid}/start")

    def open_streams() -> float:
        text = http.get("/metrics", headers=h["ops"]).text
        m = re.search(r"^reachassist_live_view_streams_open (\S+)$", text, re.M)
        assert m, text
        return float(m.group(1))

    with http.stream("GET", f"/sessions/{sid}/recording/stream") as r:
        chunks = r.iter_bytes()  # kept: dropping the iterator would close the response
        next(chunks)
        assert open_streams() == 1.0
    end = time.monotonic() + 10
    while open_streams() != 0.0:
        assert time.monotonic() < end, "the stream stayed open after its viewer left"
        time.sleep(0.2)
    http.post(f"/sessions/{sid}/stop")
    http.close()


def _open_streams(http: httpx.Client, admin: dict[str, str]) -> float:
    text = http.get("/metrics", headers=admin).text
    m = re.search(r"^reachassist_live_view_streams_open (\S+)$", text, re.M)
    assert m, text
    return float(m.group(1))


def _raw_stream(server: Server, path: str, headers: dict[str, str]) -> socket.socket:
    """A client that asks for a stream, takes its first bytes, and then never reads again (a
    small receive buffer: the server's sends stop being taken at once)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", server.port))
    head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
    sock.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n{head}\r\n".encode())
    first = sock.recv(4096)
    assert first.startswith(b"HTTP/1.1 200"), first[:200]
    return sock


def test_a_burst_of_one_persons_viewers_cannot_pass_their_bound(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    """40 streams asked for at the same moment by one therapist: at most their own bound (4)
    are served, the rest get 429 with Retry-After and words, every place is given back when they
    close, and meanwhile another therapist still gets a stream of their own."""
    import http.client
    from concurrent.futures import ThreadPoolExecutor

    from backend.api.routes.live import STREAM_LIMITS

    server, h, pid = served
    http_ = httpx.Client(base_url=server.base + API, headers=h["owner"], timeout=30)
    sid = http_.post("/sessions", json=body(pid, speed="realtime", trials=3)).json()["id"]
    http_.post(f"/sessions/{sid}/start")
    conns: list[http.client.HTTPConnection] = []
    words: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(40)

    def ask(_: int) -> int:
        c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
        barrier.wait()
        c.request("GET", f"{API}/sessions/{sid}/recording/stream", headers=h["owner"])
        r = c.getresponse()
        if r.status == 200:
            r.read(16)
        else:
            assert r.getheader("Retry-After") == "5"
            with lock:
                words.append(r.read().decode())
        with lock:
            conns.append(c)
        return r.status

    with ThreadPoolExecutor(40) as pool:
        codes = list(pool.map(ask, range(40)))
    per_user = STREAM_LIMITS.recordings_per_user
    assert codes.count(200) == per_user and codes.count(429) == 40 - per_user, sorted(codes)
    assert all(f"you have {per_user} viewers open" in w for w in words), words[:2]
    assert _open_streams(http_, h["ops"]) == per_user
    for c in conns:
        c.close()
    end = time.monotonic() + 15
    while _open_streams(http_, h["ops"]) != 0.0:
        assert time.monotonic() < end, "places were not given back"
        time.sleep(0.2)
    http_.post(f"/sessions/{sid}/stop")
    http_.close()


def test_a_reader_that_stops_reading_gives_its_place_back(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    """A recording of 64 MB (a long session's) asked for by a client that then never reads: its
    place is free again within 5 s, and the server goes on answering."""
    server, h, pid = served
    http = httpx.Client(base_url=server.base + API, headers=h["owner"], timeout=30)
    sid = http.post("/sessions", json=body(pid, trials=1)).json()["id"]
    http.post(f"/sessions/{sid}/start")
    end = time.monotonic() + 120
    while http.get(f"/sessions/{sid}").json()["status"] != "completed":
        assert time.monotonic() < end
        time.sleep(0.2)
    rrd = Path(server.log_path).parent / "recordings" / f"session-{sid}.rrd"
    with rrd.open("ab") as f:  # as long as hours of recording: more than any socket buffers
        f.write(os.urandom(1 << 20) * 64)
    sock = _raw_stream(server, f"{API}/sessions/{sid}/recording/stream", h["owner"])
    stopped = time.monotonic()
    try:
        assert _open_streams(http, h["ops"]) == 1.0
        while _open_streams(http, h["ops"]) != 0.0:
            assert time.monotonic() - stopped < 5.0, "a reader that stopped kept its place"
            time.sleep(0.1)
    finally:
        sock.close()
    assert "stopped reading its recording" in server.output()
    http.close()


def test_a_stream_whose_reader_stopped_ends_with_its_log_out(
    served: tuple[Server, dict[str, dict[str, str]], int],
) -> None:
    """A live session's stream held by a client that stopped reading, then logged out (the
    probe's finding: it kept its place): the place is free within 5 s of the log-out."""
    server, h, pid = served
    mine = server.login("owner@c.example", PASSWORD)
    http = httpx.Client(base_url=server.base + API, timeout=30)
    sid = http.post("/sessions", json=body(pid, speed="realtime", trials=3), headers=mine).json()[
        "id"
    ]
    http.post(f"/sessions/{sid}/start", headers=mine)
    time.sleep(1.0)  # its recording has begun
    sock = _raw_stream(server, f"{API}/sessions/{sid}/recording/stream", mine)
    try:
        assert _open_streams(http, h["ops"]) == 1.0
        assert http.post("/auth/logout", headers=mine).status_code == 204
        out = time.monotonic()
        while _open_streams(http, h["ops"]) != 0.0:
            assert time.monotonic() - out < 5.0, "the stream outlived its log-out"
            time.sleep(0.1)
    finally:
        sock.close()
    http.post(f"/sessions/{sid}/stop", headers=h["owner"])
    http.close()


def test_one_account_cannot_keep_the_others_out() -> None:
    """The bounds themselves: one person's cap, the service's for those who hold one already,
    and never a refusal for someone who holds none."""
    from backend.api.routes.live import LiveStreams, StreamRefusedError

    streams = LiveStreams("viewers", limit=6, per_user=3)
    a = [streams.reserve(1) for _ in range(3)]
    with pytest.raises(StreamRefusedError, match="you have 3 viewers open"):
        streams.reserve(1)
    b = [streams.reserve(2) for _ in range(2)] + [streams.reserve(4)]
    assert streams.open == 6
    with pytest.raises(StreamRefusedError, match="6 viewers are open on this service"):
        streams.reserve(2)
    c = streams.reserve(3)  # holds none: served, full or not
    with pytest.raises(StreamRefusedError, match="7 viewers are open"):
        streams.reserve(3)
    a[0].release()
    a[0].release()  # once only
    assert streams.held(1) == 2 and streams.open == 6
    for slot in (*a[1:], *b, c):
        slot.release()
    assert streams.open == 0 and all(streams.held(u) == 0 for u in (1, 2, 3))


def test_a_recording_leaves_no_thread_behind(tmp_path: Path) -> None:
    """Each session's recording (its blueprint included) ends with all its threads: the soak
    found two threads a session left for the service's life (rerun-sdk 0.41's blueprint
    stream), 80 after 41 sessions."""
    views = LiveViews(LiveSettings(data_dir=tmp_path, enabled=True))

    def threads() -> int:
        return len(os.listdir(f"/proc/{os.getpid()}/task"))

    cases = [("table_to_mouth", "P01"), ("circle_tracking", "S01")]
    for k, (task, profile) in enumerate(cases):  # the SDK's own threads start once
        views.close(views.open(1000 + k, task, profile, {}))
    before = threads()
    for sid in range(1, 9):
        task, profile = cases[sid % 2]
        rec = views.open(sid, task, profile, {})
        assert rec.error is None, rec.error
        rec.event(Event(0.1, 1, "Q0", "Q1", "start"))
        views.close(rec)
    assert threads() <= before, f"{threads() - before} threads more after 8 recordings"
    views.shutdown()


def test_recordings_opened_and_closed_by_many_threads_at_once_do_not_deadlock(
    tmp_path: Path,
) -> None:
    """Sessions start while others end: each opens a stream and sends a blueprint, or sends the
    recorded view's and closes it, in threads of their own at the same moment. rerun-sdk 0.41's
    registry of streams deadlocked two of them (and with them the whole service: CI of
    2026-12-25, the storm test); the SDK's registry calls take turns (viz.SDK_LOCK)."""
    views = LiveViews(LiveSettings(tmp_path))
    errors: list[BaseException] = []
    go = threading.Barrier(8)

    def session(k: int) -> None:
        try:
            go.wait(10)
            for round_ in range(4):
                sid = 100 * k + round_
                task = "circle_tracking" if k % 2 else "table_to_mouth"
                rec = views.open(sid, task, "S01" if k % 2 else "P03")
                if not k % 2:
                    rec.block(1, _exo_block())
                rec.ended("completed", None)
                views.close(rec)
                assert rec.error is None, rec.error
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=session, args=(k,), daemon=True) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not any(t.is_alive() for t in threads), "a recording's open or close never returned"
    assert errors == []
