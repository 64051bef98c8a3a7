"""Fields: the shared scenario format in, the stored field out."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import FiniteFloat, LonLat, Obstacles, Point, PositiveFloat, Strict, VesselIn


class BoundsIn(Strict):
    x_min: FiniteFloat
    x_max: FiniteFloat
    y_min: FiniteFloat
    y_max: FiniteFloat


class VortexIn(Strict):
    x: FiniteFloat
    y: FiniteFloat
    delta: PositiveFloat
    gamma: FiniteFloat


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
    bounds: BoundsOut
    grid_shape: list[int]
    v_fm: float
    geo: GeoOut | None
    created_at: datetime


class GridOut(BaseModel):
    """u/v (ny, nx) m/s sampled at ``x`` (nx,) and ``y`` (ny,) m; land cells carry null u/v."""

    bounds: BoundsOut
    x: list[float]
    y: list[float]
    u: list[list[float | None]]
    v: list[list[float | None]]
    land: list[list[bool]]
    v_fm: float


class PlanRequest(Strict):
    goal: Point | None = Field(default=None, description="[x, y] m; or goal_lonlat on a geographic field.")
    goal_lonlat: LonLat | None = Field(default=None, description="[lon, lat] degrees, instead of goal (geographic fields).")
    obstacles: Obstacles = Field(default_factory=list)
    vessel: VesselIn | None = None
    starts: list[Point] | None = Field(default=None, min_length=1, description="[[x, y], ...] m; or starts_lonlat.")
    starts_lonlat: list[LonLat] | None = Field(default=None, min_length=1, description="[[lon, lat], ...] degrees, instead of starts.")
    goal_radius: PositiveFloat | None = None
    max_steps: int = Field(default=200, ge=1, le=100_000)
