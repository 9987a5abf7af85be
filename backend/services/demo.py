"""Demo data for a first look: a demo therapist with the seed-1 cohort (P01-P15) as patients,
and a demo admin (the user administration).

Only on an empty database (no user yet) and never when ``ENVIRONMENT=production``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from sqlalchemy import func, select
from sqlalchemy.orm import Session as Db

from backend.core.config import Settings
from backend.models import Actor, User
from backend.schemas.assessment import AratCreate
from backend.schemas.patient import PatientCreate
from backend.services.assessments import create_assessment
from backend.services.patients import create_patient
from backend.services.users import create_user
from backend.vocabulary.kinds import CohortId

DEMO_EMAIL = "demo.therapist@reachassist.example"
DEMO_PASSWORD = "reachassist-demo"
DEMO_ADMIN_EMAIL = "demo.admin@reachassist.example"


#: a demo patient's ARAT (0-57), one in the band of its virtual patient's reference rating
#: (0: severe, 0-21; 1 and 2: moderate, 22-42; 3: mild, 43-57), entered a month before
DEMO_ARAT = {0: 12, 1: 27, 2: 38, 3: 49}
DEMO_ARAT_DAYS_AGO = 30
#: what a demo patient's arm does, in a clinician's words, by reference rating
RATING_WORDS = {
    0: "cannot lift the forearm against gravity",
    1: "barely lifts the forearm",
    2: "lifts the forearm and reaches the mouth, slowly",
    3: "lifts the forearm and a bottle easily",
}


class DemoRefusedError(RuntimeError):
    """Demo data is never created in production."""


@dataclass(frozen=True)
class DemoData:
    email: str
    password: str
    patients: int
    admin_email: str


def seed_demo(db: Db, settings: Settings) -> DemoData | None:
    """Create the demo therapist and patients on an empty database; None if it has users."""
    if settings.environment == "production":
        raise DemoRefusedError("demo data is not created when ENVIRONMENT=production")
    if db.scalar(select(func.count()).select_from(User)):
        return None
    from backend.sim.cohort import case_patients, seed1

    user = Actor.of(create_user(db, DEMO_EMAIL, DEMO_PASSWORD, "therapist", "Demo Therapist"))
    create_user(db, DEMO_ADMIN_EMAIL, DEMO_PASSWORD, "admin", "Demo Administrator")
    now = datetime.now(UTC)
    year = now.year
    cohort = [*seed1(), *case_patients()]  # the cohort, then seed 1's case studies (Table 8)
    for vp in cohort:
        arm = (
            vp.description
            if ";" in vp.description or vp.clinical_rating is None
            else f"{vp.description}; {RATING_WORDS[vp.clinical_rating]}"
        )
        patient = create_patient(
            db,
            user,
            PatientCreate(
                mrn=f"DEMO-{vp.id}",
                display_name=f"Demo patient {vp.id}",
                birth_year=year - vp.age,
                sex="unknown" if vp.sex == "U" else ("female" if vp.sex == "F" else "male"),
                weight_kg=vp.weight_kg,
                height_cm=round(vp.height_m * 100.0, 1),
                affected_side="right",
                diagnosis=f"{arm[0].upper()}{arm[1:]} (a demo patient: simulated).",
                onset_months=6,
                sim_profile=CohortId(vp.id),
            ),
        )
        if vp.clinical_rating is not None:
            create_assessment(
                db,
                user,
                patient.id,
                AratCreate(
                    instrument="ARAT",
                    score=DEMO_ARAT[vp.clinical_rating],
                    assessed_on=(now - timedelta(days=DEMO_ARAT_DAYS_AGO)).date(),
                    notes="Demo entry: a score in the band of the simulated patient's rating.",
                ),
            )
    db.commit()
    return DemoData(DEMO_EMAIL, DEMO_PASSWORD, len(cohort), DEMO_ADMIN_EMAIL)
