"""Helpers of the API tests: a patient, a session body, waiting for a status."""

from __future__ import annotations

import time
from typing import Any

from fastapi.testclient import TestClient

from backend.vocabulary.kinds import SessionStatus

SECRET = "q" * 40
#: a key production accepts (32+ characters, not one repeated)
PRODUCTION_KEY = "prod-KEY-0123456789-abcdefghij-klmnopqrst"
PASSWORD = "a-good-password-1"
PATIENT = {
    "mrn": "MRN-7",
    "display_name": "C. D.",
    "birth_year": 1955,
    "sex": "female",
    "weight_kg": 63.0,
    "height_cm": 158.0,
    "affected_side": "right",
}


def body(pid: int, **kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "patient_id": pid,
        "device": "exoskeleton",
        "task": "table_to_mouth",
        "controller": "fasf_aan",
        "trials": 2,
        "speed": "as_fast_as_possible",
        "sim_profile": "P01",
    }
    base.update(kw)
    return base


def wait_for(
    c: TestClient, h: dict[str, str], sid: int, statuses: set[str], timeout: float = 120.0
) -> dict[str, Any]:
    end = time.monotonic() + timeout
    s: dict[str, Any] = {}
    while time.monotonic() < end:
        s = c.get(f"/api/v1/sessions/{sid}", headers=h).json()
        if s["status"] in statuses:
            return s
        if s["status"] in ENDED:  # ended otherwise: it will not get there
            break
        time.sleep(0.2)
    raise AssertionError(
        f"session {sid} did not reach {statuses}: {s.get('status')} ({s.get('status_reason')})"
    )


#: the statuses a session does not leave
ENDED = frozenset(s.value for s in SessionStatus if s.terminal)
