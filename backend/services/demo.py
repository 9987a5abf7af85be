"""Demo data for a first look: a demo therapist with the seed-1 cohort (P01-P15) as patients,
and a demo admin (the user administration).

Only on an empty database (no user yet) and never when ``ENVIRONMENT=production``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session as Db

from backend.core.config import Settings
from backend.devices.kinds import CohortId
from backend.models import Actor, User
from backend.schemas.patient import PatientCreate
from backend.services.patients import create_patient
from backend.services.users import create_user

DEMO_EMAIL = "demo.therapist@reachassist.example"
DEMO_PASSWORD = "reachassist-demo"
DEMO_ADMIN_EMAIL = "demo.admin@reachassist.example"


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
    year = datetime.now(UTC).year
    cohort = [*seed1(), *case_patients()]  # the cohort, then seed 1's case studies (Table 8)
    for vp in cohort:
        create_patient(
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
                diagnosis=(
                    f"Simulated post-stroke hemiparesis (virtual patient {vp.id}, reference "
                    f"ARAT-adapted rating {vp.clinical_rating}). {vp.rating_note}"
                ).strip(),
                onset_months=6,
                sim_profile=CohortId(vp.id),
            ),
        )
    db.commit()
    return DemoData(DEMO_EMAIL, DEMO_PASSWORD, len(cohort), DEMO_ADMIN_EMAIL)
