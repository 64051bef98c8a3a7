"""/v1/fields: create (idempotent), list, read, sample the grid, plan routes."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query, Response, status

from app.api.deps import RoutesDep, SessionDep, SettingsDep
from app.schemas.common import MAX_OFFSET, ListOf
from app.schemas.fields import FieldCreate, FieldPublic, GridOut, PlanRequest
from app.schemas.paths import PathsOut
from app.services import fields as svc
from app.services.fields import MAX_GRID_SAMPLES
from app.services.limits import check_obstacles

router = APIRouter(prefix="/v1/fields", tags=["fields"])


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=FieldPublic,
    responses={200: {"description": "an identical field already exists"}},
)
def create_field(body: FieldCreate, session: SessionDep, response: Response) -> Any:
    """Store a field (201), or return the stored one with the identical spec (200)."""
    record, created = svc.create_field(session, body.model_dump(exclude_none=True))
    session.commit()
    if not created:
        response.status_code = status.HTTP_200_OK
    return svc.field_public(record)


@router.get("", response_model=ListOf[FieldPublic])
def list_fields(session: SessionDep, limit: int = Query(50, ge=1, le=500), offset: int = Query(0, ge=0, le=MAX_OFFSET)) -> Any:
    items, count = svc.list_fields(session, limit, offset)
    return {"items": [svc.field_public(f) for f in items], "count": count}


@router.get("/{field_id}", response_model=FieldPublic)
def get_field(field_id: str, session: SessionDep) -> Any:
    return svc.field_public(svc.get_field(session, field_id))


@router.get("/{field_id}/grid", response_model=GridOut)
def get_grid(
    field_id: str,
    session: SessionDep,
    nx: int | None = Query(None, ge=2, le=MAX_GRID_SAMPLES),
    ny: int | None = Query(None, ge=2, le=MAX_GRID_SAMPLES),
) -> Any:
    """u, v (m/s) and the land mask on an ny x nx lattice (default: the field's grid_shape)."""
    return svc.sample_grid(session, svc.get_field(session, field_id), nx, ny)


@router.post("/{field_id}/plan", response_model=PathsOut)
def plan(field_id: str, body: PlanRequest, session: SessionDep, routes: RoutesDep, settings: SettingsDep) -> Any:
    """The full-knowledge planner's minimum-effort routes (effort_ratio 1), no training needed."""
    check_obstacles(settings, body.obstacles)
    return {"paths": routes.field_plan(session, field_id, body)}
