"""FHIR R4 export: a ``collection`` Bundle per patient with Patient, Device, one Procedure per
session and one Observation per scored trial or lap, coded with the project's own CodeSystem
(docs/fhir.md; no LOINC codes exist for these measures).

An Observation's value is the device's headline measure (an exoskeleton trial's FA, a lap's
mean distance from the path in mm) and its components are the result's other numeric measures,
each with its UCUM unit (a lap's ANAF / ATAF in N; an exoskeleton trial's theta_t, theta_p,
time, q_rms, tau_AAN and the ARAT-adapted levels as before). The codes and the units are derived
from the result classes' declarations; the exoskeleton's codes of earlier exports are kept.

The Bundle is validated with ``fhir.resources`` (its R4B models: the R4-family release it ships
for pydantic v2; the elements used here are the same in R4 4.0.1 and R4B 4.3.0).
"""

from __future__ import annotations

import json
import uuid
from datetime import UTC, datetime, timedelta
from typing import Any

from backend.devices.registry import device, devices
from backend.reports.data import (
    Column,
    PatientProgress,
    SessionData,
    TrialRow,
    columns,
    is_scale,
)
from backend.reports.profiles import report_of

#: the project's CodeSystem (docs/fhir.md)
CODE_SYSTEM = "https://reachassist.example/fhir/CodeSystem/aan-measures"
MRN_SYSTEM = "https://reachassist.example/fhir/sid/mrn"
UCUM = "http://unitsofmeasure.org"
OBS_CATEGORY = "http://terminology.hl7.org/CodeSystem/observation-category"
LOINC = "http://loinc.org"

#: code -> (display, definition); the CodeSystem resource in every Bundle is built from this
CONCEPTS: dict[str, tuple[str, str]] = {
    "fa-score": (
        "Functional ability score (FASF)",
        "Fuzzy functional-ability score of one trial, 0 (cannot perform) to N = 4 (normal); "
        "seed 1 (Mounis et al.) eqs. 3-6.",
    ),
    "theta-t": (
        "Time membership theta_t",
        "Membership of the trial's completion time in 'healthy' (0-1), seed 1 eqs. 3-6.",
    ),
    "theta-p": (
        "Quality-of-movement membership theta_p",
        "Membership of the movement error q_rms in 'healthy' (0-1), seed 1 eqs. 3-6.",
    ),
    "completion-time": ("Task completion time", "Time to complete the trial's task, in s."),
    "q-rms": (
        "Quality-of-movement error q_rms",
        "RMS difference between the patient's and the healthy reference trajectory, "
        "normalised by the range of motion (dimensionless); seed 1 Table 4.",
    ),
    "time-level": (
        "ARAT-adapted time level",
        "Level 0-3 of the completion time on the ARAT-adapted scale (seed 1 Table 4).",
    ),
    "qom-level": (
        "ARAT-adapted quality level",
        "Level 0-3 of the movement quality on the ARAT-adapted scale (seed 1 Table 4).",
    ),
    "ranked-level": (
        "ARAT-adapted ranked level",
        "ARAT-adapted level 0-3 of the trial's FA, min(3, round half up FA) "
        "(seed 1 section V.B.4).",
    ),
    "tau-aan": (
        "Assistance torque tau_AAN",
        "Assistance torque set for the trial from the previous FA (seed 1 eq. 7), in N.m.",
    ),
    "aan-session": (
        "Assist-as-needed robotic arm therapy session",
        "A session of robot-assisted arm training with an assist-as-needed controller.",
    ),
    "arat-total": (
        "Action Research Arm Test (ARAT) total score",
        "Sum of the ARAT's 19 items scored 0-3 (Lyle 1981), 0-57 points; therapist-entered.",
    ),
    "wmft-fas": (
        "Wolf Motor Function Test (WMFT) functional ability score",
        "Sum of the WMFT's 15 functional-ability ratings 0-5, 0-75 points; therapist-entered.",
    ),
}
#: the therapist-entered instruments' codes (no LOINC code could be verified here: docs/fhir.md)
ASSESSMENT_CODES = {"ARAT": "arat-total", "WMFT": "wmft-fas"}
#: the codes of earlier exports, by measure name (any other measure's code is its name, dashed)
CODES = {"fa": "fa-score", "completion_time_s": "completion-time", "tau_aan_nm": "tau-aan"}
#: a declared unit as UCUM; a score on a 0-N scale is dimensionless ("1"), a headline score
#: "{score}"; an unknown unit is refused (no Observation goes out with a guessed unit)
UCUM_UNITS = {
    "": "1",
    "s": "s",
    "mm": "mm",
    "mm²": "mm2",
    "N": "N",
    "N²": "N2",
    "N/m": "N/m",
    "N·m": "N.m",
    "% of max": "%",
    "% of trial": "%",
    "% of lap": "%",
}
GENDER = {"female": "female", "male": "male", "other": "other", "unknown": "unknown"}
PROCEDURE_STATUS = {
    "configured": "preparation",
    "running": "in-progress",
    "paused": "on-hold",
    "completed": "completed",
    "stopped": "stopped",
    "e_stopped": "stopped",
    "failed": "stopped",
    "interrupted": "stopped",
}


