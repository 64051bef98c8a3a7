"""Job use-cases: submit (durable before the answer), list, read, cancel, learning curve."""

from __future__ import annotations

import io
import math
import time
import uuid
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, object_session

from app.domain.algorithms.progress import smooth
from app.domain.algorithms.timed import check_window
from app.domain.algorithms.training import Algorithm, default_episodes, make_config
from app.domain.errors import InvalidInput
from app.domain.experiments import parse_departure
from app.domain.fields.base import FlowField
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.rewards import Reward
from app.schemas.jobs import JobCreate, Problem
from app.services.errors import Conflict, NotFound
from app.services.limits import check_learner_size, check_obstacles
from app.services.problems import resolve_field, resolve_problem
from app.settings import Settings
from app.storage import queue
from app.storage.blobs import OCTET_STREAM, get_blob
from app.storage.models import FieldRecord, JobRecord, JobStatus
from app.storage.unit_of_work import read, write

MAX_CURVE_POINTS = 2000
POLICY_MEDIA_TYPE = OCTET_STREAM


def finite(value: float | None) -> float | None:
    """JSON has no NaN: non-finite numbers become null."""
    return value if value is not None and math.isfinite(value) else None


MAX_HYPERPARAMETER = 10**15
"""Integers beyond this are no sensible hyperparameter and overflow floats and numba's int64."""


def check_training(settings: Settings, algorithm: Algorithm, body: Problem) -> dict[str, Any]:
    """Episodes within the cap and hyperparameters known to ``algorithm``; returns the overrides."""
    if body.episodes is not None and body.episodes > settings.max_episodes:
        raise InvalidInput("episodes", f"at most {settings.max_episodes} episodes (FLOWROUTE_MAX_EPISODES), got {body.episodes}")
    check_obstacles(settings, body.obstacles)
    for key, value in body.hyperparameters.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise InvalidInput(f"hyperparameters.{key}", "must be a finite number")
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_HYPERPARAMETER:
            raise InvalidInput(f"hyperparameters.{key}", f"must be at most {MAX_HYPERPARAMETER:.0e} in size")
    if algorithm.is_tabular:
        make_config(algorithm, body.hyperparameters)  # its size needs the problem's default grid: checked once that is known
    else:
        check_learner_size(settings, algorithm, body.hyperparameters)  # a network's size is its own: refused before any field work
    return dict(body.hyperparameters)


def departure_window(raw: list[Any] | None, flow: FlowField) -> tuple[float, float] | None:
    """A job's ``departure_window`` in field seconds (the worker trains with it); errors name the field."""
    if not raw:
        return None
    lo, hi = (parse_departure(v, flow, "departure_window") for v in raw)
    return check_window((lo, hi))


