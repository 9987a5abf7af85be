"""Demo data on both databases: once, on an empty database only, never in production."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.core.config import Settings
from backend.core.db import make_engine, upgrade_database
from backend.models import Patient, User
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
            assert case.sim_profile == "C2-mild-1-T2" and "case study" in case.diagnosis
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
