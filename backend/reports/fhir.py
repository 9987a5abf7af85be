"""FHIR R4 export: a ``collection`` Bundle per patient with Patient, Device, one Procedure per
session and one Observation per scored trial (FA, the ARAT-adapted levels, and components for
theta_t, theta_p, time and q_rms with UCUM units), coded with the project's own CodeSystem
(docs/fhir.md; no LOINC codes exist for these measures).

The Bundle is validated with ``fhir.resources`` (its R4B models: the R4-family release it ships
for pydantic v2; the elements used here are the same in R4 4.0.1 and R4B 4.3.0).
"""

from __future__ import annotations

import json
import uuid
from datetime import UTC, datetime, timedelta
from typing import Any

from backend.reports.data import PatientProgress, SessionData, TrialRow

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
}
UNITS = {"completion-time": "s", "tau-aan": "N.m"}  # the others are dimensionless: UCUM "1"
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
DEVICE_NAME = {
    "exoskeleton": "5-DOF upper-limb exoskeleton (simulated)",
    "end_effector": "UR5-based end-effector robot (simulated)",
}


def _urn(kind: str, key: str) -> str:
    return f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, f'{CODE_SYSTEM}/{kind}/{key}')}"


def _instant(d: datetime) -> str:
    return (d if d.tzinfo else d.replace(tzinfo=UTC)).isoformat()


def _coding(code: str) -> dict[str, Any]:
    return {"coding": [{"system": CODE_SYSTEM, "code": code, "display": CONCEPTS[code][0]}]}


def _quantity(code: str, value: float) -> dict[str, Any]:
    unit = UNITS.get(code, "1")
    return {"value": value, "unit": unit, "system": UCUM, "code": unit}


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
            for c, (d, definition) in CONCEPTS.items()
        ],
    }


def _observation(
    sd: SessionData, t: TrialRow, patient_ref: str, proc_ref: str, device_ref: str
) -> dict[str, Any]:
    start = sd.session.started_at or sd.session.created_at
    comps: list[dict[str, Any]] = []
    for code, value in (
        ("theta-t", t.theta_t),
        ("theta-p", t.theta_p),
        ("completion-time", t.completion_time_s),
        ("q-rms", t.q_rms),
        ("tau-aan", t.tau_aan_nm),
    ):
        if value is not None:
            comps.append({"code": _coding(code), "valueQuantity": _quantity(code, value)})
    for code, level in (
        ("time-level", t.time_level),
        ("qom-level", t.qom_level),
        ("ranked-level", t.ranked_level),
    ):
        if level is not None:
            comps.append({"code": _coding(code), "valueInteger": int(level)})
    assert t.fa is not None
    return {
        "resourceType": "Observation",
        "identifier": [{"system": f"{CODE_SYSTEM}/trial", "value": str(t.id)}],
        "status": "final",
        "category": [
            {"coding": [{"system": OBS_CATEGORY, "code": "therapy", "display": "Therapy"}]}
        ],
        "code": {**_coding("fa-score"), "text": f"FA of trial {t.index} ({t.kind})"},
        "subject": {"reference": patient_ref},
        "partOf": [{"reference": proc_ref}],
        "device": {"reference": device_ref},
        "effectiveDateTime": _instant(start + timedelta(seconds=t.t_start_s)),
        "valueQuantity": {"value": t.fa, "unit": "{score}", "system": UCUM, "code": "{score}"},
        "referenceRange": [{"low": {"value": 0}, "high": {"value": 4}, "text": "0-4 (N = 4)"}],
        "component": comps,
    }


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
    when = _instant(progress.generated_at or datetime.now(UTC))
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
                    "deviceName": [{"name": DEVICE_NAME[s.device], "type": "user-friendly-name"}],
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
                    f"{len(sd.trials)} of {s.trials_planned} trials; status {s.status}"
                    + (f" ({s.status_reason})" if s.status_reason else "")
                }
            ],
        }
        if performed:
            proc["performedPeriod"] = performed
        add(proc_ref, proc)
        for t in sd.trials:
            if t.fa is not None:
                add(
                    _urn("Observation", str(t.id)),
                    _observation(sd, t, patient_ref, proc_ref, devices[key]),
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
