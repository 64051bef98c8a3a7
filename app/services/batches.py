"""Batches: algorithms x rewards x seeds on one problem, and their seed statistics (paper IV-A)."""

from __future__ import annotations

import math
import uuid
from collections import Counter
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.domain.algorithms.training import Algorithm
from app.domain.errors import InvalidInput
from app.domain.experiments import mean_ci95, seed_statistics
from app.domain.routes.route import EFFORT_UNIT
from app.schemas.jobs import BatchCreate
from app.services.cache import BuildOnceLRU
from app.services.errors import NotFound
from app.services.jobs import check_training, inline_field, job_public, job_returns, learner_hyperparameters, new_job
from app.services.limits import check_learner_size
from app.services.paths import RouteService
from app.services.problems import resolve_field, resolve_problem
from app.settings import Settings
from app.storage import queue
from app.storage.models import BatchRecord, JobRecord, JobStatus
from app.storage.unit_of_work import read, write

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
    problem = resolve_problem(session, resolve_field(session, body.field_id, inline_field(body)), body)
    for algorithm, spec in per_algorithm.items():
        check_learner_size(settings, algorithm, learner_hyperparameters(problem, algorithm, spec.hyperparameters))
    with write(session):  # the field (if inline), the batch and its jobs: committed together
        field = problem.field.store(session)
        batch = BatchRecord(
            id=uuid.uuid4().hex, field_id=field.id, spec=body.model_dump(mode="json", exclude={"field"}) | {"field_id": field.id}
        )
        session.add(batch)
        session.flush()
        jobs = [
            new_job(field, per_algorithm[algorithm], problem, algorithm, reward, seed, settings.max_episodes, batch.id)
            for algorithm in algorithms
            for reward in rewards
            for seed in range(body.seeds)
        ]
        session.add_all(jobs)
    return batch, jobs


def _stored_returns(session: Session, job: JobRecord) -> np.ndarray:
    def load() -> np.ndarray:
        returns = job_returns(session, job)
        assert returns is not None, f"succeeded job {job.id} has no curve"
        return returns

    return _returns.get(job.id, load)


def batch_status(statuses: list[JobStatus]) -> str:
    """queued until a job starts; running until all are finished; then succeeded, failed or cancelled."""
    if all(s.is_terminal for s in statuses):
        for outcome in (JobStatus.FAILED, JobStatus.CANCELLED):
            if outcome in statuses:
                return outcome.value
        return JobStatus.SUCCEEDED.value
    return JobStatus.QUEUED.value if all(s == JobStatus.QUEUED for s in statuses) else JobStatus.RUNNING.value


def _over_seeds(per_seed: list[float]) -> dict[str, Any] | None:
    """Mean and 95 % CI of one route metric over the seeds where it is defined (None where no seed has it)."""
    finite = [v for v in per_seed if math.isfinite(v)]
    if not finite:
        return None
    mean, std, low, high = mean_ci95(finite)
    return {"n_seeds": len(finite), "mean": mean, "std": std, "ci95": [low, high], "per_seed": [v if math.isfinite(v) else None for v in per_seed]}


def route_statistics(routes: RouteService, job_ids: list[str]) -> dict[str, Any]:
    """Per seed, the greedy routes from the field's default starts; over seeds, mean and 95 % CI of the
    effort (m^2/s) and effort_ratio of the routes that arrived, and of the goal rate (arrived / starts).

    Energy and ``lan`` groups have returns on different scales; these are what compares them.
    """
    effort, ratio, goal_rate = [], [], []
    n_starts = 0
    for job_id in job_ids:
        ctx = routes.job_context(job_id)
        if not ctx.default_starts:
            return {"routes": None}
        routed, _ = routes.job_paths(job_id, [list(s) for s in ctx.default_starts])
        paths = [r.public for r in routed]
        n_starts = len(paths)
        arrived = [p for p in paths if p["reached"]]
        ratios = [p["effort_ratio"] for p in arrived if p["effort_ratio"] is not None]
        effort.append(float(np.mean([p["effort"] for p in arrived])) if arrived else math.nan)
        ratio.append(float(np.mean(ratios)) if ratios else math.nan)
        goal_rate.append(len(arrived) / len(paths))
    return {
        "routes": {
            "starts": n_starts,
            "effort": _over_seeds(effort),
            "effort_ratio": _over_seeds(ratio),
            "goal_rate": _over_seeds(goal_rate),
            "units": {"effort": EFFORT_UNIT, "effort_ratio": "1", "goal_rate": "fraction of the starts reached"},
        }
    }


def get_batch(session: Session, batch_id: str, routes: RouteService) -> dict[str, Any]:
    """Status counts, the jobs and, per (algorithm, reward) whose seeds all succeeded, the seed statistics.

    The read ends before the curves are loaded (each in a short read of its own, so waiting for another
    request's load of one holds no transaction) and before the routes are computed."""
    with read(session):
        batch = session.get(BatchRecord, batch_id)
        if batch is None:
            raise NotFound("batch", batch_id)
        jobs = list(session.scalars(select(JobRecord).where(JobRecord.batch_id == batch_id).order_by(JobRecord.created_at, JobRecord.id)))
        public = [job_public(j) for j in jobs]
    statistics: list[dict[str, Any]] = []
    seeds: list[list[str]] = []
    groups: dict[tuple[str, str], list[JobRecord]] = {}
    for job in jobs:
        groups.setdefault((job.algorithm, job.reward), []).append(job)
    for (algorithm, reward), members in groups.items():
        if all(j.status == JobStatus.SUCCEEDED for j in members):
            members = sorted(members, key=lambda j: j.seed)
            returns = [_stored_returns(session, j) for j in members]
            statistics.append({"algorithm": algorithm, "reward": reward, **seed_statistics(returns).to_dict()})
            seeds.append([j.id for j in members])
    statuses = [j.status for j in jobs]
    answer = {"id": batch.id, "status": batch_status(statuses), "counts": dict(Counter(s.value for s in statuses)), "jobs": public, "statistics": statistics}
    for group, job_ids in zip(statistics, seeds, strict=True):
        group.update(route_statistics(routes, job_ids))
    return answer


def cancel_batch(session: Session, batch_id: str, routes: RouteService) -> dict[str, Any]:
    """Cancel every queued and running job of the batch in one transaction (``queue.cancel_batch``), then read it."""
    with write(session):
        if session.get(BatchRecord, batch_id) is None:
            raise NotFound("batch", batch_id)
        queue.cancel_batch(session, batch_id)
    return get_batch(session, batch_id, routes)
