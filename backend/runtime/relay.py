"""Commands for a session that runs on another service instance, relayed through PostgreSQL.

Several instances may share one PostgreSQL database (docs/operations.md). A session runs on the
instance that started it (its device worker is a child of that instance), but a therapist's
request - a stop, a pause, an e-stop, a setting for the trials to come - may reach any
instance. The instance that receives it
and does not run the session sends it on with ``NOTIFY`` on one channel; every instance listens
on that channel on a connection of its own and carries out the commands for the sessions it
runs. The e-stop then takes the same path as a local one (the shared-memory word of the worker)
a few milliseconds later. The request was authenticated, authorized and audited by the instance
that received it; the payload is checked again here (a known action, integer ids).
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal

from sqlalchemy import Engine, text
from sqlalchemy.engine import make_url

log = logging.getLogger(__name__)

CHANNEL = "reachassist_session_commands"
Action = Literal["pause", "resume", "stop", "estop", "change"]
ACTIONS: tuple[Action, ...] = ("pause", "resume", "stop", "estop", "change")


@dataclass(frozen=True)
class SettingPayload:
    """A ``change``'s setting: the stored request, the parameter and its new value."""

    change_id: int
    name: str
    value: float


@dataclass(frozen=True)
class RelayedCommand:
    session_id: int
    action: Action
    who: str  # the user who asked (an e-stop's "stopped by")
    sender: str  # the instance that received the request
    setting: SettingPayload | None = None  # a "change" only

    def payload(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def parse(cls, payload: str) -> RelayedCommand:
        d = json.loads(payload)
        action = d["action"]
        if action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}")
        setting = None
        if action == "change":
            st = d["setting"]
            value = st["value"]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError("a change's value must be a number")
            setting = SettingPayload(int(st["change_id"]), str(st["name"])[:40], float(value))
        return cls(
            int(d["session_id"]), action, str(d["who"])[:254], str(d["sender"])[:200], setting
        )


class CommandRelay:
    """Sends commands to the other instances and receives theirs (``execute``)."""

    def __init__(
        self, engine: Engine, instance: str, execute: Callable[[RelayedCommand], None]
    ) -> None:
        self.engine = engine
        self.instance = instance
        self._execute = execute
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._listen, name="command-relay", daemon=True)

    def start(self, timeout: float = 10.0) -> None:
        self._thread.start()
        self._ready.wait(timeout)

    def send(self, command: RelayedCommand) -> None:
        with self.engine.connect() as conn:
            conn.execute(
                text("SELECT pg_notify(:channel, :payload)"),
                {"channel": CHANNEL, "payload": command.payload()},
            )
            conn.commit()

    def _conninfo(self) -> str:
        url = make_url(self.engine.url).set(drivername="postgresql")
        return url.render_as_string(hide_password=False)

    def _listen(self) -> None:
        import psycopg

        while not self._stop.is_set():
            try:
                with psycopg.connect(self._conninfo(), autocommit=True) as conn:
                    conn.execute(f"LISTEN {CHANNEL}")
                    self._ready.set()
                    while not self._stop.is_set():
                        for note in conn.notifies(timeout=0.5):
                            self._take(note.payload)
            except Exception:  # the database went away: listen again when it is back
                if not self._stop.is_set():
                    log.exception("the command relay lost its connection; reconnecting")
                    self._stop.wait(1.0)

    def _take(self, payload: str) -> None:
        try:
            command = RelayedCommand.parse(payload)
        except (ValueError, KeyError, TypeError) as exc:
            log.warning("a relayed command was refused: %s", exc)
            return
        if command.sender == self.instance:
            return
        try:
            self._execute(command)
        except Exception:
            log.exception("relayed %s of session %s", command.action, command.session_id)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
