"""The device worker: one process per device unit in use, running the one closed loop
(``backend.devices.play.run_protocol``) for the session on that unit.

The worker holds the simulated plant, the virtual patient, the controllers and the safety
envelope; it never touches the database. Three threads:

- the **loop** (the main thread): the compiled 1 kHz loop, paced by a
  :class:`~backend.runtime.pacing.Pacer` that also reads the e-stop word every tick. Its hooks
  put messages into the :class:`Outbox` and never wait on I/O (as fast as possible they may
  wait for the service to store, as the thread runtime waits for its writer);
- the **listener**: receives the service's commands and heartbeats, sends the worker's beat
  every 50 ms, and is the **watchdog**. No heartbeat for 250 ms from a service that is stopped
  or all asleep (hung), or for 1 s from one whose threads are runnable (working, or starved of
  CPU by the machine: ``backend.runtime.procstate``), and it asks the loop for a protective
  stop: zero assistance, the arm held, the session paused with the reason in words. A service
  that answers again finds the session there, its trials kept, for the therapist to resume.
  One silent for ``WorkerArgs.hold_s`` more (30 s), or whose channel closed (it died), is
  gone: the worker writes every message it has not stored to a spool file and exits;
- the **sender**: writes the outbox to the pipe (the only thread that may block on it).

A message leaves the outbox only when the service says it has stored it (``Heartbeat.stored``),
so nothing is lost between the two: what is unstored when the service dies is in the spool.
"""

from __future__ import annotations

import gc
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path

from backend.core.memory import release_free_memory
from backend.devices.play import run_protocol
from backend.devices.registry import devices
from backend.runtime.channel import (
    HEARTBEAT_PERIOD_S,
    SERVICE_BUSY_GRACE_S,
    ChangeSetting,
    Command,
    Delivery,
    Heartbeat,
    Pause,
    ProtectiveStop,
    Report,
    Resume,
    SessionConfig,
    Stop,
    WorkerArgs,
    WorkerBeat,
    raise_priority,
)
from backend.runtime.pacing import Pacer, SharedEstop, speed_factor, waits_for_the_writer
from backend.runtime.procstate import BusyGrace
from backend.runtime.spool import SpoolHeader, write_spool
from backend.sim import signal_codec
from backend.sim.events import Event
from backend.sim.loop import LoopHooks, SettingChange, SettingsBox, StopFlag
from backend.sim.messages import (
    Chunk,
    End,
    Message,
    SettingApplied,
    StatusChange,
    TrialDone,
)
from backend.sim.results import TrialRecord

log = logging.getLogger(__name__)

devices()  # the device modules are imported here: a worker forked from the forkserver has them

#: how long the loop may wait for the service to store (as fast as possible only)
WRITER_WAIT_S = 10.0
#: after its end, how long the worker waits for the service to store everything it sent
END_WAIT_S = 30.0
#: a listener that wakes later than this after its planned time was itself held by the machine
OVERSLEEP_S = 0.02
#: while a silent service is busy, how often its threads are looked at again
BUSY_LOOK_S = 0.01
#: exit codes (the service reads them; a signal shows as a negative code)
EXIT_DONE, EXIT_SPOOLED, EXIT_FAILED = 0, 3, 4


class SessionPlayer:
    """What plays a session's protocol, in either runtime (the thread runtime's session run and
    the device worker): its pacer and stop flag, and the loop's hooks as methods."""

    pacer: Pacer
    flag: StopFlag
    #: the therapist's setting changes, taken by the loop between trials
    settings: SettingsBox

    def _sink(self, trial_index: int, block: dict) -> bool:  # type: ignore[type-arg]
        raise NotImplementedError

    def _on_event(self, ev: Event) -> None:
        raise NotImplementedError

    def _on_trial(self, rec: TrialRecord) -> None:
        raise NotImplementedError

    def _on_protective_stop(self, reason: str) -> bool:
        raise NotImplementedError

    def _on_setting(self, applied: SettingApplied) -> None:
        raise NotImplementedError

    def play(self, config: SessionConfig) -> tuple[str, str | None]:
        """Play the protocol through this player's hooks; its end: the session's status and why.
        A protective stop ends ``stopped`` with its reason, a failure ``failed``."""
        hooks = LoopHooks(
            pace=self.pacer,
            stop=self.flag,
            sink=self._sink,
            on_event=self._on_event,
            on_trial=self._on_trial,
            on_protective_stop=self._on_protective_stop,
            settings=self.settings,
            on_setting=self._on_setting,
            keep_signals=False,  # the sink has had every sample: the service stores them
        )
        c = config
        try:
            result = run_protocol(
                c.task, c.sim_profile, c.controller, trials=c.trials, seed=c.seed, hooks=hooks,
                **c.params,
            )  # fmt: skip
        except Exception as exc:  # a failure of the loop ends the session as failed
            return "failed", f"{type(exc).__name__}: {exc}"
        finally:
            self.pacer.finish()
        if result.status == "protective_stop":
            return "stopped", f"protective stop: {result.stop_reason}"
        return result.status, result.stop_reason