def learner_hyperparameters(problem: Any, algorithm: Algorithm, given: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters a job trains with: a tabular learner's grid defaults to the problem's."""
    return {**problem.defaults.tabular(), **given} if algorithm.is_tabular else dict(given)


def new_job(
    field: FieldRecord, body: Problem, problem: Any, algorithm: Algorithm, reward: Reward, seed: int, max_episodes: int, batch_id: str | None = None
) -> JobRecord:
    """The queued row, with every default resolved (episodes, tabular grid, step, max_steps) so the answer shows it;
    default episodes stay within ``max_episodes`` (FLOWROUTE_MAX_EPISODES), as given ones must."""
    problem_spec = problem.spec
    defaults = problem.defaults
    hyperparameters = learner_hyperparameters(problem, algorithm, body.hyperparameters)
    episodes = min(default_episodes(algorithm, defaults.episodes, hyperparameters), max_episodes)
    return JobRecord(
        id=uuid.uuid4().hex,
        field_id=field.id,
        batch_id=batch_id,
        algorithm=algorithm.value,
        reward=reward.value,
        episodes=episodes if body.episodes is None else body.episodes,
        seed=seed,
        goal=list(problem_spec.goal),
        obstacles=problem_spec.obstacles_list(),
        vessel=problem_spec.vessel_dict(),
        hyperparameters={**hyperparameters, **({"departure_window": body.departure_window} if body.departure_window else {})},
        goal_radius=problem_spec.goal_radius,
        max_steps=problem_spec.max_steps,
        status=JobStatus.QUEUED,
    )


def inline_field(body: Problem) -> dict[str, Any] | None:
    return None if body.field is None else body.field.model_dump(exclude_none=True)


def submit_job(session: Session, settings: Settings, body: JobCreate) -> JobRecord:
    """Validate everything a worker would trip on (no transaction held while computing), then store the
    queued job and its inline field, if any, in one transaction: committed before the answer."""
    check_training(settings, body.algorithm, body)
    problem = resolve_problem(session, resolve_field(session, body.field_id, inline_field(body)), body)
    check_learner_size(settings, body.algorithm, learner_hyperparameters(problem, body.algorithm, body.hyperparameters))
    departure_window(body.departure_window, problem.flow)
    with write(session):
        job = new_job(problem.field.store(session), body, problem, body.algorithm, body.reward, body.seed, settings.max_episodes)
        session.add(job)
    return job


def get_job(session: Session, job_id: str) -> JobRecord:
    with read(session):
        job = session.get(JobRecord, job_id)
    if job is None:
        raise NotFound("job", job_id)
    return job


def list_jobs(
    session: Session, status: str | None, field_id: str | None, batch_id: str | None, limit: int, offset: int
) -> tuple[list[JobRecord], int]:
    query = select(JobRecord)
    if status is not None:
        if status not in {s.value for s in JobStatus}:
            raise InvalidInput("status", f"unknown status {status!r}; one of {', '.join(s.value for s in JobStatus)}")
        query = query.where(JobRecord.status == status)
    if field_id is not None:
        query = query.where(JobRecord.field_id == field_id)
    if batch_id is not None:
        query = query.where(JobRecord.batch_id == batch_id)
    with read(session):
        count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
        items = session.scalars(query.order_by(JobRecord.created_at, JobRecord.id).limit(limit).offset(offset)).all()
        return list(items), int(count)


def cancel_job(session: Session, job_id: str, wait_seconds: float) -> JobRecord:
    """Cancel a queued job at once; flag a running one for its worker (``queue.cancel``) and wait up to
    ``wait_seconds`` for it to stop. A finished job is returned unchanged."""
    with write(session):
        job = get_job(session, job_id)
        queue.cancel(session, [job_id])
        session.refresh(job)
    return wait_until_stopped(session, job_id, wait_seconds) if job.status == JobStatus.RUNNING else job


def wait_until_stopped(session: Session, job_id: str, timeout: float) -> JobRecord:
    """Re-read the job until it is no longer running (the worker stops it) or ``timeout`` s pass;
    each read ends before the sleep (on SQLite a transaction held across it would block the worker)."""
    deadline = time.monotonic() + timeout
    while True:
        with read(session):
            job = get_job(session, job_id)
            session.refresh(job)
        if job.status.is_terminal or time.monotonic() >= deadline:
            return job
        time.sleep(0.1)


def job_policy(session: Session, job_id: str) -> bytes:
    """The trained policy's ``.npz`` bytes; a job without one yet is a conflict."""
    with read(session):
        job = get_job(session, job_id)
        if job.policy_blob_id is None:
            raise Conflict(f"job {job_id} is {job.status}; it has no policy yet")
        return get_blob(session, job.policy_blob_id)


def goal_lonlat(job: JobRecord) -> list[float] | None:
    """The job's goal in [lon, lat] degrees on a geographic field (the user gave it so), else None."""
    session = object_session(job)
    if session is None:
        return None
    with read(session):
        field = session.get(FieldRecord, job.field_id)  # the identity map: one read per field
    if field is None or field.geo is None:
        return None
    frame = GeoFrame(float(field.geo["lon0"]), float(field.geo["lat0"]))
    return [round(float(c), 6) for c in frame.to_lonlat(np.asarray([job.goal], dtype=np.float64))[0]]


def job_public(job: JobRecord) -> dict[str, Any]:
    return {
        "id": job.id,
        "field_id": job.field_id,
        "batch_id": job.batch_id,
        "algorithm": job.algorithm,
        "reward": job.reward,
        "episodes": job.episodes,
        "seed": job.seed,
        "goal": job.goal,
        "goal_lonlat": goal_lonlat(job),
        "obstacles": job.obstacles,
        "vessel": job.vessel,
        "goal_radius": job.goal_radius,
        "max_steps": job.max_steps,
        "hyperparameters": job.hyperparameters,
        "status": job.status,
        "progress": {
            "episodes_done": job.episodes_done,
            "episodes_total": job.episodes,
            "smoothed_return": finite(job.smoothed_return),
            "goal_rate": finite(job.progress_goal_rate),
            "env_steps": job.env_steps,
            "episodes_per_second": finite(job.episodes_per_second),
            "eta_seconds": finite(job.eta_seconds) if job.status == JobStatus.RUNNING else None,
        },
        "attempts": job.attempts,
        "error": job.error,
        "created_at": job.created_at,
        "started_at": job.started_at,
        "finished_at": job.finished_at,
        "wall_seconds": finite(job.wall_seconds),
        "final_return": finite(job.final_return),
        "goal_rate": finite(job.goal_rate),
    }


def curve_to_bytes(returns: np.ndarray, reached: np.ndarray, steps: np.ndarray) -> bytes:
    """A learning curve blob: ``.npz`` with per-episode ``returns``, ``reached``, ``steps``."""
    buf = io.BytesIO()
    np.savez_compressed(buf, returns=returns.astype(np.float64), reached=reached.astype(bool), steps=steps.astype(np.int64))
    return buf.getvalue()


def job_returns(session: Session, job: JobRecord) -> np.ndarray | None:
    """Per-episode returns of a finished job, None if it has no curve."""
    if job.curve_blob_id is None:
        return None
    with read(session):
        data = get_blob(session, job.curve_blob_id)
    with np.load(io.BytesIO(data)) as archive:
        return np.asarray(archive["returns"], dtype=np.float64)


def job_curve(session: Session, job: JobRecord) -> dict[str, list[Any]]:
    """Episodes, returns and the 100-episode moving mean, at most 2000 evenly spaced points (empty until succeeded)."""
    returns = job_returns(session, job)
    if returns is None or returns.size == 0:
        return {"episodes": [], "returns": [], "smoothed": []}
    smoothed = smooth(returns)
    idx = np.unique(np.linspace(0, returns.size - 1, min(returns.size, MAX_CURVE_POINTS)).round().astype(np.int64))
    return {
        "episodes": (idx + 1).tolist(),
        "returns": np.round(returns[idx], 6).tolist(),
        "smoothed": np.round(smoothed[idx], 6).tolist(),
    }
