"""How a virtual patient responds to assistance: trials under a constant assistive torque.

A trial here is FASF-AAN's with the torque held at ``torque_nm`` whatever the patient scores and
from the start of each phase: eq. 7 with its resistance factor k taken to 0 gives tau_AAN =
tau0 for any FA, and the onset is ``immediate``. Torque 0 is the unassisted evaluation trial.
``docs/simulator.md`` ("A graded response to assistance") shows the sweep for the cohort; the
test suite bounds its steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from backend.sim.patient import VirtualPatient

#: eq. 7's k for a constant torque: tau0 (1 - k FA / N) differs from tau0 by < 1e-8 N·m
CONSTANT_K = 1e-9


@dataclass(frozen=True, slots=True)
class ResponsePoint:
    """One trial of a sweep: the torque held (N·m) and what the patient did with it."""

    torque_nm: float
    completed: bool
    completion_time_s: float
    q_rms: float
    fa: float


def constant_assistance(
    task: str, patient: VirtualPatient | str, torque_nm: float, seed: int = 0
) -> ResponsePoint:
    """One trial of ``patient`` on ``task`` with ``torque_nm`` of assistance throughout."""
    from backend.devices.play import run_protocol

    if torque_nm <= 0.0:
        r = run_protocol(task, patient, "fasf_aan", trials=1, seed=seed)
    else:
        r = run_protocol(
            task,
            patient,
            "fasf_aan",
            trials=2,
            seed=seed,
            tau0=torque_nm,
            k=CONSTANT_K,
            onset="immediate",
        )
    t = r.trials[-1].result
    return ResponsePoint(torque_nm, t.completed, t.completion_time_s, t.q_rms, t.fa)


def assistance_sweep(
    task: str, patient: VirtualPatient | str, torques: Sequence[float], seed: int = 0
) -> list[ResponsePoint]:
    """:func:`constant_assistance` at each of ``torques`` (N·m, increasing)."""
    return [constant_assistance(task, patient, tau, seed) for tau in torques]
