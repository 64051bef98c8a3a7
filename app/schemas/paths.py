"""Route queries and the route answer: a trained policy's paths, the planner's, zero-shot evaluations.

Units (also in every answer's ``units``): effort is SPEC 1's ``kappa * integral ||v_still||^beta dt``
with kappa = 1 and beta = 2, i.e. the time integral of the squared through-water speed, in m^2/s;
times in seconds (and ``duration`` as ISO-8601); distances in metres (and km on geographic fields).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from app.domain.routes.route import UNITS as UNITS  # what every route number is measured in (the route value's)
from app.schemas.common import FiniteFloat, Integer, LonLat, Point, Strict

DEPARTURE_DOC = "ISO-8601 time on a geographic field, seconds on a metric one; default: the field's first time."
STRATEGY_DOC = (
    "The planner whose route from the same start effort_ratio is measured against: timed (the time-dependent optimum, "
    "default), static (planned on the departure's snapshot) or replan (re-planned daily on the snapshot then)."
)


ARRIVE_BY_DOC = (
    "The reference route arrives no later than this (ISO-8601 on geographic fields, s on metric ones): the least-effort "
    "route that meets it (strategy timed); a deadline that cannot be met answers reached false with the earliest feasible arrival."
)


class PathsRequest(Strict):
    starts: list[Point] | None = Field(default=None, min_length=1, description="[[x, y], ...] m; or starts_lonlat.")
    starts_lonlat: list[LonLat] | None = Field(default=None, min_length=1, description="[[lon, lat], ...] degrees, instead of starts.")
    departure: str | FiniteFloat | None = Field(default=None, description=DEPARTURE_DOC)
    strategy: Literal["static", "replan", "timed"] = Field(default="timed", description=STRATEGY_DOC)
    arrive_by: str | FiniteFloat | None = Field(default=None, description=ARRIVE_BY_DOC)


class EvaluationRequest(Strict):
    move_vortex: Integer = Field(ge=1, description="Vortex number (1-based) to move away from the others.")
    percent: FiniteFloat = Field(description="Shift as a percentage of its distance to the others' centroid.")
    starts: list[Point] | None = Field(default=None, min_length=1, description="Default: the field's scenario starts.")
    starts_lonlat: list[LonLat] | None = Field(default=None, min_length=1, description="[[lon, lat], ...] degrees, instead of starts.")


class LatticeOut(BaseModel):
    """The planner's search lattice (SPEC 2: at least 32 headings, cell at most a quarter step)."""

    cell_m: float = Field(description="m on the ground between lattice nodes where they lie farthest apart.")
    cell_per_step: float = Field(description="cell_m / vessel.step_length (SPEC 2: at most 0.25).")
    nodes: int
    headings: int
    coarsened: bool = Field(description="True when the box needed more nodes than the planner holds, so the cell is over a quarter step.")


class PathPublic(BaseModel):
    """One route from one start. The route service builds these as plain dicts and the API encodes them
    without re-validation (a thousand points per route); a unit test holds the dicts to this model."""

    start: Point = Field(description="[x, y] m.")
    start_lonlat: LonLat | None = Field(default=None, description="Geographic fields: [lon, lat] degrees.")
    reached: bool = Field(description="Whether the vessel came within the goal radius.")
    reason: str | None = Field(description='Why a route did not arrive (e.g. "max_steps (200) reached at 340 km from the goal"); null when it did.')
    steps: int
    effort: float = Field(description="m^2/s: the time integral of the squared through-water speed (kappa = 1, beta = 2).")
    step_effort: list[float] = Field(description="m^2/s, one per step; they sum to effort.")
    effort_ratio: float | None = Field(description="effort / the planner's effort from the same start; null if the route did not arrive.")
    time: float = Field(description="s.")
    departure: str | float = Field(description="When the route leaves: ISO-8601 on geographic fields, s on metric ones.")
    arrival: str | float = Field(description="When it ends (departure + time): ISO-8601 on geographic fields, s on metric ones.")
    beyond_data_s: float = Field(description="s of the voyage past the field's last snapshot (the flow is held at the last one there).")
    data_start: str | float | None = Field(default=None, description="Gridded fields with several times: the data's first time (ISO-8601; s on metric ones).")
    data_end: str | float | None = Field(default=None, description="Gridded fields with several times: the data's last time; departures outside data_start..data_end are refused.")
    duration: str = Field(description="time as an ISO-8601 duration, e.g. PT2M30S.")
    distance: float = Field(description="m sailed (blocked steps excluded).")
    distance_km: float | None = Field(default=None, description="Geographic fields: distance in km.")
    distance_to_goal: float = Field(description="m from the route's last point to the goal.")
    distance_to_goal_km: float | None = Field(default=None, description="Geographic fields: distance_to_goal in km.")
    points: list[Point] = Field(description="[[x, y], ...] m, the start first.")
    point_time: list[float] = Field(
        description="s after departure at each point, on the clock the effort integral ran on: a learned step takes its dt (step length over its speed), moved or blocked; a planned leg its ground length over the speed."
    )
    lonlat: list[LonLat] | None = Field(default=None, description="Geographic fields: points in [lon, lat] degrees.")
    max_through_water_speed: float | None = Field(
        default=None, description="m/s: the largest ||v_ground - v_flow|| any step of the route needs (a vessel's max_through_water bounds it)."
    )
    leg_speed: list[float] | None = Field(default=None, description="m/s ground speed of each leg, for a vessel that chooses among speeds.")
    arrive_by: str | float | None = Field(default=None, description="The deadline the route was planned for, as asked.")
    strategy: Literal["static", "replan", "timed"] | None = Field(
        default=None, description="/plan: the planner that made this route (with strategy all, the answer holds each one's)."
    )
    lattice: LatticeOut | None = Field(
        default=None, description="A planner's route (static or time-dependent: one lattice rule for both): the lattice it searched."
    )


class PathsOut(BaseModel):
    units: dict[str, str] = Field(default_factory=lambda: dict(UNITS), description="The unit of each number in a route.")
    strategy: Literal["static", "replan", "timed", "all"] | None = Field(
        default=None, description="Job paths: the reference of effort_ratio; /plan: the planner that made the routes (see the request; all: each route's own)."
    )
    paths: list[PathPublic]
    provenance: dict[str, Any] | None = Field(
        default=None,
        description="What the answer stands on: field_id, the field's source (file name and sha256, CMEMS dataset id and version, "
        "or the analytic parameters), data_span, request_sha256 (of the method, path and JSON body) and flowroute_version.",
    )


class EvaluationOut(PathsOut):
    field: dict[str, Any]
