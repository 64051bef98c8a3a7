"""/v1/batches: algorithms x rewards x seeds in one request, with seed statistics."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, status

from app.api.deps import SessionDep, SettingsDep
from app.schemas.jobs import BatchCreate, BatchCreated, BatchPublic
from app.services import batches as svc

router = APIRouter(prefix="/v1/batches", tags=["batches"])


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=BatchCreated)
def submit_batch(body: BatchCreate, session: SessionDep, settings: SettingsDep) -> Any:
    batch, jobs = svc.submit_batch(session, settings, body)
    session.commit()
    return {"id": batch.id, "status": "queued", "job_ids": [j.id for j in jobs]}


@router.get("/{batch_id}", response_model=BatchPublic)
def get_batch(batch_id: str, session: SessionDep) -> Any:
    """Status counts, the jobs, and per (algorithm, reward) the converged-return statistics once all its seeds succeeded."""
    return svc.get_batch(session, batch_id)
