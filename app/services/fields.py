"""Field use-cases: create (idempotent by spec), read, sample the grid the viewer draws."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.domain.errors import InvalidInput
from app.domain.fields.base import FlowField, max_flow_speed
from app.domain.fields.gridded import GriddedField
from app.services.cache import BuildOnceLRU
from app.services.errors import NotFound
from app.services.sources import PreparedField, default_grid_shape, geo_frame, load_flow, spec_source
from app.storage.blobs import get_blob, put_blob
from app.storage.models import FieldRecord

MAX_GRID_SAMPLES = 400

# Fields never change once stored, so their flow objects can be shared by every request.
_flows: BuildOnceLRU[FlowField] = BuildOnceLRU(256)


def prefixed(exc: InvalidInput, prefix: str) -> InvalidInput:
    """The same error with its field nested under ``prefix`` (an inline field in a job request)."""
    return InvalidInput(f"{prefix}.{exc.field}" if prefix else exc.field, exc.reason)


def find_field(session: Session, spec_hash: str) -> FieldRecord | None:
    """The stored field with this spec hash, if any."""
    return session.scalar(select(FieldRecord).where(FieldRecord.spec_hash == spec_hash))


def create_field(session: Session, request: dict[str, Any], where: str = "") -> tuple[FieldRecord, bool]:
    """Store a field described by its JSON request, or find the one with an identical spec. Returns (record, created)."""
    try:
        prepared = spec_source(str(request.get("source", "lamb"))).prepare(request)
    except InvalidInput as exc:
        raise prefixed(exc, where) from None
    return store_field(session, prepared, request)


def store_field(
    session: Session, prepared: PreparedField, request: dict[str, Any], data_blob_id: str | None = None
) -> tuple[FieldRecord, bool]:
    """Insert ``prepared`` unless its spec is stored already; ``data_blob_id`` reuses a stored blob for its data."""
    existing = find_field(session, prepared.spec_hash)
    if existing is not None:
        return existing, False
    flow = prepared.flow
    geo = geo_frame(flow)
    shape = (flow.y.size, flow.x.size) if isinstance(flow, GriddedField) else default_grid_shape(flow.bounds)
    starts = request.get("starts")
    if data_blob_id is None and prepared.data is not None:
        data_blob_id = put_blob(session, "field", prepared.data)
    record = FieldRecord(
        id=uuid.uuid4().hex,
        spec_hash=prepared.spec_hash,
        name=str(request.get("name") or f"{prepared.source}-{prepared.spec_hash[:8]}"),
        source=prepared.source,
        spec={**prepared.spec, **({"starts": [list(map(float, s)) for s in starts]} if starts else {})},
        bounds=flow.bounds.to_dict(),
        grid_shape=list(shape),
        v_fm=max_flow_speed(flow),
        geo=None if geo is None else {"lon0": geo.lon0, "lat0": geo.lat0},
        data_blob_id=data_blob_id,
    )
    try:
        with session.begin_nested():
            session.add(record)
    except IntegrityError:
        # Another request stored the same spec between our lookup and insert.
        same = find_field(session, prepared.spec_hash)
        assert same is not None
        return same, False
    return record, True


def get_field(session: Session, field_id: str) -> FieldRecord:
    record = session.get(FieldRecord, field_id)
    if record is None:
        raise NotFound("field", field_id)
    return record


def list_fields(session: Session, limit: int, offset: int) -> tuple[list[FieldRecord], int]:
    items = session.scalars(select(FieldRecord).order_by(FieldRecord.created_at, FieldRecord.id).limit(limit).offset(offset)).all()
    return list(items), int(session.scalar(select(func.count()).select_from(FieldRecord)) or 0)


def field_data(session: Session, record: FieldRecord) -> bytes | None:
    return None if record.data_blob_id is None else get_blob(session, record.data_blob_id)


def flow_of(session: Session, record: FieldRecord) -> FlowField:
    """The field's flow object, loaded once per process."""
    return _flows.get(record.id, lambda: load_flow(record.spec, field_data(session, record)))


def field_public(record: FieldRecord) -> dict[str, Any]:
    return {
        "id": record.id,
        "name": record.name,
        "source": record.source,
        "bounds": record.bounds,
        "grid_shape": record.grid_shape,
        "v_fm": record.v_fm,
        "geo": record.geo,
        "created_at": record.created_at,
    }


def sample_grid(session: Session, record: FieldRecord, nx: int | None, ny: int | None) -> dict[str, Any]:
    """u, v and land on an ``ny x nx`` lattice over the bounds (default: the field's grid shape, capped)."""
    flow = flow_of(session, record)
    default_ny, default_nx = (min(n, MAX_GRID_SAMPLES) for n in record.grid_shape)
    nx, ny = nx or default_nx, ny or default_ny
    b = flow.bounds
    xs = np.linspace(b.x_min, b.x_max, nx)
    ys = np.linspace(b.y_min, b.y_max, ny)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    uv = flow.velocity(points)
    land = flow.is_land(points) if isinstance(flow, GriddedField) else np.zeros(points.shape[0], dtype=bool)
    land |= ~np.isfinite(uv).all(axis=1)

    def component(c: int) -> list[list[float | None]]:
        values = np.round(uv[:, c], 6).reshape(ny, nx)
        mask = land.reshape(ny, nx)
        return [[None if m else float(v) for v, m in zip(row, mrow, strict=True)] for row, mrow in zip(values, mask, strict=True)]

    return {
        "bounds": record.bounds,
        "x": xs.tolist(),
        "y": ys.tolist(),
        "u": component(0),
        "v": component(1),
        "land": land.reshape(ny, nx).tolist(),
        "v_fm": record.v_fm,
    }
