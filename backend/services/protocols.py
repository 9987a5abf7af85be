"""What a therapist may set for each task: the new-session form, derived from the registry.

Each device declares its parameters once (``backend.sim.params``: default, unit, bounds, label,
plain words, group, clinical or advanced); ``GET /protocols`` shows those declarations and
``POST /sessions`` checks a request by building the device's parameter object from it
(``backend.devices.play.check_protocol``), then bounds what the session may cost.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from backend.devices.play import TRIALS_RANGE, Protocol, check_protocol
from backend.devices.registry import devices
from backend.vocabulary.declare import ProtocolError


@dataclass(frozen=True)
class SessionLimits:
    """What one session may cost at most, whatever its settings: refused at creation when the
    configuration could exceed either (the loop's own time bound, ``Protocol.time_bound_s``)."""

    max_simulated_s: float = 4 * 3600.0
    max_stored_bytes: int = 1024**3  # the signals as recorded, before compression


SESSION_LIMITS = SessionLimits()


@functools.cache
def protocol_options() -> list[dict[str, Any]]:
    """Per task: device, controllers, trials, the parameter fields and the virtual patients
    (built once: it is fixed for a release; callers must not change it)."""
    out = []
    for spec in devices():
        profiles = [
            {
                "id": p.id,
                "description": p.description,
                "clinical_rating": p.clinical_rating,
                "age": p.age,
                "sex": p.sex,
                "weight_kg": p.weight_kg,
                "height_m": p.height_m,
            }
            for p in spec.cohort()
        ]
        for task in spec.tasks:
            out.append(
                {
                    "task": task.name,
                    "label": task.label,
                    "description": task.description,
                    "trials_help": task.trials_help,
                    "device": spec.kind,
                    "device_label": spec.label,
                    "result_noun": spec.result_noun,
                    "controllers": [{"name": c.name, "label": c.label} for c in spec.controllers],
                    "trials_default": task.default_trials,
                    "trials_min": TRIALS_RANGE[0],
                    "trials_max": TRIALS_RANGE[1],
                    "fields": [f.public() for f in spec.params.describe(task.name)],
                    "presets": [
                        {
                            "severity": pr.severity,
                            "label": pr.label,
                            "summary": pr.summary,
                            "values": dict(pr.values),
                            "source": pr.source,
                        }
                        for pr in spec.params.presets(task.name)
                    ],
                    "profiles": profiles,
                    "max_simulated_s": SESSION_LIMITS.max_simulated_s,
                    "max_stored_bytes": SESSION_LIMITS.max_stored_bytes,
                }
            )
    return out


def validate_protocol(
    task: str, controller: str, trials: int | None, params: dict[str, Any]
) -> Protocol:
    """A session's protocol as the API accepts it: the device's parameter object built from the
    request (types, bounds, relations), and the session's worst-case simulated time and stored
    size within ``SESSION_LIMITS``. Raises ProtocolError naming the setting."""
    proto = check_protocol(task, controller, trials, params)
    seconds = proto.time_bound_s
    if seconds > SESSION_LIMITS.max_simulated_s:
        raise ProtocolError(
            f"this session could run for up to {seconds / 3600:.1f} h of simulated time; a "
            f"session may last at most {SESSION_LIMITS.max_simulated_s / 3600:g} h: fewer "
            "trials, shorter phase or lap limits, or a shorter rest"
        )
    size = proto.bytes_bound
    if size > SESSION_LIMITS.max_stored_bytes:
        raise ProtocolError(
            f"this session could store up to {size / 1024**3:.1f} GiB of signals; at most "
            f"{SESSION_LIMITS.max_stored_bytes / 1024**3:g} GiB: fewer trials or a longer "
            "control period"
        )
    return proto
