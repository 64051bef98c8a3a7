"""Batches: algorithms x rewards x seeds on one problem, and their seed statistics (paper IV-A)."""

from __future__ import annotations

import uuid
from collections import Counter
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.domain.algorithms.training import Algorithm
from app.domain.errors import InvalidInput
from app.domain.experiments import seed_statistics
from app.schemas.jobs import BatchCreate
from app.services.cache import BuildOnceLRU
from app.services.errors import NotFound
from app.services.jobs import check_training, job_public, job_returns, new_job
from app.services.problems import resolve_field, resolve_problem
from app.settings import Settings
from app.storage.models import BatchRecord, JobRecord, JobStatus

# Returns of succeeded jobs never change.
_returns: BuildOnceLRU[np.ndarray] = BuildOnceLRU(1024)


def hyperparameters_for(body: BatchCreate, algorithm: Algorithm) -> dict[str, Any]:
    """``hyperparameters`` is either one dict for every algorithm or keyed by algorithm name."""
    hp = body.hyperparameters
    names = {a.value for a in Algorithm}
    if hp and set(hp) <= names:
        value = hp.get(algorithm.value, {})
        if not isinstance(value, dict):
            raise InvalidInput(f"hyperparameters.{algorithm.value}", "must be an object")
        return dict(value)
    return dict(hp)


def submit_batch(session: Session, settings: Settings, body: BatchCreate) -> tuple[BatchRecord, list[JobRecord]]:
    algorithms = list(dict.fromkeys(body.algorithms))
    rewards = list(dict.fromkeys(body.rewards))
    total = len(algorithms) * len(rewards) * body.seeds
    if total > settings.max_batch_jobs:
        raise InvalidInput("seeds", f"the batch would have {total} jobs; at most {settings.max_batch_jobs} (FLOWROUTE_MAX_BATCH_JOBS)")
    per_algorithm = {}
    for algorithm in algorithms:
        per_algorithm[algorithm] = body.model_copy(update={"hyperparameters": hyperparameters_for(body, algorithm)})
        check_training(settings, algorithm, per_algorithm[algorithm])
    field = resolve_field(session, body.field_id, None if body.field is None else body.field.model_dump(exclude_none=True))
    problem = resolve_problem(session, field, body)
    batch = BatchRecord(
        id=uuid.uuid4().hex, field_id=field.id, spec=body.model_dump(mode="json", exclude={"field"}) | {"field_id": field.id}
    )
    session.add(batch)
    session.flush()
    jobs = [
        new_job(field, per_algorithm[algorithm], problem.spec, algorithm, reward, seed, batch.id)
        for algorithm in algorithms
        for reward in rewards
        for seed in range(body.seeds)
    ]
    session.add_all(jobs)
    session.flush()
    return batch, jobs


def _stored_returns(session: Session, job: JobRecord) -> np.ndarray:
    def load() -> np.ndarray:
        returns = job_returns(session, job)
        assert returns is not None, f"succeeded job {job.id} has no curve"
        return returns

    return _returns.get(job.id, load)


def batch_status(statuses: list[str]) -> str:
    """queued until a job starts; running until all are finished; then succeeded, failed or cancelled."""
    if all(JobStatus(s).is_terminal for s in statuses):
        for outcome in (JobStatus.FAILED, JobStatus.CANCELLED):
            if outcome.value in statuses:
                return outcome.value
        return JobStatus.SUCCEEDED.value
    return JobStatus.QUEUED.value if all(s == JobStatus.QUEUED.value for s in statuses) else JobStatus.RUNNING.value


def get_batch(session: Session, batch_id: str) -> dict[str, Any]:
    batch = session.get(BatchRecord, batch_id)
    if batch is None:
        raise NotFound("batch", batch_id)
    jobs = list(session.scalars(select(JobRecord).where(JobRecord.batch_id == batch_id).order_by(JobRecord.created_at, JobRecord.id)))
    statistics = []
    groups: dict[tuple[str, str], list[JobRecord]] = {}
    for job in jobs:
        groups.setdefault((job.algorithm, job.reward), []).append(job)
    for (algorithm, reward), members in groups.items():
        if all(j.status == JobStatus.SUCCEEDED.value for j in members):
            returns = [_stored_returns(session, j) for j in sorted(members, key=lambda j: j.seed)]
            statistics.append({"algorithm": algorithm, "reward": reward, **seed_statistics(returns).to_dict()})
    statuses = [j.status for j in jobs]
    return {
        "id": batch.id,
        "status": batch_status(statuses),
        "counts": dict(Counter(statuses)),
        "jobs": [job_public(j) for j in jobs],
        "statistics": statistics,
    }
