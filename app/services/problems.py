"""A request's navigation problem (field, goal, obstacles, vessel) resolved and validated into a World."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.domain.errors import InvalidInput
from app.domain.fields.base import FlowField
from app.domain.fields.projection import GeoFrame
from app.domain.geo import lonlat_to_xy
from app.domain.navigation.world import World
from app.services.cache import BuildOnceLRU
from app.services.fields import create_field, flow_of, get_field
from app.services.geometry import parse_obstacles
from app.services.sources import geo_frame
from app.services.worlds import WorldSpec
from app.storage.models import FieldRecord

# Worlds are immutable; building one rasterises the obstacles, so share them by (field, spec).
_worlds: BuildOnceLRU[World] = BuildOnceLRU(128)


@dataclass(frozen=True)
class Problem:
    field: FieldRecord
    flow: FlowField
    spec: WorldSpec
    world: World


def world_for(field_id: str, flow: FlowField, spec: WorldSpec) -> World:
    """The (cached) domain world of ``spec`` on a stored field."""
    return _worlds.get((field_id, spec), lambda: spec.build(flow))


def resolve_field(session: Session, field_id: str | None, inline: dict[str, Any] | None) -> FieldRecord:
    """A stored field by id, or an inline spec stored (idempotently) on the fly."""
    if (field_id is None) == (inline is None):
        raise InvalidInput("field_id", "give exactly one of field_id or field")
    if inline is not None:
        return create_field(session, inline, "field")[0]
    assert field_id is not None
    return get_field(session, field_id)


def metric_points(geo: GeoFrame | None, xy: Any, lonlat: Any, name: str, many: bool) -> tuple[Any, str]:
    """``xy`` (m) or ``lonlat`` (degrees, geographic fields only) as metres, and the key they came from.

    Exactly one must be given: ``name`` (m) or ``name_lonlat``; errors name the key used.
    """
    geo_name = f"{name}_lonlat"
    if (xy is None) == (lonlat is None):
        what = "[[x, y], ...]" if many else "[x, y]"
        raise InvalidInput(name, f"give exactly one of {name} ({what} m) or {geo_name} (degrees)")
    if xy is not None:
        return xy, name
    if geo is None:
        raise InvalidInput(geo_name, f"the field is not geographic (no lon/lat); give {name} in metres")
    points = lonlat_to_xy(geo, [list(p) for p in lonlat] if many else list(lonlat), geo_name, many=many)
    return ([tuple(p) for p in points.tolist()] if many else tuple(points[0].tolist())), geo_name


def resolve_problem(session: Session, record: FieldRecord, body: Any) -> Problem:
    """Validate goal (m or lon/lat), obstacles, vessel, goal radius and episode cap of ``body`` against ``record``'s field."""
    flow = flow_of(session, record)
    geo = geo_frame(flow)
    polygons = parse_obstacles(body.obstacles, geo)
    vessel = body.vessel.model_dump() if body.vessel is not None else None
    goal, _ = metric_points(geo, body.goal, body.goal_lonlat, "goal", many=False)
    spec = WorldSpec.create(flow, goal, polygons, vessel, body.goal_radius, body.max_steps)
    return Problem(record, flow, spec, world_for(record.id, flow, spec))


def check_starts(world: World, starts: Any, limit: int, where: str = "starts") -> None:
    """Every start inside the workspace and free; at most ``limit`` of them."""
    if len(starts) > limit:
        raise InvalidInput(where, f"at most {limit} starts per request, got {len(starts)}")
    world.check_all_free(where, np.asarray(starts, dtype=np.float64))
