"""The closed vocabularies of the product, each declared once as a ``StrEnum``.

The database's check constraints, the API's schemas and the runtime take their values from here.
Standard library only: every layer may import it.
"""

from __future__ import annotations

from enum import StrEnum

#: a session's speed as a factor of real time: its bounds (a number the API takes, the loop runs)
SPEED_FACTOR_MIN = 0.1
SPEED_FACTOR_MAX = 1000.0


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


#: the kind a trial has in the database until it ends; a trial a stop cut short keeps it (the
#: device's own kinds, "evaluation", "assisted", ..., come with its result)
IN_PROGRESS = "in_progress"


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


class ChangeStatus(StrEnum):
    """What became of a setting changed during a session for the trials to come."""

    ASKED = "asked"  # waits for the trial under way to end
    APPLIED = "applied"  # taken by the loop between trials: holds from its trial on
    REFUSED = "refused"  # the loop could not take it (its reason)
    NOT_APPLIED = "not_applied"  # the session ended before a trial did
    REPLACED = "replaced"  # a later change at the same rest took its place: it never held


class Severity(StrEnum):
    """How impaired a patient's arm is, as the dashboard says it (derived by
    ``services.glance``; the session form's presets are declared per severity)."""

    SEVERE = "severe"
    MODERATE = "moderate"
    MILD = "mild"


class CohortId(StrEnum):
    """The virtual patients' ids: seed 1's cohort (P01-P15), seed 2's subjects (S01-S08), the
    healthy reference H00 and seed 1's eight case studies. Their parameters are
    ``backend.sim.cohort``'s (a test checks that both name the same patients)."""

    P01 = "P01"
    P02 = "P02"
    P03 = "P03"
    P04 = "P04"
    P05 = "P05"
    P06 = "P06"
    P07 = "P07"
    P08 = "P08"
    P09 = "P09"
    P10 = "P10"
    P11 = "P11"
    P12 = "P12"
    P13 = "P13"
    P14 = "P14"
    P15 = "P15"
    S01 = "S01"
    S02 = "S02"
    S03 = "S03"
    S04 = "S04"
    S05 = "S05"
    S06 = "S06"
    S07 = "S07"
    S08 = "S08"
    H00 = "H00"
    # seed 1's case studies (Table 8): case, severity, number, task (T1 pick-and-place, T2
    # table-to-mouth)
    C1_SEVERE_1_T1 = "C1-severe-1-T1"
    C1_SEVERE_2_T1 = "C1-severe-2-T1"
    C2_MILD_1_T1 = "C2-mild-1-T1"
    C2_MILD_2_T1 = "C2-mild-2-T1"
    C1_SEVERE_1_T2 = "C1-severe-1-T2"
    C1_SEVERE_2_T2 = "C1-severe-2-T2"
    C2_MILD_1_T2 = "C2-mild-1-T2"
    C2_MILD_2_T2 = "C2-mild-2-T2"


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
