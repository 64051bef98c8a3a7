"""Route queries: a trained policy's paths, zero-shot evaluations."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from app.schemas.common import FiniteFloat, LonLat, Point, Strict


class PathsRequest(Strict):
    starts: list[Point] | None = Field(default=None, min_length=1, description="[[x, y], ...] m; or starts_lonlat.")
    starts_lonlat: list[LonLat] | None = Field(default=None, min_length=1, description="[[lon, lat], ...] degrees, instead of starts.")


class EvaluationRequest(Strict):
    move_vortex: int = Field(ge=1, description="Vortex number (1-based) to move away from the others.")
    percent: FiniteFloat = Field(description="Shift as a percentage of its distance to the others' centroid.")
    starts: list[Point] | None = Field(default=None, min_length=1, description="Default: the field's scenario starts.")


class PathsOut(BaseModel):
    """Per start: start, reached, steps, effort, time s, distance m, effort_ratio, points [[x, y]] m, and on
    geographic fields lonlat [[lon, lat]] and start_lonlat."""

    paths: list[dict[str, Any]]


class EvaluationOut(PathsOut):
    field: dict[str, Any]
