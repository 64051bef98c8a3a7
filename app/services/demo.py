"""The demo field a new user sees at once: the paper's Exp 1 (scenarios/paper-exp1.json)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.domain.algorithms.training import Algorithm
from app.schemas.jobs import JobCreate
from app.services.fields import find_field, prepare_field, store_field
from app.services.jobs import submit_job
from app.settings import Settings
from app.storage.models import JobRecord
from app.storage.unit_of_work import read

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


def ensure_demo(session: Session, settings: Settings) -> None:
    """The Exp 1 field and, if enabled, its Q-learning job, stored together (one transaction).

    A database that has the field but no job on it (a start with the demo job off, or one whose
    start failed before the job was stored) gets the job now."""
    prepared = prepare_field(dict(EXP1))
    with read(session):
        field = find_field(session, prepared.spec_hash)
        has_job = field is not None and session.scalar(select(JobRecord.id).where(JobRecord.field_id == field.id).limit(1)) is not None
    if not settings.demo_job:
        if field is None:
            store_field(session, prepared, dict(EXP1))
        return
    if has_job:
        return
    body = {
        **({"field_id": field.id} if field is not None else {"field": EXP1}),
        "goal": EXP1_GOAL,
        "algorithm": Algorithm.QLEARNING,
        "episodes": min(DEMO_EPISODES, settings.max_episodes),
    }
    submit_job(session, settings, JobCreate.model_validate(body))
