"""/v1/batches: algorithms x rewards x seeds in one request, with seed statistics."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, status

from app.api.deps import RoutesDep, SessionDep, SessionRoute, SettingsDep
from app.schemas.jobs import BatchCreate, BatchCreated, BatchPublic
from app.services import batches as svc

router = APIRouter(prefix="/v1/batches", tags=["batches"], route_class=SessionRoute)


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=BatchCreated)
def submit_batch(body: BatchCreate, session: SessionDep, settings: SettingsDep) -> Any:
    batch, jobs = svc.submit_batch(session, settings, body)
    return {"id": batch.id, "status": "queued", "job_ids": [j.id for j in jobs]}


@router.get("/{batch_id}", response_model=BatchPublic)
def get_batch(batch_id: str, session: SessionDep, routes: RoutesDep) -> Any:
    """Status counts, the jobs, and per (algorithm, reward), once all its seeds succeeded, the converged-return
    statistics and, from the field's default starts, effort, effort_ratio and goal rate over seeds (mean, 95 % CI)."""
    return svc.get_batch(session, batch_id, routes)


@router.delete("/{batch_id}", response_model=BatchPublic)
def cancel_batch(batch_id: str, session: SessionDep, routes: RoutesDep) -> Any:
    """Cancel every queued and running job of the batch in one transaction: queued ones at once,
    running ones within a second or two (their workers stop them). Finished jobs stay as they are."""
    return svc.cancel_batch(session, batch_id, routes)
