"""/v1/fields: create (idempotent; analytic, CMEMS snapshot or NetCDF upload), list, read, sample the grid, plan routes."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

from fastapi import APIRouter, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from app.api.client_gone import unless_client_gone
from app.api.deps import RoutesDep, SessionDep, SessionRoute, SettingsDep
from app.api.errors import ServiceDown
from app.api.export import ROUTE_DOCUMENTS, FormatQuery, negotiate, request_of, route_document
from app.api.middleware import MULTIPART_TYPE, media_type
from app.domain.algorithms.cancel import CancelFlag
from app.domain.errors import InvalidInput
from app.schemas.common import MAX_OFFSET, ListOf
from app.schemas.departures import DeparturesOut, DeparturesRequest
from app.schemas.fields import FieldCreate, FieldPublic, GridOut, PlanRequest
from app.schemas.paths import PathsOut
from app.services import fields as svc
from app.services import gridded
from app.services.departures import field_departures
from app.services.fields import MAX_GRID_SAMPLES
from app.services.limits import check_obstacles

router = APIRouter(prefix="/v1/fields", tags=["fields"], route_class=SessionRoute)


MAX_NAME_CHARS = 200
UPLOAD_PARTS = frozenset({"source", "name", "file", "bbox", "time", "time_start", "time_end", "depth"})

CREATE_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/FieldCreate"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file", "bbox"],
                    "properties": {
                        "source": {"type": "string", "enum": ["netcdf"], "default": "netcdf"},
                        "file": {"type": "string", "format": "binary", "description": "a NetCDF file (netCDF-3 or netCDF-4)"},
                        "bbox": {"type": "string", "description": "LON_MIN,LAT_MIN,LON_MAX,LAT_MAX (or a JSON list)"},
                        "time": {"type": "string", "description": "ISO-8601; optional when the file has one step"},
                        "time_start": {"type": "string", "description": "ISO-8601: a window's start (instead of time), with time_end"},
                        "time_end": {"type": "string", "description": "ISO-8601: keep every time step from time_start to this"},
                        "depth": {"type": "number", "description": "m; default the surface level"},
                        "name": {"type": "string", "maxLength": 200},
                    },
                }
            },
        },
    }
}
"""Two bodies on one path: JSON (lamb, cmems) or a multipart NetCDF upload, which FastAPI cannot declare itself."""


class _InMemoryParser(MultiPartParser):
    """Keeps the file part in memory: the middleware caps the body, and an upload is never written outside the cache dir."""


def _body_errors(exc: ValidationError) -> RequestValidationError:
    return RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors()])


async def _json_request(request: Request) -> dict[str, Any]:
    try:
        payload = await request.json()
    except ValueError:
        raise RequestValidationError([{"loc": ("body",), "msg": "the body is not valid JSON", "type": "json_invalid"}]) from None
    try:
        return FieldCreate.model_validate(payload).model_dump(exclude_none=True)
    except ValidationError as exc:
        raise _body_errors(exc) from None


async def _upload_request(request: Request, max_bytes: int) -> tuple[dict[str, Any], bytes]:
    """The form's fields and the file's bytes (``bbox`` as a list; ``depth`` as a number)."""
    parser = _InMemoryParser(request.headers, request.stream(), max_files=1, max_fields=len(UPLOAD_PARTS))
    parser.spool_max_size = max_bytes + 1
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise InvalidInput("file", f"malformed multipart body ({exc.message})") from None
    fields: dict[str, Any] = {}
    data = b""
    for key, value in form.multi_items():
        if key not in UPLOAD_PARTS:
            raise InvalidInput(key, f"unknown form field; known: {', '.join(sorted(UPLOAD_PARTS))}")
        if key == "file":
            if not isinstance(value, UploadFile):
                raise InvalidInput("file", "must be a file part (filename set)")
            data = await value.read()
        elif isinstance(value, str) and value.strip():
            fields[key] = value.strip()
    if len(fields.get("name", "")) > MAX_NAME_CHARS:
        raise InvalidInput("name", f"at most {MAX_NAME_CHARS} characters")
    if any("\x00" in value for value in fields.values()):
        raise InvalidInput(next(k for k, v in fields.items() if "\x00" in v), "contains a NUL character")
    if fields.setdefault("source", "netcdf") != "netcdf":
        raise InvalidInput("source", "a multipart upload creates a 'netcdf' field; other sources take a JSON body")
    if "bbox" in fields and fields["bbox"].startswith("["):
        fields["bbox"] = fields["bbox"].strip("[]")
    if "depth" in fields:
        try:
            fields["depth"] = float(fields["depth"])
        except ValueError:
            raise InvalidInput("depth", "must be a number (m)") from None
    return fields, data


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=FieldPublic,
    responses={
        200: {"description": "an identical field already exists"},
        503: {"model": ServiceDown, "description": "CMEMS credentials missing or rejected, or CMEMS unreachable: the message says what to set"},
        504: {"model": ServiceDown, "description": "the CMEMS fetch passed FLOWROUTE_CMEMS_DEADLINE_SECONDS"},
    },
    openapi_extra=CREATE_BODY,
)
async def create_field(request: Request, session: SessionDep, settings: SettingsDep, response: Response) -> Any:
    """Store a field (201), or return the stored one with the identical spec (200).

    JSON: ``lamb`` (bounds, vortices) or ``cmems`` (bbox, time, depth, dataset_id: fetched once,
    then served from the snapshot index). Multipart: a NetCDF upload (file, bbox, time, depth).
    Imports and downloads run in the threadpool, never on the event loop.
    """
    work: Callable[[], svc.Created]
    if media_type(request.headers) == MULTIPART_TYPE:  # as BodyGuard decided: case-insensitive
        fields, data = await _upload_request(request, settings.max_upload_bytes)
        work = partial(gridded.create_upload_field, session, settings, fields, data)
    else:
        body = await _json_request(request)
        if body.get("source") == gridded.CMEMS.name:
            work = partial(gridded.create_cmems_field, session, settings, body)
        else:
            work = partial(svc.create_field, session, body, "", settings.max_field_samples)
    record, created = await run_in_threadpool(work)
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
    time: str | None = Query(None, max_length=64, description="ISO-8601 on a geographic field, s on a metric one; default: the first time"),
) -> Any:
    """u, v (m/s) and the land mask on an ny x nx lattice (default: the field's grid_shape) at a time
    (linear between snapshots, held at the first before it and the last after it)."""
    return svc.sample_grid(session, svc.get_field(session, field_id), nx, ny, time)


@router.post("/{field_id}/plan", response_model=PathsOut, responses=ROUTE_DOCUMENTS)
async def plan(
    field_id: str, body: PlanRequest, session: SessionDep, routes: RoutesDep, settings: SettingsDep, request: Request, format_: FormatQuery = None
) -> Any:
    """The full-knowledge planner's minimum-effort routes (effort_ratio 1), no training needed; JSON, GeoJSON or GPX.
    Runs on the thread pool, and stops if the client hangs up first."""
    fmt = negotiate(request, format_)

    def answer(cancel: CancelFlag) -> Any:
        check_obstacles(settings, body.obstacles)
        planned = routes.field_plan(session, field_id, body, cancel)
        about = routes.plan_provenance(session, field_id, request_of(request, body))
        return route_document(planned, fmt, "planner", {"strategy": body.strategy}, about)

    return await unless_client_gone(request, answer, f"POST /plan on field {field_id}")


@router.post("/{field_id}/departures", response_model=DeparturesOut)
async def departures(
    field_id: str, body: DeparturesRequest, session: SessionDep, routes: RoutesDep, settings: SettingsDep, request: Request
) -> Any:
    """The best departure in a window: the time-dependent planner's route from each start at each departure
    (``window``, every ``every``), in parallel; per start the least-effort one that arrives (``best``) and the
    latest that meets ``arrive_by`` (``latest``). Stops if the client hangs up first."""

    def answer(cancel: CancelFlag) -> Any:
        check_obstacles(settings, body.obstacles)
        answer = field_departures(session, settings, field_id, body, cancel)
        return {**answer, "provenance": routes.plan_provenance(session, field_id, request_of(request, body))}

    return await unless_client_gone(request, answer, f"POST /departures on field {field_id}")
