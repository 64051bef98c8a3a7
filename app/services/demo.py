"""The demo field a new user sees at once: the paper's Exp 1 (scenarios/paper-exp1.json)."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.domain.algorithms.training import Algorithm
from app.schemas.jobs import JobCreate
from app.services.fields import create_field
from app.services.jobs import submit_job
from app.settings import Settings
from app.storage.models import FieldRecord

EXP1 = {
    "source": "lamb",
    "name": "paper-exp1",
    "bounds": {"x_min": 0.0, "x_max": 120.0, "y_min": 0.0, "y_max": 100.0},
    "vortices": [
        {"x": 30.0, "y": 30.0, "delta": 10.0, "gamma": -50.0},
        {"x": 70.0, "y": 70.0, "delta": 10.0, "gamma": 50.0},
        {"x": 30.0, "y": 70.0, "delta": 10.0, "gamma": 50.0},
        {"x": 70.0, "y": 30.0, "delta": 10.0, "gamma": 50.0},
    ],
    "starts": [[10.0, 20.0], [12.0, 80.0], [20.0, 85.0], [80.0, 10.0]],
}
EXP1_GOAL = (110.0, 90.0)
DEMO_EPISODES = 20_000


def ensure_demo(session: Session, settings: Settings) -> FieldRecord:
    """Create the Exp 1 field if missing; when newly created, queue a Q-learning job on it (if enabled)."""
    field, created = create_field(session, dict(EXP1))
    if created and settings.demo_job:
        body = {
            "field_id": field.id,
            "goal": EXP1_GOAL,
            "algorithm": Algorithm.QLEARNING,
            "episodes": min(DEMO_EPISODES, settings.max_episodes),
        }
        submit_job(session, settings, JobCreate.model_validate(body))
    return field
