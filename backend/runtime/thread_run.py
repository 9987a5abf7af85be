"""The loop as a thread of the service (``SESSION_RUNTIME=thread``: tests, the embedded case):
the same loop code as a device worker's, with its writer thread beside it."""

from __future__ import annotations

import queue
import threading
from typing import Any

from sqlalchemy.orm import Session as OrmSession
from sqlalchemy.orm import sessionmaker

from backend.runtime import worker as worker_module
from backend.runtime.channel import (
    SessionConfig,
)
from backend.runtime.live import LiveViews, SessionRecording
from backend.runtime.pacing import Pacer, SharedEstop, speed_factor, waits_for_the_writer
from backend.runtime.run import QUEUE_SIZE, WRITER_WAIT_S, Runtime, SessionRun, follow
from backend.runtime.writer import SessionWriter, join_if_started
from backend.sim.events import Event
from backend.sim.loop import SettingChange, SettingsBox, StopFlag
from backend.sim.messages import (
    Chunk,
    End,
    Message,
    SettingApplied,
    StatusChange,
    TrialDone,
)
from backend.sim.results import TrialRecord


class ThreadSessionRun(SessionRun, worker_module.SessionPlayer):
    """The loop as a thread of the service (``SESSION_RUNTIME=thread``), and its writer."""

    runtime: Runtime = "thread"

    def __init__(
        self,
        session_id: int,
        config: SessionConfig,
        factory: sessionmaker[OrmSession],
        *,
        unit: int = 1,
        queue_size: int = QUEUE_SIZE,
        recording: SessionRecording | None = None,
        views: LiveViews | None = None,
    ) -> None:
        super().__init__(session_id, config, unit)
        self.flag = StopFlag()
        self.settings = SettingsBox()
        # the e-stop as a word too (in this process's memory): the pacer puts it back into the
        # flag every tick, whatever another thread wrote there meanwhile
        self._estop = SharedEstop()
        self.pacer = Pacer(speed_factor(config.speed), self.flag, self._estop)
        self.writer = SessionWriter(
            session_id,
            config,
            self.spec.kind,
            factory,
            maxsize=queue_size,
            recording=recording,
            views=views,
            on_failure=self.flag.protective,
        )
        self._loop = threading.Thread(
            target=self._run_loop, name=f"session-{session_id}", daemon=True
        )

    def start(self) -> None:
        self.writer.start()
        self._loop.start()

    def join(self, timeout: float | None = None) -> None:
        join_if_started(self._loop, timeout)
        self.writer.join(timeout)

    def _running(self) -> bool:
        return self._loop.is_alive()

    @property
    def misses(self) -> int:
        return self.pacer.misses

    @property
    def windows(self) -> int:
        return self.pacer.windows

    @property
    def max_lag_s(self) -> float:
        return self.pacer.max_lag_s

    @property
    def estop_zeroed_at(self) -> float | None:
        return self.pacer.estop_zeroed_at

    @property
    def paused(self) -> bool:
        return self.pacer.paused

    # -- the control loop's side: never blocks ------------------------------------------------

    def _offer(self, item: Message) -> bool:
        """Hand an item to the writer; a full queue is a protective stop.

        In real time (or slower) the loop never waits. As fast as possible, or at a factor
        faster than real time, the simulated world may wait for the writer, as it waits for
        nothing else: up to WRITER_WAIT_S, after which the writer counts as stuck.
        """
        follow(self.live, self.spec, item)
        try:
            if waits_for_the_writer(self.pacer.factor):
                self.writer.queue.put(item, timeout=WRITER_WAIT_S)
            else:
                self.writer.queue.put_nowait(item)
        except queue.Full:
            self.flag.protective("the sample writer fell behind (queue full)")
            return False
        return True

    def _sink(self, trial_index: int, block: dict[str, Any]) -> bool:
        return self._offer(Chunk(trial_index, block))

    def _on_event(self, ev: Event) -> None:
        self._offer(ev)

    def _on_trial(self, rec: TrialRecord) -> None:
        self._offer(TrialDone(rec))

    def _on_setting(self, applied: SettingApplied) -> None:
        self._offer(applied)

    def _on_protective_stop(self, reason: str) -> bool:
        """The device holds (simulated time stands still) until the operator resumes or ends."""
        self.pacer.pause()
        item = StatusChange("paused", f"protective stop: {reason}")
        follow(self.live, self.spec, item)
        while self.flag.kind not in ("stop", "estop"):
            try:
                self.writer.queue.put(item, timeout=0.1)  # the loop holds anyway: safe here
                break
            except queue.Full:
                continue
        self.pacer.hold()
        if self.flag.kind in ("stop", "estop"):
            return False
        self.live.status, self.live.reason = "running", None
        return True

    def _run_loop(self) -> None:
        status, reason = self.play(self.config)
        end = End(status, reason)
        follow(self.live, self.spec, end)
        self.writer.queue.put(end)  # the one blocking put, after the loop

    # -- commands from the service -------------------------------------------------------------

    def pause(self) -> None:
        self.pacer.pause()
        self.live.status = "paused"

    def resume(self) -> None:
        self.pacer.resume()
        self.live.status = "running"

    def stop(self) -> None:
        self.flag.stop()
        self.pacer.resume()

    def estop(self, who: str) -> None:
        self._estop.press(who)
        self.flag.estop(who)  # zero assistance at the next control tick
        self.pacer.resume()

    def protective(self, reason: str) -> None:
        self.flag.protective(reason)

    def change_setting(self, change_id: int, name: str, value: float) -> None:
        self.settings.ask(SettingChange(change_id, name, value))
