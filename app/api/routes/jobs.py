"""/v1/jobs: submit, list, read, cancel; curve, policy, paths, evaluations of a job."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query, Request, Response, status

from app.api.client_gone import unless_client_gone
from app.api.deps import RoutesDep, SessionDep, SessionRoute, SettingsDep
from app.api.export import ROUTE_DOCUMENTS, FormatQuery, negotiate, request_of, require_finite, route_document
from app.domain.algorithms.cancel import CancelFlag
from app.schemas.common import MAX_OFFSET, ListOf
from app.schemas.jobs import CurveOut, JobCreate, JobPublic
from app.schemas.paths import UNITS, EvaluationOut, EvaluationRequest, PathsOut, PathsRequest
from app.services import jobs as svc

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], route_class=SessionRoute)

INLINE_POINTS = 8 * 200
"""Path queries of up to this many route points (starts x max_steps) on a loaded job skip the thread pool (see ``job_paths``)."""


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic)
def submit_job(body: JobCreate, session: SessionDep, settings: SettingsDep) -> Any:
    """Queue a training job; answered only once the job row is committed."""
    return svc.job_public(svc.submit_job(session, settings, body))


@router.get("", response_model=ListOf[JobPublic])
def list_jobs(
    session: SessionDep,
    status: str | None = None,
    field_id: str | None = None,
    batch_id: str | None = None,
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0, le=MAX_OFFSET),
) -> Any:
    items, count = svc.list_jobs(session, status, field_id, batch_id, limit, offset)
    return {"items": [svc.job_public(j) for j in items], "count": count}


@router.get("/{job_id}", response_model=JobPublic)
def get_job(job_id: str, session: SessionDep) -> Any:
    return svc.job_public(svc.get_job(session, job_id))


@router.delete("/{job_id}", response_model=JobPublic)
def cancel_job(job_id: str, session: SessionDep, settings: SettingsDep) -> Any:
    """Cancel: a queued job at once, a running one within a second or two. A finished job is returned unchanged."""
    return svc.job_public(svc.cancel_job(session, job_id, settings.cancel_wait_seconds))


@router.get("/{job_id}/curve", response_model=CurveOut)
def get_curve(job_id: str, session: SessionDep) -> Any:
    """Return per episode and its moving mean (empty until the job succeeds)."""
    return svc.job_curve(session, svc.get_job(session, job_id))


@router.get("/{job_id}/policy", response_class=Response, responses={200: {"content": {svc.POLICY_MEDIA_TYPE: {}}}})
def get_policy(job_id: str, session: SessionDep) -> Response:
    """The trained policy as ``.npz`` (format: app/domain/algorithms/policy.py)."""
    data = svc.job_policy(session, job_id)
    headers = {"Content-Disposition": f'attachment; filename="policy-{job_id}.npz"'}
    return Response(data, media_type=svc.POLICY_MEDIA_TYPE, headers=headers)


@router.post("/{job_id}/paths", response_model=PathsOut, responses=ROUTE_DOCUMENTS)
async def job_paths(job_id: str, body: PathsRequest, routes: RoutesDep, request: Request, format_: FormatQuery = None) -> Any:
    """The trained policy's routes from each start, with effort_ratio against the planner; JSON, GeoJSON or GPX.

    A small query on a loaded job is answered on the event loop (well under a millisecond per start;
    the hop to a worker thread cost more than the routes); loading a job or its planner, or a large
    query, runs in the thread pool.
    """
    fmt = negotiate(request, format_)

    def answer(cancel: CancelFlag | None = None) -> Response:
        paths, algorithm = routes.job_paths(job_id, body.starts, body.starts_lonlat, body.departure, body.strategy, cancel, body.arrive_by)
        about = routes.job_provenance(job_id, request_of(request, body))
        return route_document(paths, fmt, algorithm, {"strategy": body.strategy}, about)

    if routes.is_warm(job_id, len(body.starts or body.starts_lonlat or ()), INLINE_POINTS):
        return answer()
    return await unless_client_gone(request, answer, f"POST /paths of job {job_id}")


@router.post("/{job_id}/evaluations", response_model=EvaluationOut)
async def evaluate(job_id: str, body: EvaluationRequest, routes: RoutesDep, request: Request) -> Any:
    """Zero-shot: the frozen policy on the field with one vortex moved (paper Exp 3/4); stops if the client hangs up."""

    def answer(cancel: CancelFlag) -> Any:
        routed, field = routes.evaluate(job_id, body.move_vortex, body.percent, body.starts, body.starts_lonlat, cancel)
        paths = [r.public for r in routed]
        require_finite(paths)
        return {"units": UNITS, "paths": paths, "field": field, "provenance": routes.job_provenance(job_id, request_of(request, body))}

    return await unless_client_gone(request, answer, f"POST /evaluations of job {job_id}")
