"""What the exports load on first use, loaded when the service starts instead.

Importing pyarrow, matplotlib's fonts and fhir.resources' models takes 2-3 s of the service's
GIL (more where no bytecode is cached: then every module is compiled from source). Done on a
therapist's first export while sessions run, that stood the whole service still for longer than
a device worker waits for its heartbeat (250 ms), and the workers held their arms. So the
service loads them at start, before it takes any session.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)

#: one resource of each type the FHIR export writes, the least each must hold to be valid
_FHIR_SAMPLE = {
    "resourceType": "Bundle",
    "type": "collection",
    "entry": [
        {"resource": {"resourceType": "Patient"}},
        {"resource": {"resourceType": "Device"}},
        {"resource": {"resourceType": "CodeSystem", "status": "active", "content": "complete"}},
        {"resource": {"resourceType": "Observation", "status": "final", "code": {"text": "x"}}},
        {
            "resource": {
                "resourceType": "Procedure",
                "status": "completed",
                "subject": {"reference": "Patient/x"},
            }
        },
    ],
}


def preload() -> None:
    """Import and warm the exports' libraries (a failure here is logged, never fatal)."""
    try:
        import pyarrow  # Parquet
        import pyarrow.parquet  # noqa: F401

        from backend.reports import fhir, pdf, plots  # noqa: F401 - ReportLab, matplotlib

        pdf.register_fonts()
        fhir.validate_bundle(_FHIR_SAMPLE)
    except Exception:
        log.exception("preloading the exports' libraries failed; the first export will load them")
