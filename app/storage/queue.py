"""The jobs table as a durable queue (after procrastinate's fetch_job / stalled-job recovery).

Claiming is one atomic statement: PostgreSQL locks the oldest queued row with
``FOR UPDATE SKIP LOCKED``; SQLite runs a single ``UPDATE ... WHERE id = (SELECT ...) RETURNING``
inside its one-writer-at-a-time transaction. A claim increments ``attempts``; every later write
by the worker is fenced on ``(id, worker_id, attempts)`` so a worker that lost its job (stale
heartbeat, requeued, claimed again elsewhere) changes nothing.
"""

from __future__ import annotations

import socket
from datetime import timedelta
from typing import Any

from sqlalchemy import and_, delete, select, update
from sqlalchemy.orm import Session

from app.storage.models import JobRecord, JobStatus, WorkerRecord, utcnow

Claim = tuple[str, int]
"""(job id, attempt number): the fencing token of one run."""


def has_queued(session: Session) -> bool:
    return session.scalar(select(JobRecord.id).where(JobRecord.status == JobStatus.QUEUED.value).limit(1)) is not None


def claim(session: Session, worker_id: str) -> Claim | None:
    """Atomically take the oldest queued job for ``worker_id``."""
    now = utcnow()
    oldest = select(JobRecord.id).where(JobRecord.status == JobStatus.QUEUED.value).order_by(JobRecord.created_at, JobRecord.id).limit(1)
    if session.get_bind().dialect.name == "postgresql":
        job_id = session.scalar(oldest.with_for_update(skip_locked=True))
        if job_id is None:
            return None
        target: Any = JobRecord.id == job_id
    else:
        target = JobRecord.id == oldest.scalar_subquery()
    row = session.execute(
        update(JobRecord)
        .where(target, JobRecord.status == JobStatus.QUEUED.value)
        .values(
            status=JobStatus.RUNNING.value,
            worker_id=worker_id,
            attempts=JobRecord.attempts + 1,
            heartbeat_at=now,
            started_at=now,
            episodes_done=0,
            env_steps=0,
            error=None,
        )
        .returning(JobRecord.id, JobRecord.attempts)
    ).first()
    return None if row is None else (row[0], row[1])


def _fenced(worker_id: str, claim: Claim) -> Any:
    job_id, attempt = claim
    return and_(
        JobRecord.id == job_id, JobRecord.worker_id == worker_id, JobRecord.attempts == attempt, JobRecord.status == JobStatus.RUNNING.value
    )


def heartbeat(session: Session, worker_id: str, claims: list[Claim]) -> set[str]:
    """Refresh the worker's row and its jobs' heartbeats; returns the ids of jobs it no longer owns."""
    now = utcnow()
    beat = update(WorkerRecord).where(WorkerRecord.id == worker_id).values(heartbeat_at=now)
    if session.execute(beat).rowcount == 0:  # type: ignore[attr-defined]
        session.add(WorkerRecord(id=worker_id, host=socket.gethostname(), pid=_pid(worker_id), heartbeat_at=now))
    lost = set()
    for c in claims:
        if session.execute(update(JobRecord).where(_fenced(worker_id, c)).values(heartbeat_at=now)).rowcount == 0:  # type: ignore[attr-defined]
            lost.add(c[0])
    return lost


def _pid(worker_id: str) -> int:
    tail = worker_id.rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else 0


def record_progress(session: Session, worker_id: str, claim: Claim, progress: dict[str, Any]) -> bool:
    """Write a progress snapshot; False if the worker lost the job."""
    values = {
        "episodes_done": int(progress["episodes_done"]),
        "env_steps": int(progress["env_steps"]),
        "smoothed_return": float(progress["smoothed_return"]),
        "progress_goal_rate": float(progress["goal_rate"]),
    }
    return bool(session.execute(update(JobRecord).where(_fenced(worker_id, claim)).values(**values)).rowcount)  # type: ignore[attr-defined]


def cancel_requested(session: Session, job_ids: list[str]) -> set[str]:
    if not job_ids:
        return set()
    rows = session.scalars(select(JobRecord.id).where(JobRecord.id.in_(job_ids), JobRecord.cancel_requested.is_(True)))
    return set(rows)


def finish(session: Session, worker_id: str, claim: Claim, status: JobStatus, **values: Any) -> bool:
    """Mark the run's outcome (fenced); False if the job was taken away meanwhile."""
    stmt = update(JobRecord).where(_fenced(worker_id, claim)).values(status=status.value, finished_at=utcnow(), heartbeat_at=None, **values)
    return bool(session.execute(stmt).rowcount)  # type: ignore[attr-defined]


def release(session: Session, worker_id: str, claim: Claim) -> bool:
    """Give a job back to the queue on a clean shutdown, without counting the interrupted attempt."""
    stmt = (
        update(JobRecord)
        .where(_fenced(worker_id, claim))
        .values(status=JobStatus.QUEUED.value, worker_id=None, heartbeat_at=None, attempts=JobRecord.attempts - 1)
    )
    return bool(session.execute(stmt).rowcount)  # type: ignore[attr-defined]


def requeue(session: Session, worker_id: str, claim: Claim, reason: str) -> bool:
    """Put a job whose run broke (not its input) back in the queue; the attempt counts."""
    stmt = (
        update(JobRecord)
        .where(_fenced(worker_id, claim))
        .values(status=JobStatus.QUEUED.value, worker_id=None, heartbeat_at=None, error=reason)
    )
    return bool(session.execute(stmt).rowcount)  # type: ignore[attr-defined]


def requeue_stale(session: Session, stale_seconds: float, max_attempts: int) -> tuple[int, int]:
    """Running jobs whose heartbeat is older than ``stale_seconds``: back to the queue, or failed
    after ``max_attempts`` claims (cancelled if a cancel was pending). Returns (requeued, failed)."""
    cutoff = utcnow() - timedelta(seconds=stale_seconds)
    stale = and_(JobRecord.status == JobStatus.RUNNING.value, JobRecord.heartbeat_at < cutoff)
    session.execute(
        update(JobRecord)
        .where(stale, JobRecord.cancel_requested.is_(True))
        .values(status=JobStatus.CANCELLED.value, finished_at=utcnow(), worker_id=None, error="cancelled (its worker stopped responding)")
    )
    failed = session.execute(
        update(JobRecord)
        .where(stale, JobRecord.attempts >= max_attempts)
        .values(
            status=JobStatus.FAILED.value,
            finished_at=utcnow(),
            worker_id=None,
            error=f"worker lost: no heartbeat for {stale_seconds:g} s on attempt {max_attempts} of {max_attempts}",
        )
    )
    requeued = session.execute(
        update(JobRecord)
        .where(stale)
        .values(status=JobStatus.QUEUED.value, worker_id=None, heartbeat_at=None, error="requeued: its worker stopped responding")
    )
    return requeued.rowcount, failed.rowcount  # type: ignore[attr-defined]


def forget_worker(session: Session, worker_id: str) -> None:
    session.execute(delete(WorkerRecord).where(WorkerRecord.id == worker_id))


def live_workers(session: Session, stale_seconds: float) -> int:
    cutoff = utcnow() - timedelta(seconds=stale_seconds)
    return len(session.scalars(select(WorkerRecord.id).where(WorkerRecord.heartbeat_at >= cutoff)).all())
