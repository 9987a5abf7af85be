"""What each device's trial produces, declared once: the stored, served and reported measures.

:class:`ExoTrialResult` is a trial of pick-and-place or table-to-mouth (seed 1: time, movement
quality, functional ability, assistance); :class:`CircleLapResult` a lap of circle tracking
(seed 2: path error and assistance forces, eqs. 34-36). The runtime builds these objects, the
``trial`` table stores their fields (``measures``), ``GET /sessions/{id}/trials`` serves them and
the reports print them, all from these declarations (``backend.vocabulary.declare.measures_of``).

:class:`TrialRecord` is one finished trial as the loop hands it on: its result plus what is
needed around it (start time, automaton events, phases, the full-rate signals).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.sim.events import Event
from backend.vocabulary.declare import measure, result_values
from backend.vocabulary.kinds import IN_PROGRESS

#: a trial's kind in words: the service stores IN_PROGRESS until a trial ends
KIND_WORDS = ((IN_PROGRESS, "not finished"),)


@dataclass(frozen=True)
class ExoTrialResult:
    """One trial on the exoskeleton (seed 1)."""

    index: int = measure("Trial", "", "Trial number in the session (1 is the first).", "d")
    kind: str = measure(
        "Kind",
        "",
        "evaluation: the device gave no assistance (the first trial of FASF-AAN and ranked "
        "sessions measures the patient unassisted); assisted: the device could help; not "
        "finished: the session ended during the trial.",
        "s",
        words=KIND_WORDS,
    )
    completed: bool = measure("Completed", "", "Every phase of the task was reached.", "b")
    completion_time_s: float = measure("Time", "s", "Time to complete the task.", ".1f")
    q_rms: float = measure(
        "Movement error",
        "",
        "Quality of movement: RMS error against a healthy movement (0 = healthy).",
        ".3f",
        level="advanced",
        source="seed 1 section III.B",
    )
    theta_t: float = measure(
        "Time score",
        "0-1",
        "How fast the task was done (1 = healthy time).",
        ".2f",
        level="advanced",
    )
    theta_p: float = measure(
        "Movement score",
        "0-1",
        "How well the arm moved (1 = healthy movement).",
        ".2f",
        level="advanced",
    )
    fa: float = measure(
        "Functional ability",
        "0-4",
        "0: could not do the task; 4: as fast and as accurate as the healthy reference "
        "(the ARAT's 0-3 levels of time and of movement quality, combined).",
        ".2f",
        source="the fuzzy estimate of seed 1 eqs. 3-6",
    )
    time_level: int = measure(
        "ARAT time level", "0-3", "The ARAT level of the completion time.", "d", level="advanced"
    )
    qom_level: int = measure(
        "ARAT movement level",
        "0-3",
        "The ARAT level of the quality of movement.",
        "d",
        level="advanced",
    )
    ranked_level: int = measure(
        "Ranked level",
        "0-3",
        "The level the ranked controller assists from.",
        "d",
        level="advanced",
    )
    tau_aan_nm: float = measure(
        "Assistance set",
        "N·m",
        "The assistance torque set for this trial from the last functional ability.",
        ".2f",
        level="advanced",
        source="seed 1 eq. 7",
    )
    assistance_pct: float = measure(
        "Assistance given",
        "% of max",
        "The help the trial got: the device's assistive torque averaged over the whole trial "
        "(nothing while it did not assist), as a share of the maximum assistance.",
        ".1f",
        source="tau0 of seed 1 eq. 7",
    )
    assistance_nm: float = measure(
        "Assistance given",
        "N·m",
        "The device's assistive torque averaged over the whole trial (nothing while it did not "
        "assist).",
        ".2f",
        level="advanced",  # the same help as the % of the maximum (the charts draw it in N·m)
    )
    assisted_time_s: float = measure(
        "Assistance on", "s", "How long the device assisted during the trial.", ".1f"
    )
    assisted_time_pct: float = measure(
        "Assistance on", "% of trial", "The share of the trial the device assisted.", ".0f"
    )
    torque_pct: float = measure(
        "Assistance while it assisted",
        "% of max",
        "The device's mean torque while it assisted, as a share of the maximum assistance: "
        'high with a short help too (read it with "Assistance on").',
        ".1f",
        source="tau0 of seed 1 eq. 7; seed 1 Table VIII",
    )
    mean_torque_nm: float = measure(
        "Torque while it assisted",
        "N·m",
        "The device's mean torque while it assisted.",
        ".2f",
        level="advanced",
    )
    peak_torque_nm: float = measure(
        "Peak torque", "N·m", "Largest torque the device applied.", ".2f", level="advanced"
    )
    mean_torque_trial_nm: float = measure(
        "Mean torque, whole trial",
        "N·m",
        "The device's mean torque over the movement of the trial, whether it assisted or not "
        "(what it applies while it does not assist is what keeps it transparent).",
        ".2f",
        level="advanced",
    )


@dataclass(frozen=True)
class CircleLapResult:
    """One lap of circle tracking on the end effector (seed 2, eqs. 34-36: the mean norms in
    mm and N as the headline, the paper's mean-squared forms beside them, named so)."""

    index: int = measure("Lap", "", "Lap number in the session (1 is the first).", "d")
    kind: str = measure(
        "Kind",
        "",
        "assisted: the force field could help; unassisted: the device was transparent; not "
        "finished: the session ended during the lap.",
        "s",
        words=KIND_WORDS,
    )
    completed: bool = measure("Completed", "", "The hand went once round the circle.", "b")
    lap_time_s: float = measure("Lap time", "s", "Time the lap took.", ".1f")
    subject_mode: str = measure(
        "How the simulated patient moved",
        "",
        "What the simulated patient was set to do in this lap: move well, stray from the path, "
        "or let the robot do the work.",
        "s",
        words=(
            ("active", "moved well"),
            ("poor", "strayed from the path"),
            ("slacking", "let the robot do the work"),
        ),
    )
    mae_mm: float = measure(
        "Mean distance from the path",
        "mm",
        "Mean distance of the hand from the circle.",
        ".1f",
        source="MAE, seed 2 eq. 34, as a mean norm",
    )
    max_deviation_mm: float = measure(
        "Largest distance from the path",
        "mm",
        "The farthest the hand strayed from the circle.",
        ".1f",
    )
    anaf_n: float = measure(
        "Mean guiding force",
        "N",
        "Mean force pulling the hand back to the path.",
        ".2f",
        source="ANAF, seed 2 eq. 35, as a mean norm",
    )
    ataf_n: float = measure(
        "Mean pushing force",
        "N",
        "Mean force pushing the hand along the path.",
        ".2f",
        source="ATAF, seed 2 eq. 36, as a mean norm",
    )
    mse_mm2: float = measure(
        "MAE as in the paper",
        "mm²",
        "Mean squared distance from the path.",
        ".1f",
        level="advanced",
        source="seed 2 eq. 34 as written",
    )
    anaf_sq_n2: float = measure(
        "ANAF as in the paper",
        "N²",
        "Mean squared normal force.",
        ".2f",
        level="advanced",
        source="seed 2 eq. 35 as written",
    )
    ataf_sq_n2: float = measure(
        "ATAF as in the paper",
        "N²",
        "Mean squared tangential force.",
        ".2f",
        level="advanced",
        source="seed 2 eq. 36 as written",
    )
    mean_k_ani: float = measure(
        "Mean normal stiffness",
        "N/m",
        "Mean stiffness of the normal field.",
        ".0f",
        level="advanced",
        source="seed 2 eq. 26",
    )
    mean_k_ati: float = measure(
        "Mean tangential gain",
        "0-1",
        "Mean gain of the tangential field.",
        ".2f",
        level="advanced",
        source="seed 2 eq. 30",
    )
    assisted_time_s: float = measure(
        "Assistance on", "s", "How long the device's force on the hand was 0.2 N or more.", ".1f"
    )
    assisted_time_pct: float = measure(
        "Assistance on", "% of lap", "The share of the lap the device's force was on.", ".0f"
    )


@dataclass
class TrialRecord:
    """One finished trial (or lap) as the loop hands it on."""

    result: Any  # the device's result dataclass (ExoTrialResult, CircleLapResult, ...)
    t_start: float
    events: list[Event] = field(default_factory=list)
    phases: list[dict[str, Any]] = field(default_factory=list)
    signals: dict[str, NDArray[np.float64]] = field(default_factory=dict, repr=False)
    score: Any = field(default=None, repr=False)  # what the controller learns from (seed 1: FA)

    @property
    def index(self) -> int:
        return int(self.result.index)

    def measures(self) -> dict[str, Any]:
        return result_values(self.result)

    def to_dict(self) -> dict[str, Any]:
        """The measures, the start time, events and phases (not the signals)."""
        return {
            **self.measures(),
            "t_start": self.t_start,
            "events": [asdict(e) for e in self.events],
            "phases": self.phases,
        }
