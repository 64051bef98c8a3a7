"""Shared field types: JSON numbers only ("100" and true are refused, not coerced), finite (NaN and infinity are rejected), coordinates bounded; errors name the field."""

from __future__ import annotations

from typing import Annotated, Any, Generic, TypeVar

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field


def _a_number(value: Any) -> Any:
    """JSON numbers only: ``"100"`` and ``true`` are refused, not coerced (an int is still a float, 100.0 still an int)."""
    if isinstance(value, str | bool):
        raise ValueError(f"must be a JSON number, not {'a boolean' if isinstance(value, bool) else 'a string'}")
    return value


Number = BeforeValidator(_a_number)
FiniteFloat = Annotated[float, Number, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Number, Field(gt=0, allow_inf_nan=False)]
Integer = Annotated[int, Number]
MAX_COORDINATE = 1e9
"""m: a million kilometres, beyond any ocean; past it a polygon's cross products lose every digit (1e300 overflowed)."""
Coordinate = Annotated[float, Number, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)]
Point = tuple[Coordinate, Coordinate]
"""An [x, y] pair in meters (local frame, x east, y north)."""
LonLat = tuple[
    Annotated[float, Number, Field(ge=-360, le=360, allow_inf_nan=False)], Annotated[float, Number, Field(ge=-90, le=90, allow_inf_nan=False)]
]
"""A [lon, lat] pair in degrees (WGS 84, longitude first as in GeoJSON; -180..180 or 0..360); geographic fields only."""
Obstacles = list[list[list[Any]]] | dict[str, Any]
"""Polygons as lists of [x, y] vertices (m), or a GeoJSON Polygon / MultiPolygon / Feature / FeatureCollection.
Their numbers are checked by the one obstacle adapter (``app.domain.geo.parse_obstacles``), whose errors name the vertex."""


class Strict(BaseModel):
    """Request bodies reject unknown keys so a typo is answered, not ignored."""

    model_config = ConfigDict(extra="forbid")


MAX_VESSEL_SPEED = 1000.0
"""m/s: far beyond any vessel, and low enough that effort (speed squared over a route) stays finite in JSON."""
MIN_VESSEL_SPEED = 0.001
"""m/s: a route's time is distance / speed, so a denormal speed made it infinite (or the route empty)."""


class VesselIn(Strict):
    speed: Annotated[float, Number] | None = Field(
        default=None, ge=MIN_VESSEL_SPEED, le=MAX_VESSEL_SPEED, allow_inf_nan=False, description="Ground speed m/s (default 1, 0.001 to 1000)."
    )
    step_length: PositiveFloat | None = Field(default=None, description="Meters per step (default 3 % of the shorter side).")
    speeds: list[Annotated[float, Number, Field(ge=MIN_VESSEL_SPEED, le=MAX_VESSEL_SPEED, allow_inf_nan=False)]] | None = Field(
        default=None,
        min_length=1,
        max_length=8,
        description="Ground speeds m/s the vessel may choose at each step (default [speed]); speed defaults to the fastest.",
    )
    max_through_water: Annotated[float, Number] | None = Field(
        default=None, gt=0, le=MAX_VESSEL_SPEED, allow_inf_nan=False,
        description="m/s: a step is feasible only if ||v_ground - v_flow|| stays within it at every effort sample.",
    )  # fmt: skip


MAX_OFFSET = 2**31 - 1
"""Largest listing offset: the databases' OFFSET is a 64-bit integer, and an overflow must be a 422, not a 500."""

T = TypeVar("T")


class ListOf(BaseModel, Generic[T]):
    """A page of a listing: ``count`` is the total matching, not the page length."""

    items: list[T]
    count: int