class Outbox:
    """The worker's messages, numbered, kept until the service has stored them.

    At most ``window`` may be unstored; past it a message is still kept (nothing is dropped) but
    the loop is told to stop protectively, as the thread runtime's full queue is."""

    def __init__(self, window: int, interrupted: Callable[[], bool] | None = None) -> None:
        self.window = window
        self._interrupted = interrupted  # an e-stop or a stop: waiting for room is over
        self._cond = threading.Condition()
        self._unstored: deque[Delivery] = deque()
        self._seq = 0
        self.to_send: queue.SimpleQueue[Report | None] = queue.SimpleQueue()
        self.closed = False  # the service is gone: keep everything, wait for nothing

    def put(self, message: Message, wait_s: float | None = None) -> bool:
        """Keep and send ``message``; False when the window was full (after ``wait_s``)."""
        within = True
        with self._cond:
            if len(self._unstored) >= self.window and not self.closed:
                deadline = time.monotonic() + (wait_s or 0.0)
                while len(self._unstored) >= self.window and not self.closed:
                    if self._interrupted is not None and self._interrupted():
                        break  # kept all the same; the loop ends at its next tick
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        within = False
                        break
                    self._cond.wait(min(left, 0.005))
            self._seq += 1
            item = Delivery(self._seq, message)
            self._unstored.append(item)
        self.to_send.put(item)
        return within

    def stored(self, upto: int) -> None:
        with self._cond:
            while self._unstored and self._unstored[0].seq <= upto:
                self._unstored.popleft()
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()

    def wake(self) -> None:
        """A waiting put looks again (a stop came)."""
        with self._cond:
            self._cond.notify_all()

    def unstored(self) -> list[Delivery]:
        with self._cond:
            return list(self._unstored)

    def wait_all_stored(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._unstored and not self.closed:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return False
                self._cond.wait(min(left, 0.05))
            return not self._unstored


class Worker(SessionPlayer):
    def __init__(self, args: WorkerArgs, conn: Connection, estop: SharedEstop) -> None:
        self.args = args
        self.conn = conn
        self.flag = StopFlag()
        self.settings = SettingsBox()
        self.estop = estop
        self.pacer = Pacer(speed_factor(args.config.speed), self.flag, estop)
        self.outbox = Outbox(args.window, self._ending)
        self.orphaned: str | None = None  # why the service counts as gone
        #: since when the service has been silent past its grace (the arm held), if it is
        self.unheard_since: float | None = None
        self.t_s = 0.0
        self.done = threading.Event()
        self._listener = threading.Thread(target=self._listen, name="worker-listener", daemon=True)
        self._sender = threading.Thread(target=self._send, name="worker-sender", daemon=True)

    def _ending(self) -> bool:
        return self.estop.pressed or self.flag.kind in ("stop", "estop")

    def _sync_estop(self) -> None:
        """The word into the loop's flag (the pacer does it every tick; this covers the time
        before the first tick and a loop held in a hook)."""
        if self.estop.pressed and self.flag.kind != "estop":
            self.flag.estop(self.estop.pressed_by())

    # -- the loop's hooks (the main thread) ----------------------------------------------------

    @property
    def _wait_s(self) -> float | None:
        return WRITER_WAIT_S if waits_for_the_writer(self.pacer.factor) else None

    def _sink(self, trial_index: int, block: dict) -> bool:  # type: ignore[type-arg]
        if len(block["t"]):
            self.t_s = float(block["t"][-1])
        return self.outbox.put(Chunk(trial_index, block), self._wait_s)

    def _on_event(self, ev: Event) -> None:
        if not self.outbox.put(ev, self._wait_s):
            self.flag.protective("the service fell behind storing the session (window full)")

    def _on_trial(self, rec: TrialRecord) -> None:
        if not self.outbox.put(TrialDone(rec), self._wait_s):
            self.flag.protective("the service fell behind storing the session (window full)")

    def _on_setting(self, applied: SettingApplied) -> None:
        if not self.outbox.put(applied, self._wait_s):
            self.flag.protective("the service fell behind storing the session (window full)")

    def _on_protective_stop(self, reason: str) -> bool:
        """Hold the arm until the operator resumes or ends; the watchdog ends the hold."""
        if self.orphaned:
            return False
        self.pacer.pause()
        self._sync_estop()
        # a stop, an e-stop or the watchdog may have come between the check and the pause:
        # their resume would have been undone by it
        if self.orphaned or self.flag.kind in ("stop", "estop"):
            self.pacer.resume()
            return False
        self.outbox.put(StatusChange("paused", f"protective stop: {reason}"), 0.0)
        self.pacer.hold()
        return not self.orphaned and self.flag.kind not in ("stop", "estop")

    def run(self) -> int:
        self._sender.start()
        self._listener.start()
        c = self.args.config
        self._sync_estop()  # pressed while the worker started: the first tick applies zero
        status, reason = self.play(c)
        if self.orphaned:
            status = "interrupted"
        self.outbox.put(End(status, reason), 0.0)
        stored = self.outbox.wait_all_stored(END_WAIT_S)
        self._beat()  # the last beat carries the e-stop's figures: sent before the worker exits
        self.outbox.to_send.put(None)
        self._sender.join(1.0)
        if stored and not self.orphaned:
            self.done.set()
            return EXIT_DONE
        why = self.orphaned or f"the service did not store the session's end in {END_WAIT_S} s"
        self._spool(why)
        self.done.set()
        return EXIT_SPOOLED

    def _spool(self, why: str) -> None:
        pending = self.outbox.unstored()
        header = SpoolHeader(
            session_id=self.args.session_id,
            unit=self.args.unit,
            pid=os.getpid(),
            reason=why,
            t_stop_s=self.t_s,
            written_at=time.time(),
        )
        path = write_spool(Path(self.args.spool_dir), header, [d.message for d in pending])
        log.warning(
            "session %s: %s; %d messages spooled to %s", header.session_id, why, len(pending), path
        )

    # -- the listener: commands, heartbeats, watchdog ------------------------------------------

    def _beat(self) -> None:
        p = self.pacer
        self.outbox.to_send.put(
            WorkerBeat(p.misses, p.windows, p.max_lag_s, p.paused, p.estop_zeroed_at)
        )

    def _orphan(self, why: str) -> None:
        """The service is gone: zero assistance and hold (a protective stop), end the loop."""
        if self.orphaned:
            return
        self.orphaned = why
        self.outbox.close()
        self.flag.protective(f"the service stopped answering: {why}")
        self.pacer.resume()  # a paused or held loop runs its protective tick now

    def _hold_for_the_service(self, silent: float) -> None:
        """The service has not answered: a protective stop (zero assistance, the arm held, the
        session paused) that the therapist resumes once it answers again."""
        self.unheard_since = time.monotonic()
        log.warning(
            "session %s: no heartbeat for %.0f ms: the arm is held until the service answers "
            "(up to %.0f s)",
            self.args.session_id,
            1e3 * silent,
            self.args.hold_s,
        )
        self.flag.protective(
            f"the service did not answer for {1e3 * silent:.0f} ms (the computer was too "
            "busy); the arm was held and the trials so far are kept: resume when ready"
        )

    def _heard_again(self) -> None:
        since, self.unheard_since = self.unheard_since, None
        if since is not None:
            log.warning(
                "session %s: the service answers again after %.1f s: the arm stays held until "
                "the therapist resumes",
                self.args.session_id,
                time.monotonic() - since,
            )

    def _handle(self, cmd: Command) -> None:
        match cmd:
            case Heartbeat(stored=n):
                self.outbox.stored(n)
            case Pause():
                self.pacer.pause()
            case Resume():
                self.pacer.resume()
            case Stop():
                self.flag.stop()
                self.pacer.resume()
                self.outbox.wake()
            case ProtectiveStop(reason=reason):
                self.flag.protective(reason)
            case ChangeSetting(change_id=cid, name=name, value=value):
                self.settings.ask(SettingChange(cid, name, value))

    def _listen(self) -> None:
        timeout = self.args.heartbeat_timeout_s
        # a silent service whose threads are runnable is starved by the machine, not hung: it
        # has until SERVICE_BUSY_GRACE_S in all; stopped (SIGSTOP) or all asleep: hung now
        grace = BusyGrace(
            self.args.service_pid,
            SERVICE_BUSY_GRACE_S,
            lambda silent: log.warning(
                "session %s: no heartbeat for %.0f ms, but the service is working: waiting up "
                "to %.0f ms",
                self.args.session_id,
                1e3 * silent,
                1e3 * SERVICE_BUSY_GRACE_S,
            ),
        )
        last_heard = time.monotonic()
        next_beat = last_heard
        deadline = last_heard + timeout  # the heartbeat is overdue after this
        while not self.done.is_set():
            now = time.monotonic()
            # sleep until a beat is due or the heartbeat is overdue, whichever comes first
            wait = max(0.0, min(next_beat, deadline) - now)
            planned = now + wait
            try:
                while self.conn.poll(wait):
                    self._handle(self.conn.recv())
                    last_heard = time.monotonic()
                    deadline = last_heard + timeout
                    wait = 0.0
                    self._heard_again()
            except (EOFError, OSError):
                self._orphan("the channel to the service closed")
                return
            self._sync_estop()
            now = time.monotonic()
            late = now - planned
            if late > OVERSLEEP_S:
                # this worker was not running (the machine gave its CPU to others): the time
                # it could not listen is not the service's silence
                last_heard += late
                deadline += late
            if now > deadline:
                silent = now - last_heard
                if self.unheard_since is not None:
                    if now - self.unheard_since >= self.args.hold_s:
                        self._orphan(f"no heartbeat from the service for {1e3 * silent:.0f} ms")
                        return
                elif not grace.allows(silent):
                    self._hold_for_the_service(silent)
                deadline = now + BUSY_LOOK_S  # working, or waiting for a CPU: look again soon
            if now >= next_beat:
                self._beat()
                next_beat = now + HEARTBEAT_PERIOD_S

    # -- the sender ------------------------------------------------------------------------

    def _send(self) -> None:
        while True:
            item = self.outbox.to_send.get()
            if item is None or self.orphaned:
                return
            if isinstance(item, Delivery) and isinstance(item.message, Chunk):
                # encoded here, off the loop's thread, not by the service's writer
                chunk = item.message
                data = signal_codec.encode(chunk.block)
                item = Delivery(item.seq, Chunk(chunk.trial, chunk.block, data))
            try:
                self.conn.send(item)
            except (BrokenPipeError, EOFError, OSError):
                self._orphan("the channel to the service closed")
                return
            if isinstance(item, Delivery) and isinstance(item.message, TrialDone):
                # a trial's end freed its buffers (its samples, the result's arrays): their
                # pages go back here, off the loop's thread, so that the worker's memory is
                # its first trial's all session long (backend.core.memory)
                release_free_memory()


def main(args: WorkerArgs, conn: Connection, estop: SharedEstop) -> None:
    """The worker process's entry (``multiprocessing``'s target)."""
    # the service's Ctrl-C reaches its whole process group: the worker ends when the service
    # tells it (or when it stops hearing it), not on the terminal's signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # what the worker inherits from the fork server (numpy, scipy, MuJoCo, the loop's modules:
    # ~200 000 objects) is never scanned by the garbage collector: a full collection would hold
    # the loop for a hundred milliseconds
    gc.freeze()
    # its listener hears heartbeats and commands within 1 ms of the loop's own Python work
    sys.setswitchinterval(0.001)
    logging.basicConfig(level=logging.WARNING, format="device worker %(process)d: %(message)s")
    raise_priority("the device worker")  # its threads inherit it
    code = Worker(args, conn, estop).run()
    conn.close()
    os._exit(code)  # the sender may be blocked on a pipe nobody reads: do not wait for it
