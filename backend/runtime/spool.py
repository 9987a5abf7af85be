"""The spool: what a device worker had made but the service had not stored, written to a file
when the worker lost the service (``DATA_DIR/spool/``), and imported by the service's next start.

A spool file is JSON lines, no pickle (the service reads it back, and a file that could run code
when read is not something to leave in a data directory): a header, then one line per message in
the order the loop made it. Signal blocks are float64 columns, base64 of their bytes. The file is
written beside its final name and renamed when complete (mode 0600, fsynced), so a spool is
either whole or absent.
"""

from __future__ import annotations

import base64
import json
import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.sim.events import Event
from backend.sim.messages import (
    Chunk,
    End,
    Message,
    SettingApplied,
    StatusChange,
    TrialDone,
)
from backend.vocabulary.declare import result_values

FORMAT = "reachassist-spool-1"


@dataclass(frozen=True)
class StoredTrial:
    """A finished trial as the database keeps it: its number, start and result's values."""

    index: int
    t_start: float
    values: dict[str, Any]

    @classmethod
    def of(cls, done: TrialDone) -> StoredTrial:
        rec = done.record
        return cls(rec.index, rec.t_start, result_values(rec.result))


#: what a spool holds, in order (a TrialDone is kept as its StoredTrial)
Spooled = Chunk | Event | StoredTrial | SettingApplied | StatusChange | End


@dataclass(frozen=True)
class SpoolHeader:
    session_id: int
    unit: int
    pid: int
    reason: str  # why the worker spooled (in words)
    t_stop_s: float  # the simulated time of the protective stop (the last tick)
    written_at: float  # time.time()


@dataclass(frozen=True)
class Spool:
    path: Path
    header: SpoolHeader
    items: list[Spooled]


def spool_dir(data_dir: Path) -> Path:
    return data_dir / "spool"


def _line(item: Message | Spooled) -> dict[str, Any]:
    match item:
        case Chunk(trial=trial, block=block):
            names = list(block)
            table = np.ascontiguousarray(np.column_stack([block[n] for n in names]), np.float64)
            return {
                "type": "chunk",
                "trial": trial,
                "columns": names,
                "rows": int(table.shape[0]),
                "data": base64.b64encode(table.tobytes()).decode("ascii"),
            }
        case Event():
            return {"type": "event", **asdict(item)}
        case TrialDone():
            return {"type": "trial", **asdict(StoredTrial.of(item))}
        case StoredTrial():
            return {"type": "trial", **asdict(item)}
        case SettingApplied():
            return {"type": "setting", **asdict(item)}
        case StatusChange(status=status, reason=reason):
            return {"type": "status", "status": status, "reason": reason}
        case End(status=status, reason=reason):
            return {"type": "end", "status": status, "reason": reason}
    raise TypeError(f"not a spool item: {type(item).__name__}")


def _item(d: dict[str, Any]) -> Spooled:
    kind = d.pop("type")
    if kind == "chunk":
        names = [str(n) for n in d["columns"]]
        raw = base64.b64decode(d["data"], validate=True)
        table = np.frombuffer(raw, dtype=np.float64).reshape(int(d["rows"]), len(names))
        return Chunk(int(d["trial"]), {n: table[:, k].copy() for k, n in enumerate(names)})
    if kind == "event":
        return Event(**d)
    if kind == "trial":
        return StoredTrial(int(d["index"]), float(d["t_start"]), dict(d["values"]))
    if kind == "setting":
        return SettingApplied(**d)
    if kind == "status":
        return StatusChange(str(d["status"]), d["reason"])
    if kind == "end":
        return End(str(d["status"]), d["reason"])
    raise ValueError(f"unknown spool line type {kind!r}")


def write_spool(directory: Path, header: SpoolHeader, items: Iterable[Message]) -> Path:
    """Write a complete spool file (atomically) and give its path."""
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    final = directory / f"session-{header.session_id}-{header.pid}.jsonl"
    tmp = final.with_suffix(".partial")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(json.dumps({"format": FORMAT, **asdict(header)}) + "\n")
        for item in items:
            f.write(json.dumps(_line(item)) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, final)
    return final


def read_spool(path: Path) -> Spool:
    """Read a spool file; ``ValueError`` when it is not one (or is damaged)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
        head = json.loads(lines[0])
        if head.pop("format", None) != FORMAT:
            raise ValueError(f"{path.name} is not a {FORMAT} file")
        header = SpoolHeader(**head)
        items = [_item(json.loads(line)) for line in lines[1:] if line.strip()]
    except (OSError, IndexError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path.name} cannot be read: {type(exc).__name__}: {exc}") from None
    return Spool(path, header, items)


def spools(directory: Path, session_id: int | None = None) -> list[Path]:
    """The complete spool files in ``directory`` (of one session, or all), oldest first."""
    if not directory.is_dir():
        return []
    pattern = f"session-{session_id}-*.jsonl" if session_id is not None else "session-*.jsonl"

    def when(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:  # gone meanwhile (imported by another instance)
            return 0.0

    return sorted(directory.glob(pattern), key=when)