def code_of(name: str) -> str:
    return CODES.get(name, name.replace("_", "-"))


def ucum(unit: str) -> str:
    if is_scale(unit):
        return "1"
    if unit not in UCUM_UNITS:
        raise ValueError(f"no UCUM unit is known for {unit!r}")
    return UCUM_UNITS[unit]


def _coded(c: Column) -> bool:
    """A measure that goes out as an Observation's value or component (a number, not the
    trial's number)."""
    return c.numeric and c.name != "index"


def concepts() -> dict[str, tuple[str, str]]:
    """The CodeSystem's concepts: the hand-written ones of earlier exports, then every coded
    measure of every device from its declaration."""
    out = dict(CONCEPTS)
    for spec in devices():
        for c in columns(spec.kind):
            code = code_of(c.name)
            if _coded(c) and code not in out:
                unit = f" In {c.unit}." if c.unit and not is_scale(c.unit) else ""
                scale = f" On a {c.unit} scale." if is_scale(c.unit) else ""
                out[code] = (
                    c.label,
                    f"{c.help}{unit}{scale} ({spec.label}, per {spec.result_noun}).",
                )
    return out


def _urn(kind: str, key: str) -> str:
    return f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, f'{CODE_SYSTEM}/{kind}/{key}')}"


def _instant(d: datetime) -> str:
    return (d if d.tzinfo else d.replace(tzinfo=UTC)).isoformat()


def _coding(code: str) -> dict[str, Any]:
    return {"coding": [{"system": CODE_SYSTEM, "code": code, "display": concepts()[code][0]}]}


def _quantity(unit: str, value: float) -> dict[str, Any]:
    u = ucum(unit)
    return {"value": value, "unit": u, "system": UCUM, "code": u}


def code_system() -> dict[str, Any]:
    return {
        "resourceType": "CodeSystem",
        "id": "aan-measures",
        "url": CODE_SYSTEM,
        "version": "1",
        "name": "ReachAssistAanMeasures",
        "title": "ReachAssist assist-as-needed measures",
        "status": "active",
        "content": "complete",
        "caseSensitive": True,
        "concept": [
            {"code": c, "display": d, "definition": definition}
            for c, (d, definition) in concepts().items()
        ],
    }


def _component(c: Column, value: float) -> dict[str, Any]:
    if c.fmt == "d":
        return {"code": _coding(code_of(c.name)), "valueInteger": int(value)}
    return {"code": _coding(code_of(c.name)), "valueQuantity": _quantity(c.unit, value)}


def trial_time(sd: SessionData, t: TrialRow) -> datetime:
    """When a trial was done, by the clock: when its first samples were stored, within the
    session's start and end. (Its ``t_start_s`` is the simulation's time, which a session run
    faster than real time, or paused, takes away from the clock's.)"""
    s = sd.session
    start = s.started_at or s.created_at
    when = t.stored_at or start + timedelta(seconds=t.t_start_s)
    if s.ended_at is not None:
        when = min(when, s.ended_at)
    return max(when, start)


