"""A request's navigation problem (field, goal, obstacles, vessel) resolved and validated into a World."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.domain.errors import InvalidInput
from app.domain.fields.base import FlowField, max_flow_speed
from app.domain.fields.gridded import GriddedField
from app.domain.fields.projection import GeoFrame
from app.domain.geo import in_lonlat, lonlat_to_xy, parse_obstacles
from app.domain.navigation.defaults import ProblemDefaults, problem_defaults
from app.domain.navigation.world import World
from app.services.cache import BuildOnceLRU
from app.services.fields import check_flow_speed, flow_of, get_field, prefixed, prepare_field, store_field
from app.services.sources import PreparedField, geo_frame
from app.services.worlds import WorldSpec
from app.storage.models import FieldRecord
from app.storage.unit_of_work import compute

WORLD_CACHE_BYTES = 256 * 1024 * 1024
"""Memory for cached worlds: a fine step's obstacle raster alone is a few MB."""


def world_bytes(world: World) -> int:
    """Estimated memory of a world: its obstacle raster and, on a gridded field, the kernels' copy of the data."""
    data = world.flow.u.nbytes + world.flow.v.nbytes if isinstance(world.flow, GriddedField) else 0
    return 1000 + world.obstacles.blocked.nbytes + data


# Worlds are immutable; building one rasterises the obstacles, so share them by (field, spec).
_worlds: BuildOnceLRU[World] = BuildOnceLRU(128, world_bytes, WORLD_CACHE_BYTES)


@dataclass(frozen=True)
class FieldChoice:
    """A request's field: a stored record, or an inline field validated and built but not stored yet."""

    flow: FlowField
    record: FieldRecord | None = None
    inline: tuple[PreparedField, dict[str, Any]] | None = None
    """The prepared inline field and its request, stored by ``store`` with the work that uses it."""

    def store(self, session: Session) -> FieldRecord:
        """The stored record; an inline field is found by its spec or inserted now, in the caller's
        transaction (a job and its inline field are committed together, or neither is)."""
        if self.record is not None:
            return self.record
        assert self.inline is not None
        return store_field(session, *self.inline)[0]


@dataclass(frozen=True)
class Problem:
    field: FieldChoice
    spec: WorldSpec
    world: World

    @property
    def flow(self) -> FlowField:
        return self.field.flow

    @property
    def defaults(self) -> ProblemDefaults:
        """Episodes and tabular grid where the request gives none (they follow the step and the box).

        ``spec.step_length`` is already resolved: when it is the field's own default step, the
        field's defaults apply as a whole (on a box whose data is no finer than the paper's step,
        the paper's values), not the rule for a step the user chose."""
        auto = problem_defaults(self.flow)
        return auto if self.spec.step_length == auto.step_length else problem_defaults(self.flow, self.spec.step_length)


def world_for(field_id: str, flow: FlowField, spec: WorldSpec) -> World:
    """The (cached) domain world of ``spec`` on a stored field."""
    return _worlds.get((field_id, spec), lambda: spec.build(flow))


def resolve_field(session: Session, field_id: str | None, inline: dict[str, Any] | None) -> FieldChoice:
    """A stored field by id (its flow loaded), or an inline spec validated and built; nothing is written."""
    if (field_id is None) == (inline is None):
        raise InvalidInput("field_id", "give exactly one of field_id or field")
    if inline is not None:
        prepared = prepare_field(inline, "field")
        try:
            check_flow_speed(prepared.source, max_flow_speed(prepared.flow))
        except InvalidInput as exc:
            raise prefixed(exc, "field") from None
        return FieldChoice(prepared.flow, inline=(prepared, inline))
    assert field_id is not None
    record = get_field(session, field_id)
    return FieldChoice(flow_of(session, record), record=record)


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


def resolve_problem(session: Session, field: FieldChoice, body: Any) -> Problem:
    """Validate goal (m or lon/lat), obstacles, vessel, goal radius and episode cap of ``body`` against
    the field. Rasterising the world is slow: no transaction is held across it (SQLite's write lock)."""
    compute(session)
    flow = field.flow
    geo = geo_frame(flow)
    polygons = parse_obstacles(body.obstacles, geo, flow.bounds)
    vessel = body.vessel.model_dump() if body.vessel is not None else None
    goal, _ = metric_points(geo, body.goal, body.goal_lonlat, "goal", many=False)
    try:
        spec = WorldSpec.create(flow, goal, polygons, vessel, body.goal_radius, body.max_steps)
        world = spec.build(flow) if field.record is None else world_for(field.record.id, flow, spec)
        return Problem(field, spec, world)
    except InvalidInput as exc:
        raise (in_lonlat(exc, geo, goal) if exc.field.startswith("goal") else exc) from None


def check_starts(world: World, starts: Any, limit: int, where: str = "starts", geo: GeoFrame | None = None) -> None:
    """Every start inside the workspace and free; at most ``limit`` of them. On a geographic field the
    error quotes the start in lon/lat."""
    if len(starts) > limit:
        raise InvalidInput(where, f"at most {limit} starts per request, got {len(starts)}")
    points = np.asarray(starts, dtype=np.float64)
    try:
        world.check_all_free(where, points)
    except InvalidInput as exc:
        index = re.search(r"\[(\d+)\]$", exc.field)
        raise in_lonlat(exc, geo, points.reshape(-1, 2)[int(index.group(1))] if index else points[0]) from None
