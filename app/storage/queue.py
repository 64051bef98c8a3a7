"""The jobs table as a durable queue (after procrastinate's fetch_job / stalled-job recovery): the
whole job lifecycle lives here.

Claiming is one atomic statement: PostgreSQL locks the chosen queued row with
``FOR UPDATE SKIP LOCKED``; SQLite runs a single ``UPDATE ... WHERE id = (SELECT ...) RETURNING``
inside its one-writer-at-a-time transaction. A claim increments ``attempts``; every later write
by the worker is fenced on ``(id, worker_id, attempts)`` so a worker that lost its job (stale
heartbeat, requeued, claimed again elsewhere) changes nothing.

Fairness: single jobs go first (oldest first); among batches, the one with the fewest running
jobs goes next (round-robin), so a user's 200-job batch cannot starve a single job or another
batch queued behind it. Within a batch, jobs run in submission order.

Every status change is one of ``TRANSITIONS``, enforced where it is written: each queue write is
``UPDATE jobs SET status = <new> ... WHERE ... AND status IN (<the statuses it moves from>)`` built by
``_move``, which refuses a pair the table does not hold (``ForbiddenTransition``) before anything is
sent; an ORM assignment to ``JobRecord.status`` is checked the same way (``_check_assignment``), so a
row in another status is never moved. The database's CHECK constraint keeps the column to
``JobStatus``; each outcome is one structured log line ``job_outcome job=<id> from=<status> to=<status> ...``.
"""

from __future__ import annotations

import logging
import socket
from datetime import timedelta
from typing import Any

from sqlalchemy import Update, and_, case, delete, event, func, or_, select, update
from sqlalchemy.orm import Session, aliased
from sqlalchemy.orm.base import NEVER_SET, NO_VALUE

from app.storage.models import JobRecord, JobStatus, WorkerRecord, utcnow

log = logging.getLogger("flowroute.queue")

Claim = tuple[str, int]
"""(job id, attempt number): the fencing token of one run."""

Q, R, S, F, C = JobStatus.QUEUED, JobStatus.RUNNING, JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED
TRANSITIONS: dict[JobStatus, frozenset[JobStatus]] = {
    Q: frozenset({R, C}),  # claimed; cancelled before it started
    R: frozenset({S, F, C, Q}),  # outcomes; released on shutdown or requeued after a broken run
    S: frozenset(),
    F: frozenset(),
    C: frozenset(),
}
"""Which status may follow which; the terminal ones never change again."""


class ForbiddenTransition(ValueError):
    """A status write that ``TRANSITIONS`` does not hold."""


def allowed(old: JobStatus, new: JobStatus) -> bool:
    return new in TRANSITIONS[old]


def check_transition(old: JobStatus, new: JobStatus, job_id: str | None = None) -> None:
    if not allowed(old, new):
        job = f"job {job_id}: " if job_id else ""
        raise ForbiddenTransition(f"{job}{old} -> {new} is not a job transition (from {old}: {', '.join(sorted(TRANSITIONS[old])) or 'none'})")


def _move(old: JobStatus, new: JobStatus, where: Any, **values: Any) -> Update:
    """The one way the queue writes a status: ``UPDATE ... SET status = new WHERE <where> AND status = old``,
    refused unless ``old -> new`` is a transition; a row in any other status is left as it is."""
    check_transition(old, new)
    return update(JobRecord).where(where, JobRecord.status == old).values(status=new, **values)


@event.listens_for(JobRecord.status, "set", active_history=True)
def _check_assignment(target: JobRecord, value: Any, old: Any, _initiator: Any) -> None:
    """``job.status = new`` on a stored row obeys the same table (a new row may start anywhere the CHECK allows)."""
    if old not in (None, NO_VALUE, NEVER_SET) and value != old:
        check_transition(JobStatus(old), JobStatus(value), target.id)


def outcome(job_id: str, old: JobStatus, new: JobStatus, **fields: Any) -> None:
    """One structured line per lifecycle outcome (key=value, greppable, parseable)."""
    extra = " ".join(f"{k}={v}" for k, v in fields.items() if v is not None)
    log.info("job_outcome job=%s from=%s to=%s%s", job_id, old.value, new.value, f" {extra}" if extra else "")


def has_queued(session: Session) -> bool:
    return session.scalar(select(JobRecord.id).where(JobRecord.status == Q).limit(1)) is not None