def _observation(
    sd: SessionData, t: TrialRow, patient_ref: str, proc_ref: str, device_ref: str
) -> dict[str, Any]:
    """The trial's headline measure with the others as components (all from the result class)."""
    r = report_of(sd.session.device)
    head = r.headline
    assert head is not None
    value = t.number(head.name)
    assert value is not None
    comps = [
        _component(c, v)
        for c in columns(sd.session.device)
        if _coded(c) and c.name != head.name and (v := t.number(c.name)) is not None
    ]
    if is_scale(head.unit):
        lo, _, hi = head.unit.partition("-")
        quantity = {"value": value, "unit": "{score}", "system": UCUM, "code": "{score}"}
        ranges = [{"low": {"value": int(lo)}, "high": {"value": int(hi)}, "text": head.unit}]
    else:
        quantity, ranges = _quantity(head.unit, value), []
    obs: dict[str, Any] = {
        "resourceType": "Observation",
        "identifier": [{"system": f"{CODE_SYSTEM}/trial", "value": str(t.id)}],
        "status": "final",
        "category": [
            {"coding": [{"system": OBS_CATEGORY, "code": "therapy", "display": "Therapy"}]}
        ],
        "code": {
            **_coding(code_of(head.name)),
            "text": f"{head.label} of {r.noun} {t.index} ({t.kind})",
        },
        "subject": {"reference": patient_ref},
        "partOf": [{"reference": proc_ref}],
        "device": {"reference": device_ref},
        "effectiveDateTime": _instant(trial_time(sd, t)),
        "valueQuantity": quantity,
        "component": comps,
    }
    if ranges:
        obs["referenceRange"] = ranges
    return obs


def patient_bundle(progress: PatientProgress) -> dict[str, Any]:
    """The Bundle as a dict (validated): Patient, CodeSystem, Devices, Procedures, Observations."""
    p = progress.patient
    patient_ref = _urn("Patient", str(p.id))
    entries: list[dict[str, Any]] = []

    def add(full_url: str, resource: dict[str, Any]) -> None:
        entries.append({"fullUrl": full_url, "resource": resource})

    add(
        patient_ref,
        {
            "resourceType": "Patient",
            "identifier": [{"use": "usual", "system": MRN_SYSTEM, "value": p.mrn}],
            "name": [{"text": p.display_name}],
            "gender": GENDER.get(p.sex, "unknown"),
            "birthDate": f"{p.birth_year:04d}",
        },
    )
    add(_urn("CodeSystem", "aan-measures"), code_system())
    # the weight and height as the record holds them, dated when it was last written
    when = _instant(p.recorded_at or progress.generated_at or datetime.now(UTC))
    for code, display, value, unit in (
        ("29463-7", "Body weight", p.weight_kg, "kg"),
        ("8302-2", "Body height", p.height_cm, "cm"),
    ):
        add(
            _urn("Observation", f"{p.id}-{code}"),
            {
                "resourceType": "Observation",
                "status": "final",
                "category": [{"coding": [{"system": OBS_CATEGORY, "code": "vital-signs"}]}],
                "code": {"coding": [{"system": LOINC, "code": code, "display": display}]},
                "subject": {"reference": patient_ref},
                "effectiveDateTime": when,
                "valueQuantity": {"value": value, "unit": unit, "system": UCUM, "code": unit},
            },
        )
    devices: dict[str, str] = {}
    for sd in progress.sessions:
        s = sd.session
        key = f"{s.device}-{s.device_model_version}"
        if key not in devices:
            devices[key] = _urn("Device", key)
            add(
                devices[key],
                {
                    "resourceType": "Device",
                    "identifier": [{"system": f"{CODE_SYSTEM}/device", "value": key}],
                    "status": "active",
                    "deviceName": [
                        {
                            "name": f"{device(s.device).description} (simulated)",
                            "type": "user-friendly-name",
                        }
                    ],
                    "modelNumber": s.device_model_version,
                    "version": [{"value": f"{s.controller} controller v{s.controller_version}"}],
                },
            )
        proc_ref = _urn("Procedure", str(s.id))
        performed: dict[str, str] = {}
        if s.started_at:
            performed["start"] = _instant(s.started_at)
        if s.ended_at:
            performed["end"] = _instant(s.ended_at)
        proc: dict[str, Any] = {
            "resourceType": "Procedure",
            "identifier": [{"system": f"{CODE_SYSTEM}/session", "value": str(s.id)}],
            "status": PROCEDURE_STATUS.get(s.status, "unknown"),
            "code": {**_coding("aan-session"), "text": f"{s.task} with {s.controller}"},
            "subject": {"reference": patient_ref},
            "performer": [{"actor": {"display": s.therapist}}],
            "focalDevice": [{"manipulated": {"reference": devices[key]}}],
            "note": [
                {
                    "text": f"controller {s.controller} v{s.controller_version}, parameters "
                    f"{json.dumps(s.params, sort_keys=True)} (hash {s.params_hash}); "
                    f"{len(sd.trials)} of {s.trials_planned} {sd.session.noun}s; status {s.status}"
                    + (f" ({s.status_reason})" if s.status_reason else "")
                }
            ],
        }
        if performed:
            proc["performedPeriod"] = performed
        add(proc_ref, proc)
        head = report_of(s.device).headline
        for t in sd.trials:
            if head is not None and t.number(head.name) is not None:
                add(
                    _urn("Observation", str(t.id)),
                    _observation(sd, t, patient_ref, proc_ref, devices[key]),
                )
    for a in progress.assessments:  # the entries in force; a correction says so
        add(
            _urn("Observation", f"assessment-{a.id}"),
            {
                "resourceType": "Observation",
                "identifier": [{"system": f"{CODE_SYSTEM}/assessment", "value": str(a.id)}],
                "status": "corrected" if a.corrects else "final",
                "category": [
                    {
                        "coding": [
                            {
                                "system": OBS_CATEGORY,
                                "code": "exam",
                                "display": "Exam",
                            }
                        ]
                    }
                ],
                "code": _coding(ASSESSMENT_CODES[a.instrument]),
                "subject": {"reference": patient_ref},
                "effectiveDateTime": _instant(a.assessed_at),
                "valueQuantity": {
                    "value": a.score,
                    "unit": "{score}",
                    "system": UCUM,
                    "code": "{score}",
                },
                "referenceRange": [
                    {
                        "low": {"value": 0, "unit": "{score}", "system": UCUM, "code": "{score}"},
                        "high": {
                            "value": a.max_score,
                            "unit": "{score}",
                            "system": UCUM,
                            "code": "{score}",
                        },
                        "text": f"0-{a.max_score:g} points",
                    }
                ],
                **({"note": [{"text": a.notes}]} if a.notes else {}),
            },
        )
    bundle = {
        "resourceType": "Bundle",
        "type": "collection",
        "timestamp": when,
        "entry": entries,
    }
    validate_bundle(bundle)
    return bundle


