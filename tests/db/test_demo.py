"""Demo data on both databases: once, on an empty database only, never in production."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.models import ClinicalAssessment, Patient, User
from backend.services.demo import DEMO_EMAIL, DemoRefusedError, seed_demo
from backend.services.users import authenticate
from tests.api.helpers import PRODUCTION_KEY


def test_seed_demo_once(database_url: str) -> None:
    settings = Settings(DATABASE_URL=database_url)
    upgrade_database(settings)
    engine = make_engine(settings)
    try:
        with Session(engine) as db:
            demo = seed_demo(db, settings)
            assert demo is not None and demo.patients == 23
            user = authenticate(db, demo.email, demo.password)
            assert user is not None and user.role == "therapist" and user.email == DEMO_EMAIL
            pts = db.scalars(select(Patient).order_by(Patient.mrn)).all()
            mrns = [p.mrn for p in pts]
            assert mrns[:2] == ["DEMO-C1-severe-1-T1", "DEMO-C1-severe-1-T2"]  # the case studies
            assert "DEMO-P01" in mrns and "DEMO-C2-mild-2-T2" in mrns
            case = next(p for p in pts if p.mrn == "DEMO-C2-mild-1-T2")
            assert case.sim_profile == "C2-mild-1-T2"
            # a clinician's words, no research ones (issue 32, point 3)
            assert case.diagnosis == (
                "Right hemiplegia after a stroke; finishes the task, slowly (a demo patient: "
                "simulated)."
            )
            p05 = next(p for p in pts if p.mrn == "DEMO-P05")
            assert p05.diagnosis.startswith("Right hemiplegia after a stroke; cannot lift the")
            for p in pts:
                assert not any(w in p.diagnosis for w in ("paper", "FASF", "rating", "torque"))
            # each has an ARAT in its simulated patient's band: a fresh install shows severity
            arats = db.execute(select(ClinicalAssessment.patient_id, ClinicalAssessment.score))
            score = dict(arats.all())
            assert set(score) == {p.id for p in pts}
            assert score[p05.id] <= 21 and score[case.id] >= 22  # severe; moderate (rating 2)
            from backend.services.glance import glances

            seen = glances(db, [p.id for p in pts])
            assert seen[p05.id].severity == "severe" and seen[case.id].severity == "moderate"
            assert (seen[p05.id].severity_basis or "").startswith("ARAT 12 of 57 on ")
            assert all(p.therapist_id == user.id for p in pts)
            assert seed_demo(db, settings) is None  # not twice
            assert db.scalar(select(func.count()).select_from(User)) == 2
            admin = authenticate(db, demo.admin_email, demo.password)
            assert admin is not None and admin.role == "admin"
        prod = Settings(
            DATABASE_URL=database_url, ENVIRONMENT="production", SECRET_KEY=PRODUCTION_KEY
        )
        with Session(engine) as db, pytest.raises(DemoRefusedError, match="production"):
            seed_demo(db, prod)
    finally:
        engine.dispose()
