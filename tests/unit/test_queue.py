"""The job lifecycle (app/storage/queue.py) with the real migrations, on SQLite and PostgreSQL: fast, no server."""

from __future__ import annotations

import logging
import uuid
from datetime import timedelta

import pytest
from sqlalchemy import select, text, update
from sqlalchemy.exc import IntegrityError, StatementError
from sqlalchemy.orm import Session, sessionmaker

from app.storage import queue
from app.storage.models import BatchRecord, FieldRecord, JobRecord, JobStatus, WorkerRecord, utcnow


@pytest.fixture
def sessions(migrated: sessionmaker[Session]) -> sessionmaker[Session]:
    """The real migrations on a SQLite file, or on a PostgreSQL schema of its own (the claim's
    ``FOR UPDATE SKIP LOCKED`` path), with one field for the jobs."""
    with migrated.begin() as session:
        session.add(FieldRecord(id="f", spec_hash="h", name="f", source="lamb", spec={}, bounds={}, grid_shape=[2, 2], v_fm=1.0))
    return migrated


def add_jobs(sessions: sessionmaker[Session], n: int, batch: str | None = None, start: int = 0) -> list[str]:
    """``n`` queued jobs created one second apart from ``start`` s (so their order is the creation order)."""
    ids = []
    with sessions.begin() as session:
        if batch is not None and session.get(BatchRecord, batch) is None:
            session.add(BatchRecord(id=batch, field_id="f", spec={}))
            session.flush()
        for i in range(n):
            job_id = f"{batch or 'single'}-{start + i}-{uuid.uuid4().hex[:6]}"
            session.add(
                JobRecord(
                    id=job_id, field_id="f", batch_id=batch, algorithm="q_learning", reward="energy", episodes=10, seed=i,
                    goal=[1, 1], obstacles=[], vessel={}, hyperparameters={}, max_steps=10,
                    created_at=utcnow() + timedelta(seconds=start + i),
                )
            )  # fmt: skip
            ids.append(job_id)
    return ids


def claim(sessions: sessionmaker[Session], worker: str = "w") -> queue.Claim | None:
    with sessions.begin() as session:
        return queue.claim(session, worker)


def test_a_single_job_is_not_starved_by_a_batch_ahead_of_it(sessions: sessionmaker[Session]) -> None:
    add_jobs(sessions, 20, batch="big", start=0)
    (single,) = add_jobs(sessions, 1, start=100)
    first = claim(sessions)
    assert first is not None and first[0] == single


def test_batches_take_turns(sessions: sessionmaker[Session]) -> None:
    add_jobs(sessions, 5, batch="a", start=0)
    add_jobs(sessions, 5, batch="b", start=50)
    order = [claim(sessions) for _ in range(4)]
    assert [c[0].split("-")[0] for c in order if c] == ["a", "b", "a", "b"]


def test_cancel_batch_cancels_queued_and_flags_running_in_one_go(sessions: sessionmaker[Session], caplog: pytest.LogCaptureFixture) -> None:
    ids = add_jobs(sessions, 4, batch="x")
    other = add_jobs(sessions, 1, start=10)
    running = claim(sessions)
    assert running is not None and running[0] == other[0]
    running = claim(sessions)
    assert running is not None and running[0] == ids[0]
    with caplog.at_level(logging.INFO, logger="flowroute.queue"), sessions.begin() as session:
        assert queue.cancel_batch(session, "x") == (3, 1)
    with sessions() as session:
        statuses = {j.id: (j.status, j.cancel_requested) for j in session.query(JobRecord)}
    assert statuses[ids[0]] == (JobStatus.RUNNING, True)
    assert all(statuses[i] == (JobStatus.CANCELLED, True) for i in ids[1:])
    assert statuses[other[0]] == (JobStatus.RUNNING, False)
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("job_outcome")]
    assert len(lines) == 3 and all("from=queued to=cancelled" in line for line in lines)
    assert claim(sessions) is None


