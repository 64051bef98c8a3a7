"""Field use-cases: create (idempotent by spec), read, sample the grid the viewer draws."""

from __future__ import annotations

import math
import uuid
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.domain.errors import InvalidInput
from app.domain.experiments import parse_departure
from app.domain.fields.base import FlowField, max_flow_speed
from app.domain.fields.gridded import GriddedField
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.paths import format_time
from app.services import heap
from app.services.cache import BuildOnceLRU
from app.services.errors import NotFound
from app.services.limits import check_field_samples
from app.services.sources import PreparedField, SpecSource, default_grid_shape, geo_frame, get_source, load_flow, spec_source
from app.settings import Settings
from app.storage.blobs import get_blob, put_blob
from app.storage.models import FieldRecord
from app.storage.unit_of_work import compute, read, write

MAX_GRID_SAMPLES = 400
DEFAULT_MAX_SAMPLES: int = Settings.model_fields["max_field_samples"].default

Created = tuple[FieldRecord, bool]
"""A stored field and whether this request created it (201) or found it (200)."""

FLOW_CACHE_BYTES = 512 * 1024 * 1024
"""Memory for loaded flows: a gridded field of 250,000 nodes and a day of hourly snapshots is 96 MB."""


def flow_bytes(flow: FlowField) -> int:
    """Estimated memory of a loaded flow: a gridded field's u and v (an analytic one is a few vortices)."""
    return 1000 + (flow.u.nbytes + flow.v.nbytes if isinstance(flow, GriddedField) else 0)


# Fields never change once stored, so their flow objects can be shared by every request.
_flows: BuildOnceLRU[FlowField] = BuildOnceLRU(256, flow_bytes, FLOW_CACHE_BYTES)


def prefixed(exc: InvalidInput, prefix: str) -> InvalidInput:
    """The same error with its field nested under ``prefix`` (an inline field in a job request)."""
    return InvalidInput(f"{prefix}.{exc.field}" if prefix else exc.field, exc.reason)


def find_field(session: Session, spec_hash: str) -> FieldRecord | None:
    """The stored field with this spec hash, if any."""
    return session.scalar(select(FieldRecord).where(FieldRecord.spec_hash == spec_hash))


def prepare_field(request: dict[str, Any], where: str = "", max_samples: int = DEFAULT_MAX_SAMPLES) -> PreparedField:
    """A field described by its JSON request, validated and built, not stored (no database)."""
    try:
        if isinstance(request.get("bounds"), dict):
            check_field_samples(max_samples, request["bounds"])
        return spec_source(str(request.get("source", "lamb"))).prepare(request)
    except InvalidInput as exc:
        raise prefixed(exc, where) from None


def create_field(session: Session, request: dict[str, Any], where: str = "", max_samples: int = DEFAULT_MAX_SAMPLES) -> Created:
    """Store a field described by its JSON request, or find the one with an identical spec. Returns (record, created)."""
    return store_field(session, prepare_field(request, where, max_samples), request)


MAX_FLOW_SPEED = 1000.0
"""m/s, like the vessel's cap: beyond it route efforts (speed squared over time) overflow to infinity."""


def check_flow_speed(source: str, v_fm: float) -> None:
    """Refuse a field whose flow is not finite or absurdly fast (a vortex's huge gamma or tiny delta, data in wrong units)."""
    if not math.isfinite(v_fm) or v_fm > MAX_FLOW_SPEED:
        where, cause = ("vortices", "lower a vortex's gamma or raise its delta") if source == "lamb" else ("file", "are u and v in m/s?")
        raise InvalidInput(where, f"the flow reaches {v_fm:.3g} m/s, over {MAX_FLOW_SPEED:g} m/s: {cause}")


