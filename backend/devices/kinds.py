"""The closed vocabularies of the product, each declared once as a ``StrEnum``.

The database's check constraints, the API's schemas and the runtime take their values from here.
Standard library only: every layer may import it.
"""

from __future__ import annotations

from enum import StrEnum


class Device(StrEnum):
    """A kind of rehabilitation device (one :class:`~backend.devices.registry.DeviceSpec` each)."""

    EXOSKELETON = "exoskeleton"
    END_EFFECTOR = "end_effector"


class Task(StrEnum):
    """A therapy task; each is played on one device kind."""

    PICK_AND_PLACE = "pick_and_place"
    TABLE_TO_MOUTH = "table_to_mouth"
    CIRCLE_TRACKING = "circle_tracking"


class Controller(StrEnum):
    """An assistance controller (which devices run it: the registry)."""

    FASF_AAN = "fasf_aan"
    RANKED = "ranked"
    MOTION_TREND = "motion_trend"
    PASSIVE = "passive"
    NONE = "none"


class SessionStatus(StrEnum):
    """Where a session is in its life."""

    CONFIGURED = "configured"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    STOPPED = "stopped"
    E_STOPPED = "e_stopped"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def active(self) -> bool:
        """The device can still move the arm (what an emergency stop is for)."""
        return self in (SessionStatus.RUNNING, SessionStatus.PAUSED)

    @property
    def words(self) -> str:
        """The status as a therapist reads it."""
        return _STATUS_WORDS[self.value]

    @property
    def terminal(self) -> bool:
        return self not in (
            SessionStatus.CONFIGURED,
            SessionStatus.RUNNING,
            SessionStatus.PAUSED,
        )


_STATUS_WORDS = {
    "configured": "ready to start",
    "running": "running",
    "paused": "paused",
    "completed": "completed",
    "stopped": "stopped",
    "e_stopped": "emergency-stopped",
    "failed": "failed",
    "interrupted": "interrupted",
}


def values(enum: type[StrEnum]) -> tuple[str, ...]:
    """The enum's values in declaration order (for check constraints and messages)."""
    return tuple(m.value for m in enum)