#: the required value-set bindings of the elements emitted here (FHIR R4); fhir.resources checks
#: structure, cardinality and datatypes but not these, so they are checked beside it
OBSERVATION_STATUS = "registered preliminary final amended corrected cancelled entered-in-error"
PROCEDURE_STATUS_CODES = (
    "preparation in-progress not-done on-hold stopped completed entered-in-error"
)
REQUIRED_CODES: dict[tuple[str, str], frozenset[str]] = {
    ("Patient", "gender"): frozenset({"male", "female", "other", "unknown"}),
    ("Observation", "status"): frozenset([*OBSERVATION_STATUS.split(), "unknown"]),
    ("Procedure", "status"): frozenset([*PROCEDURE_STATUS_CODES.split(), "unknown"]),
    ("Device", "status"): frozenset({"active", "inactive", "entered-in-error", "unknown"}),
    ("CodeSystem", "status"): frozenset({"draft", "active", "retired", "unknown"}),
    ("CodeSystem", "content"): frozenset(
        {"not-present", "example", "fragment", "complete", "supplement"}
    ),
}
BUNDLE_TYPES = frozenset(
    {
        "document",
        "message",
        "transaction",
        "transaction-response",
        "batch",
        "batch-response",
        "history",
        "searchset",
        "collection",
    }
)


def validate_bundle(bundle: dict[str, Any]) -> None:
    """Raise ``ValueError`` (pydantic's ``ValidationError`` is one) unless the Bundle and every
    resource in it validate against fhir.resources' models and the required code bindings."""
    from fhir.resources.R4B.bundle import Bundle

    try:
        Bundle.model_validate(bundle)
    except KeyError as exc:  # an unknown resourceType
        raise ValueError(f"unknown FHIR resource type: {exc}") from None
    if bundle.get("type") not in BUNDLE_TYPES:
        raise ValueError(f"Bundle.type {bundle.get('type')!r} is not a bundle type")
    for i, entry in enumerate(bundle.get("entry", [])):
        res = entry.get("resource", {})
        for (kind, element), allowed in REQUIRED_CODES.items():
            if res.get("resourceType") == kind and element in res and res[element] not in allowed:
                raise ValueError(
                    f"entry {i}: {kind}.{element} {res[element]!r} is not in its value set"
                )
