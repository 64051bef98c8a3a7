"""Fields: the shared scenario format in, the stored field out."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.schemas.common import FiniteFloat, Integer, LonLat, Obstacles, Point, PositiveFloat, Strict, VesselIn


class BoundsIn(Strict):
    x_min: FiniteFloat
    x_max: FiniteFloat
    y_min: FiniteFloat
    y_max: FiniteFloat


MAX_DRIFT_SPEED = 100.0
"""m/s: far beyond any ocean eddy (centimetres to a metre per second); a typo, not a field, above it."""


class VortexIn(Strict):
    x: FiniteFloat
    y: FiniteFloat
    delta: PositiveFloat
    gamma: FiniteFloat
    drift: tuple[FiniteFloat, FiniteFloat] | None = Field(
        default=None, description=f"[u, v] m/s: the centre moves to (x + u t, y + v t) at time t s (a time-varying field); at most {MAX_DRIFT_SPEED:g} m/s"
    )

    @field_validator("drift")
    @classmethod
    def _bounded(cls, drift: tuple[float, float] | None) -> tuple[float, float] | None:
        if drift is not None and math.hypot(*drift) > MAX_DRIFT_SPEED:
            raise ValueError(f"drift speed {math.hypot(*drift):g} m/s is over the limit of {MAX_DRIFT_SPEED:g} m/s")
        return drift


class FieldCreate(BaseModel):
    """A field spec; ``source`` picks the loader. ``lamb`` needs bounds and vortices; other
    sources read their own keys (hence extra keys are allowed here)."""

    model_config = ConfigDict(extra="allow")

    source: str = Field(
        default="lamb",
        description="lamb (analytic vortices: bounds, vortices) or cmems (a Copernicus Marine snapshot: bbox, time, depth, "
        "dataset_id, dataset_version); netcdf fields are a multipart upload to the same path",
    )
    name: str | None = Field(default=None, max_length=200)
    bounds: BoundsIn | None = None
    vortices: list[VortexIn] | None = None
    bbox: list[FiniteFloat] | None = Field(default=None, min_length=4, max_length=4, description="cmems: [lon_min, lat_min, lon_max, lat_max]")
    time: str | None = Field(default=None, description="cmems: ISO-8601 time (UTC when no zone); the nearest step is used")
    time_start: str | None = Field(default=None, description="netcdf/cmems: a window's start (ISO-8601), with time_end")
    time_end: str | None = Field(default=None, description="netcdf/cmems: keep every time step from time_start to this")
    depth: FiniteFloat | None = Field(default=None, ge=0, description="cmems: depth in m (default: the surface level)")
    dataset_id: str | None = Field(default=None, description="cmems: default cmems_mod_glo_phy_anfc_0.083deg_PT1H-m")
    dataset_version: str | None = Field(default=None, description="cmems: pin a dataset version (default: the latest)")
    starts: list[Point] | None = Field(default=None, description="Default evaluation starts (scenario format).")


class GeoOut(BaseModel):
    lon0: float
    lat0: float


class BoundsOut(BaseModel):
    x_min: float
    x_max: float
    y_min: float
    y_max: float


class FieldPublic(BaseModel):
    id: str
    name: str
    source: str
    bounds: BoundsOut = Field(description="The workspace in the field's local metric frame (m, x east, y north).")
    grid_shape: list[int]
    v_fm: float = Field(description="Largest flow speed over the workspace, m/s.")
    geo: GeoOut | None = Field(description="The projection's origin on geographic fields (null on analytic ones).")
    times: list[str | float] = Field(default_factory=list, description="The field's snapshot times: ISO on geographic fields, s on metric ones")
    time_varying: bool = Field(
        description="Whether the flow changes with time: a gridded field with several snapshots, or analytic vortices that drift "
        "(listed with the one time t = 0, yet moving); false for a single snapshot or still vortices, which hold at every time."
    )
    bbox: list[float] | None = Field(default=None, description="Geographic fields: [lon_min, lat_min, lon_max, lat_max] degrees.")
    time: str | None = Field(default=None, description="Geographic fields: the snapshot's time (ISO-8601 UTC), when known.")
    starts: list[Point] | None = Field(default=None, description="The field's default starts, [[x, y], ...] m.")
    starts_lonlat: list[LonLat] | None = Field(default=None, description="Geographic fields: the default starts in [lon, lat] degrees.")
    created_at: datetime


class GridOut(BaseModel):
    """u/v (ny, nx) m/s sampled at ``x`` (nx,) and ``y`` (ny,) m, and on geographic fields at ``lon`` and ``lat``;
    land cells carry null u/v."""

    bounds: BoundsOut
    x: list[float]
    y: list[float]
    lon: list[float] | None = Field(default=None, description="Geographic fields: the longitude (degrees) of each x (nx,).")
    lat: list[float] | None = Field(default=None, description="Geographic fields: the latitude (degrees) of each y (ny,).")
    u: list[list[float | None]]
    v: list[list[float | None]]
    land: list[list[bool]]
    v_fm: float


class RouteProblem(Strict):
    """The navigation problem a planner request states: goal, obstacles, vessel, starts (``/plan``, ``/departures``)."""

    goal: Point | None = Field(default=None, description="[x, y] m; or goal_lonlat on a geographic field.")
    goal_lonlat: LonLat | None = Field(default=None, description="[lon, lat] degrees, instead of goal (geographic fields).")
    obstacles: Obstacles = Field(default_factory=list)
    vessel: VesselIn | None = None
    starts: list[Point] | None = Field(default=None, min_length=1, description="[[x, y], ...] m; or starts_lonlat.")
    starts_lonlat: list[LonLat] | None = Field(default=None, min_length=1, description="[[lon, lat], ...] degrees, instead of starts.")
    goal_radius: PositiveFloat | None = None
    max_steps: Integer | None = Field(default=None, ge=1, le=100_000, description="Default: 200, or from the data's resolution on gridded fields.")


class PlanRequest(RouteProblem):
    departure: str | FiniteFloat | None = Field(
        default=None, description="ISO-8601 time on a geographic field, seconds on a metric one; default: the field's first time."
    )
    strategy: Literal["static", "replan", "timed", "all"] = Field(
        default="timed",
        description="timed: the time-dependent planner; static: plan on the departure's snapshot; replan: daily; "
        "all: the routes of all three (static, replan, timed per start, each with its strategy) on one timed search",
    )
    arrive_by: str | FiniteFloat | None = Field(
        default=None,
        description="Arrive no later than this (ISO-8601 on geographic fields, s on metric ones): the least-effort route that meets it "
        "(strategy timed); one that cannot be met answers reached false with the earliest feasible arrival.",
    )
