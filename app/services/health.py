"""Readiness: the database answers, and how many workers have a fresh heartbeat."""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.orm import Session

from app.storage.queue import live_workers, waiting_reason
from app.storage.unit_of_work import read


def readiness(session: Session, stale_seconds: float) -> tuple[int, str | None]:
    """(live workers, why queued jobs wait when there are none, as the last worker that could not run them said)."""
    with read(session):
        session.execute(text("SELECT 1"))
        workers = live_workers(session, stale_seconds)
        return workers, None if workers else waiting_reason(session)