def _next_job() -> Any:
    """The fair pick: single jobs first, then the batch with the fewest running jobs, oldest first."""
    running = aliased(JobRecord)
    busy = (
        select(func.count())
        .select_from(running)
        .where(running.batch_id == JobRecord.batch_id, running.status == R)
        .correlate(JobRecord)
        .scalar_subquery()
    )
    single_first = case((JobRecord.batch_id.is_(None), 0), else_=1)
    return (
        select(JobRecord.id)
        .where(JobRecord.status == Q)
        .order_by(single_first, busy, JobRecord.created_at, JobRecord.id)
        .limit(1)
    )


def claim(session: Session, worker_id: str) -> Claim | None:
    """Atomically take the next queued job (see the module docstring) for ``worker_id``."""
    now = utcnow()
    pick = _next_job()
    if session.get_bind().dialect.name == "postgresql":
        job_id = session.scalar(pick.with_for_update(skip_locked=True, of=JobRecord))
        if job_id is None:
            return None
        target: Any = JobRecord.id == job_id
    else:
        target = JobRecord.id == pick.scalar_subquery()
    row = session.execute(
        _move(
            Q,
            R,
            target,
            worker_id=worker_id,
            attempts=JobRecord.attempts + 1,
            heartbeat_at=now,
            started_at=now,
            episodes_done=0,
            env_steps=0,
            error=None,
        ).returning(JobRecord.id, JobRecord.attempts)
    ).first()
    if row is None:
        return None
    outcome(row[0], Q, R, worker=worker_id, attempt=row[1])
    return (row[0], row[1])


def cancel(session: Session, job_ids: list[str]) -> tuple[int, int]:
    """Cancel queued jobs at once and flag running ones for their workers, in the caller's one
    transaction; finished jobs are left as they are. Returns (cancelled, flagged)."""
    if not job_ids:
        return 0, 0
    done = session.execute(
        _move(Q, C, JobRecord.id.in_(job_ids), cancel_requested=True, finished_at=utcnow(), error="cancelled before it started").returning(JobRecord.id)
    ).scalars().all()
    flagged = session.execute(
        update(JobRecord)
        .where(JobRecord.id.in_(job_ids), JobRecord.status == R, JobRecord.cancel_requested.is_(False))
        .values(cancel_requested=True)
        .returning(JobRecord.id)
    ).scalars().all()
    for job_id in done:
        outcome(job_id, Q, C, reason="cancel_requested")
    for job_id in flagged:
        log.info("job_cancel_requested job=%s status=running", job_id)
    return len(done), len(flagged)


def cancel_batch(session: Session, batch_id: str) -> tuple[int, int]:
    """Every queued and running job of the batch, in one transaction (see ``cancel``)."""
    ids = session.scalars(select(JobRecord.id).where(JobRecord.batch_id == batch_id, JobRecord.status.in_((Q, R)))).all()
    return cancel(session, list(ids))


def _owned(worker_id: str, claim: Claim) -> Any:
    """The claimed run's row: its status is the caller's to add (``_fenced``, or ``_move`` from running)."""
    job_id, attempt = claim
    return and_(JobRecord.id == job_id, JobRecord.worker_id == worker_id, JobRecord.attempts == attempt)


def _fenced(worker_id: str, claim: Claim) -> Any:
    return and_(_owned(worker_id, claim), JobRecord.status == R)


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


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def record_progress(session: Session, worker_id: str, claim: Claim, progress: dict[str, Any]) -> bool:
    """Write a progress snapshot; False if the worker lost the job."""
    values = {
        "episodes_done": int(progress["episodes_done"]),
        "env_steps": int(progress["env_steps"]),
        "smoothed_return": float(progress["smoothed_return"]),
        "progress_goal_rate": float(progress["goal_rate"]),
        "episodes_per_second": _optional_float(progress["episodes_per_second"]),
        "eta_seconds": _optional_float(progress["eta_seconds"]),
    }
    return bool(session.execute(update(JobRecord).where(_fenced(worker_id, claim)).values(**values)).rowcount)  # type: ignore[attr-defined]


def cancel_requested(session: Session, job_ids: list[str]) -> set[str]:
    if not job_ids:
        return set()
    rows = session.scalars(select(JobRecord.id).where(JobRecord.id.in_(job_ids), JobRecord.cancel_requested.is_(True)))
    return set(rows)


