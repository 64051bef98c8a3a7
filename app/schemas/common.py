"""Shared field types: finite numbers only (NaN and infinity are rejected, naming the field)."""

from __future__ import annotations

from typing import Annotated, Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Point = tuple[FiniteFloat, FiniteFloat]
"""An [x, y] pair in meters (local frame, x east, y north)."""
LonLat = tuple[FiniteFloat, FiniteFloat]
"""A [lon, lat] pair in degrees (WGS 84, longitude first as in GeoJSON); geographic fields only."""
Obstacles = list[list[Point]] | dict[str, Any]
"""Polygons as lists of [x, y] vertices (m), or a GeoJSON Polygon / MultiPolygon / Feature / FeatureCollection."""


class Strict(BaseModel):
    """Request bodies reject unknown keys so a typo is answered, not ignored."""

    model_config = ConfigDict(extra="forbid")


class VesselIn(Strict):
    speed: PositiveFloat | None = Field(default=None, description="Ground speed m/s (default 1).")
    step_length: PositiveFloat | None = Field(default=None, description="Meters per step (default 3 % of the shorter side).")


MAX_OFFSET = 2**31 - 1
"""Largest listing offset: the databases' OFFSET is a 64-bit integer, and an overflow must be a 422, not a 500."""

T = TypeVar("T")


class ListOf(BaseModel, Generic[T]):
    """A page of a listing: ``count`` is the total matching, not the page length."""

    items: list[T]
    count: int