def store_field(
    session: Session, prepared: PreparedField, request: dict[str, Any], data_blob_id: str | None = None
) -> Created:
    """Insert ``prepared`` unless its spec is stored already; ``data_blob_id`` reuses a stored blob for its data.

    Everything slow (the speed scan) is computed before the write begins: on SQLite a transaction
    holds the database's write lock from its first statement. Inside a caller's ``write`` block
    (a job's inline field) it is committed with the caller's writes."""
    flow = prepared.flow
    geo = geo_frame(flow)
    shape = (flow.y.size, flow.x.size) if isinstance(flow, GriddedField) else default_grid_shape(flow.bounds)
    v_fm = max_flow_speed(flow)
    check_flow_speed(prepared.source, v_fm)
    starts = request.get("starts")
    spec = {
        **prepared.spec,
        "times": field_times(flow),
        "time_varying": not flow.is_static,
        **({"starts": [list(map(float, s)) for s in starts]} if starts else {}),
    }
    with write(session):
        existing = find_field(session, prepared.spec_hash)
        if existing is not None:
            return existing, False
        try:
            # The blob and its field in one savepoint: when another request stored the same spec between our
            # lookup and insert, both go (the blob, flushed before it, outlived the failed insert as an orphan).
            with session.begin_nested():
                blob_id = put_blob(session, "field", prepared.data) if data_blob_id is None and prepared.data is not None else data_blob_id
                record = FieldRecord(
                    id=uuid.uuid4().hex,
                    spec_hash=prepared.spec_hash,
                    name=str(request.get("name") or f"{prepared.source}-{prepared.spec_hash[:8]}"),
                    source=prepared.source,
                    spec=spec,
                    bounds=flow.bounds.to_dict(),
                    grid_shape=list(shape),
                    v_fm=v_fm,
                    geo=None if geo is None else {"lon0": geo.lon0, "lat0": geo.lat0},
                    data_blob_id=blob_id,
                )
                session.add(record)
        except IntegrityError:
            # Another request stored the same spec between our lookup and insert.
            same = find_field(session, prepared.spec_hash)
            assert same is not None
            return same, False
    return record, True


def get_field(session: Session, field_id: str) -> FieldRecord:
    with read(session):
        record = session.get(FieldRecord, field_id)
    if record is None:
        raise NotFound("field", field_id)
    return record


def list_fields(session: Session, limit: int, offset: int) -> tuple[list[FieldRecord], int]:
    with read(session):
        items = session.scalars(select(FieldRecord).order_by(FieldRecord.created_at, FieldRecord.id).limit(limit).offset(offset)).all()
        return list(items), int(session.scalar(select(func.count()).select_from(FieldRecord)) or 0)


def field_data(session: Session, record: FieldRecord) -> bytes | None:
    return None if record.data_blob_id is None else get_blob(session, record.data_blob_id)


def flow_of(session: Session, record: FieldRecord) -> FlowField:
    """The field's flow object, loaded once per process. The (slow) import, and the wait for another
    thread's import of it, hold no transaction (on SQLite it would hold everyone's turn)."""
    flow = _flows.peek(record.id)
    if flow is not None:
        return flow
    compute(session)

    def build() -> FlowField:
        with read(session):
            data = field_data(session, record)
        flow = load_flow(record.spec, data)
        heap.trim()  # a gridded field's import buffers are free now
        return flow

    return _flows.get(record.id, build)


def field_times(flow: FlowField) -> list[str | float]:
    """The snapshot times as the API shows them: ISO on geographic fields, seconds on metric ones."""
    times = flow.times if flow.times is not None else np.zeros(1)
    if geo_frame(flow) is not None and np.all(times == np.round(times)):  # data's whole seconds: one numpy call for 100,000 steps
        return [f"{t}Z" for t in np.datetime_as_string(times.astype(np.int64).astype("datetime64[s]"), unit="s")]
    return [format_time(float(t), geo_frame(flow) is not None) for t in times]


def time_varying(record: FieldRecord) -> bool:
    """Whether the field's flow changes with time: the domain's ``not flow.is_static`` (several snapshots, or
    drifting vortices), kept in the stored spec when the field was made. A field stored before the spec kept it
    asks its analytic flow, built from the spec alone at once; a gridded one's stored ``times`` are its flow's
    snapshots, and a single snapshot holds at every time (``GriddedField.is_static``)."""
    stored = record.spec.get("time_varying")
    if stored is not None:
        return bool(stored)
    if isinstance(get_source(record.source), SpecSource):
        return not load_flow(record.spec, None).is_static
    return len(record.spec.get("times", [])) > 1