def finish(session: Session, worker_id: str, claim: Claim, status: JobStatus, **values: Any) -> bool:
    """Mark the run's outcome (fenced); False if the job was taken away meanwhile."""
    stmt = _move(R, status, _owned(worker_id, claim), finished_at=utcnow(), heartbeat_at=None, **values)
    stored = bool(session.execute(stmt).rowcount)  # type: ignore[attr-defined]
    if stored:
        outcome(claim[0], R, status, worker=worker_id, attempt=claim[1], error=_quoted(values.get("error")))
    return stored


def _quoted(text: str | None) -> str | None:
    return None if text is None else '"' + text.replace('"', "'") + '"'


def release(session: Session, worker_id: str, claim: Claim) -> bool:
    """Give a job back to the queue on a clean shutdown, without counting the interrupted attempt."""
    stmt = _move(R, Q, _owned(worker_id, claim), worker_id=None, heartbeat_at=None, attempts=JobRecord.attempts - 1)
    released = bool(session.execute(stmt).rowcount)  # type: ignore[attr-defined]
    if released:
        outcome(claim[0], R, Q, worker=worker_id, reason="released_on_shutdown")
    return released


def requeue(session: Session, worker_id: str, claim: Claim, reason: str) -> bool:
    """Put a job whose run broke (not its input) back in the queue; the attempt counts."""
    stmt = _move(R, Q, _owned(worker_id, claim), worker_id=None, heartbeat_at=None, error=reason)
    requeued = bool(session.execute(stmt).rowcount)  # type: ignore[attr-defined]
    if requeued:
        outcome(claim[0], R, Q, worker=worker_id, attempt=claim[1], error=_quoted(reason))
    return requeued


def requeue_stale(session: Session, stale_seconds: float, max_attempts: int) -> tuple[int, int]:
    """Running jobs whose heartbeat is older than ``stale_seconds``: back to the queue, or failed
    after ``max_attempts`` claims (cancelled if a cancel was pending). Returns (requeued, failed)."""
    cutoff = utcnow() - timedelta(seconds=stale_seconds)
    stale = JobRecord.heartbeat_at < cutoff

    def move(where: Any, status: JobStatus, **values: Any) -> list[str]:
        stmt = _move(R, status, where, worker_id=None, **values).returning(JobRecord.id)
        ids = list(session.execute(stmt).scalars().all())
        for job_id in ids:
            outcome(job_id, R, status, reason="worker_stale")
        return ids

    move(and_(stale, JobRecord.cancel_requested.is_(True)), C, finished_at=utcnow(), error="cancelled (its worker stopped responding)")
    failed = move(
        and_(stale, JobRecord.attempts >= max_attempts),
        F,
        finished_at=utcnow(),
        error=f"worker lost: no heartbeat for {stale_seconds:g} s on attempt {max_attempts} of {max_attempts}",
    )
    requeued = move(stale, Q, heartbeat_at=None, error="requeued: its worker stopped responding")
    return len(requeued), len(failed)


def forget_worker(session: Session, worker_id: str) -> None:
    session.execute(delete(WorkerRecord).where(WorkerRecord.id == worker_id))


def forget_dead_workers(session: Session, stale_seconds: float) -> int:
    """Drop the rows of workers whose heartbeat is older than ``stale_seconds`` (killed ones never say goodbye;
    their jobs are requeued by ``requeue_stale``). Returns how many."""
    cutoff = utcnow() - timedelta(seconds=stale_seconds)
    return int(session.execute(delete(WorkerRecord).where(WorkerRecord.heartbeat_at < cutoff)).rowcount)  # type: ignore[attr-defined]


WAITING = "waiting: "
"""How a queued job's ``error`` starts while the worker that would run it cannot (``note_waiting``); a claim clears it."""


def note_waiting(session: Session, worker_id: str, reason: str) -> None:
    """A worker that cannot run jobs (its Ray does not start): off the live list, and every queued job says why."""
    forget_worker(session, worker_id)
    session.execute(
        update(JobRecord)
        .where(JobRecord.status == Q, or_(JobRecord.error.is_(None), JobRecord.error.startswith(WAITING)))
        .values(error=WAITING + reason)
    )


def waiting_reason(session: Session) -> str | None:
    """Why queued jobs wait, as the last worker that could not run them said (``note_waiting``)."""
    row = session.scalar(select(JobRecord.error).where(JobRecord.status == Q, JobRecord.error.startswith(WAITING)).limit(1))
    return None if row is None else row[len(WAITING) :]


def live_workers(session: Session, stale_seconds: float) -> int:
    cutoff = utcnow() - timedelta(seconds=stale_seconds)
    return len(session.scalars(select(WorkerRecord.id).where(WorkerRecord.heartbeat_at >= cutoff)).all())