def test_release_requeues_without_counting_and_finish_is_fenced(sessions: sessionmaker[Session]) -> None:
    (job,) = add_jobs(sessions, 1)
    first = claim(sessions, "w1")
    assert first == (job, 1)
    with sessions.begin() as session:
        assert queue.release(session, "w1", first)
    second = claim(sessions, "w2")
    assert second == (job, 1)
    with sessions.begin() as session:
        assert not queue.finish(session, "w1", first, JobStatus.SUCCEEDED)  # w1 no longer owns it
        assert queue.finish(session, "w2", second, JobStatus.FAILED, error="x")
    with sessions.begin() as session:
        assert queue.cancel(session, [job]) == (0, 0)  # terminal: unchanged
        assert session.get(JobRecord, job).status == JobStatus.FAILED  # type: ignore[union-attr]


def test_the_database_refuses_statuses_outside_the_lifecycle(sessions: sessionmaker[Session]) -> None:
    add_jobs(sessions, 1)
    with pytest.raises(IntegrityError), sessions.begin() as session:
        session.execute(text("UPDATE jobs SET status = 'paused'"))
    with pytest.raises(IntegrityError), sessions.begin() as session:
        session.execute(text("UPDATE jobs SET status = 'running', worker_id = NULL"))


def test_a_forbidden_transition_is_refused_and_moves_nothing(sessions: sessionmaker[Session]) -> None:
    done, running = add_jobs(sessions, 2)
    first = claim(sessions)
    assert first is not None and first[0] == done
    with sessions.begin() as session:
        assert queue.finish(session, "w", first, JobStatus.SUCCEEDED)
    second = claim(sessions)
    assert second is not None and second[0] == running
    with pytest.raises(queue.ForbiddenTransition, match="succeeded -> queued"), sessions.begin() as session:
        job = session.get(JobRecord, done)
        assert job is not None
        job.status = JobStatus.QUEUED  # an ORM write obeys the table too
    with pytest.raises(queue.ForbiddenTransition, match="running -> running"), sessions.begin() as session:
        queue.finish(session, "w", second, JobStatus.RUNNING)
    with pytest.raises(StatementError, match="paused"), sessions.begin() as session:
        session.execute(update(JobRecord).where(JobRecord.id == running).values(status="paused"))  # not a JobStatus: never sent
    with sessions() as session:
        assert {job_id: status for job_id, status in session.execute(select(JobRecord.id, JobRecord.status))} == {done: "succeeded", running: "running"}
        assert session.execute(text("SELECT status FROM jobs WHERE id = :id"), {"id": done}).scalar_one() == "succeeded"


def test_transition_table() -> None:
    assert queue.allowed(JobStatus.QUEUED, JobStatus.RUNNING)
    assert queue.allowed(JobStatus.RUNNING, JobStatus.QUEUED)
    assert not queue.allowed(JobStatus.SUCCEEDED, JobStatus.QUEUED)
    assert not queue.allowed(JobStatus.QUEUED, JobStatus.SUCCEEDED)
    assert all(not queue.TRANSITIONS[s] for s in JobStatus if s.is_terminal)


def test_a_live_workers_heartbeat_drops_dead_workers_rows(sessions: sessionmaker[Session]) -> None:
    """A SIGKILLed worker never says goodbye: its row stayed in ``workers`` for good (issue 18)."""
    from app.settings import Settings
    from workers.runner import Worker

    with sessions.begin() as session:
        session.add(WorkerRecord(id="dead-1", host="h", pid=1, heartbeat_at=utcnow() - timedelta(hours=1)))
        session.add(WorkerRecord(id="quiet-2", host="h", pid=2, heartbeat_at=utcnow() - timedelta(seconds=5)))  # within its lease
    Worker(Settings(stale_seconds=30), sessions, worker_id="live-3")._beat_once()  # a real worker's beat, no Ray needed
    with sessions() as session:
        rows = {w.id for w in session.scalars(select(WorkerRecord))}
        assert rows == {"quiet-2", "live-3"} and queue.live_workers(session, 30) == 2