def field_public(record: FieldRecord) -> dict[str, Any]:
    """The stored field as users meet it: metres for the core, and lon/lat (bbox, time, starts) on geographic fields."""
    starts = record.spec.get("starts")
    geographic = record.geo is not None
    starts_lonlat = None
    if geographic and starts:
        frame = GeoFrame(float(record.geo["lon0"]), float(record.geo["lat0"]))  # type: ignore[index]
        starts_lonlat = np.round(frame.to_lonlat(np.asarray(starts, dtype=np.float64)), 6).tolist()
    return {
        "id": record.id,
        "name": record.name,
        "source": record.source,
        "bounds": record.bounds,
        "grid_shape": record.grid_shape,
        "v_fm": record.v_fm,
        "geo": record.geo,
        "times": record.spec.get("times", []),
        "time_varying": time_varying(record),
        "bbox": record.spec.get("bbox") if geographic else None,
        "time": record.spec.get("time") if geographic else None,
        "starts": starts,
        "starts_lonlat": starts_lonlat,
        "created_at": record.created_at,
    }


def grid_time(flow: FlowField, raw: str | None) -> float | None:
    """``/grid``'s ``time`` query as field seconds, read as a departure is (``parse_departure``): ISO-8601
    on geographic fields, seconds on metric ones (the query string is a number there)."""
    if raw is None:
        return None
    if geo_frame(flow) is not None:
        return parse_departure(raw, flow, "time", in_data=False)  # held at the nearest snapshot outside the data
    try:
        seconds = float(raw)
    except ValueError:
        raise InvalidInput("time", f"must be a number of seconds on a metric field, got {raw!r}") from None
    return parse_departure(seconds, flow, "time", in_data=False)  # refuses nan and inf


def sample_grid(session: Session, record: FieldRecord, nx: int | None, ny: int | None, time: str | None = None) -> dict[str, Any]:
    """u, v and land on an ``ny x nx`` lattice over the bounds (default: the field's grid shape, capped) at
    ``time`` (default: the field's first time), linear in time between snapshots like the kernels."""
    flow = flow_of(session, record)
    t = grid_time(flow, time)
    default_ny, default_nx = (min(n, MAX_GRID_SAMPLES) for n in record.grid_shape)
    nx, ny = nx or default_nx, ny or default_ny
    b = flow.bounds
    xs = np.linspace(b.x_min, b.x_max, nx)
    ys = np.linspace(b.y_min, b.y_max, ny)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    uv = flow.velocity(points) if t is None else flow.velocity(points, t)
    land = flow.is_land(points) if isinstance(flow, GriddedField) else np.zeros(points.shape[0], dtype=bool)
    land |= ~np.isfinite(uv).all(axis=1)

    def component(c: int) -> list[list[float | None]]:
        values = np.round(uv[:, c], 6).reshape(ny, nx)
        mask = land.reshape(ny, nx)
        return [[None if m else float(v) for v, m in zip(row, mrow, strict=True)] for row, mrow in zip(values, mask, strict=True)]

    frame = geo_frame(flow)
    return {
        "bounds": record.bounds,
        "x": xs.tolist(),
        "y": ys.tolist(),
        # the frame is aligned (Mercator): longitude follows x alone and latitude y alone, so two axes describe the lattice
        "lon": None if frame is None else np.round(frame.to_lonlat(np.column_stack([xs, np.zeros(nx)]))[:, 0], 6).tolist(),
        "lat": None if frame is None else np.round(frame.to_lonlat(np.column_stack([np.zeros(ny), ys]))[:, 1], 6).tolist(),
        "u": component(0),
        "v": component(1),
        "land": land.reshape(ny, nx).tolist(),
        "v_fm": record.v_fm,
    }
