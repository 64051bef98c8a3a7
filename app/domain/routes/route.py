"""One route, as every answer shows it: totals, points and lon/lat, per-step effort, the clock at each
point, why it stopped, the lattice and strategy it was planned with.

``build_route`` is the one place these are put together from a ``PathResult`` (the rollout's or the
planner's, with the ``Legs`` its maker computed: nothing integrates them again), with the world the route was made in; ``Route.public`` is the one JSON object of a
route (``PathPublic``): the API's ``/plan``, ``/paths`` and ``/evaluations``, and the CLI's
``--format json``, print it, and GeoJSON, GPX and RTZ read the same value. A key every route answer
gains goes into ``public`` (or, for a total, ``PathResult.to_dict``, which ``public`` starts from).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from app.domain.data_span import data_span_public
from app.domain.fields.base import FloatArray, FlowField
from app.domain.fields.projection import GeoFrame
from app.domain.geo import xy_to_lonlat
from app.domain.navigation.paths import PathResult
from app.domain.navigation.world import World
from app.domain.routes.thin import Thinned, thin_route

EFFORT_UNIT = "m^2/s"
UNITS: dict[str, str] = {
    "effort": f"{EFFORT_UNIT}: kappa * integral of ||v_still||^beta dt with kappa = 1, beta = 2 "
    "(the time integral of the squared through-water speed)",
    "step_effort": EFFORT_UNIT,
    "effort_ratio": "1 (effort / the planner's effort from the same start)",
    "time": "s",
    "departure": "ISO-8601 (geographic fields) or s (metric fields)",
    "arrival": "ISO-8601 (geographic fields) or s (metric fields)",
    "beyond_data_s": "s",
    "max_through_water_speed": "m/s",
    "leg_speed": "m/s",
    "arrive_by": "ISO-8601 (geographic fields) or s (metric fields)",
    "data_start": "ISO-8601 (geographic fields) or s (metric fields)",
    "data_end": "ISO-8601 (geographic fields) or s (metric fields)",
    "duration": "ISO-8601 duration",
    "distance": "m",
    "distance_km": "km",
    "distance_to_goal": "m",
    "distance_to_goal_km": "km",
    "points": "m (local frame, x east, y north)",
    "point_time": "s after departure",
    "lonlat": "degrees (lon, lat; WGS 84)",
}
"""What every number of a route answer is measured in; every route answer (API and CLI) carries it as ``units``."""


def iso_duration(seconds: float) -> str:
    """ISO-8601 duration of a route: ``PT2M30S``, ``P3DT4H``."""
    rest = max(float(seconds), 0.0)
    days, rest = divmod(rest, 86400.0)
    hours, rest = divmod(rest, 3600.0)
    minutes, rest = divmod(rest, 60.0)
    clock = (f"{int(hours)}H" if hours else "") + (f"{int(minutes)}M" if minutes else "")
    clock += f"{rest:.6g}S" if rest or not (days or clock) else ""
    return "P" + (f"{int(days)}D" if days else "") + ("T" + clock if clock else "")


def frame_of(flow: FlowField) -> GeoFrame | None:
    """The lon/lat frame of a geographic field (its snapshots too), None for a metric one."""
    geo = getattr(flow, "geo", None)
    return geo if isinstance(geo, GeoFrame) else None


def _distance_text(metres: float, geographic: bool) -> str:
    return f"{metres / 1000:.4g} km" if geographic or metres >= 10_000 else f"{metres:.4g} m"


@dataclass(frozen=True)
class Route:
    """A finished route: ``path`` (totals, points in m, and the legs its maker computed) and what ``build_route``
    derived from it once."""

    path: PathResult
    distance_to_goal: float
    """Ground m from the last point to the goal."""
    reason: str | None
    """Why the route did not arrive; None when it did."""
    lonlat: FloatArray | None
    """(k, 2) degrees on a geographic field, None on a metric one."""
    start_lonlat: FloatArray | None
    strategy: str | None = None
    """The planner that made the route (timed, static, replan); None for a policy's route."""
    field_keys: dict[str, Any] = field(default_factory=dict)
    """Answer keys about the field the route ran on (its data span)."""
    world: World | None = field(default=None, repr=False, compare=False)
    """The world the route was made in (what thinning its waypoints integrates on); None: no thinning."""

    @property
    def points(self) -> FloatArray:
        return np.asarray(self.path.points, dtype=np.float64).reshape(-1, 2)

    @property
    def step_effort(self) -> FloatArray:
        """m^2/s, one per leg (k - 1,): the maker's ``legs.effort``; they sum to ``path.effort``."""
        assert self.path.legs is not None  # build_route refuses a path without them
        return self.path.legs.effort

    @property
    def point_time(self) -> FloatArray:
        """s after departure at each point (k,): the maker's ``legs.time``, the clock ``step_effort`` ran on."""
        assert self.path.legs is not None
        return self.path.legs.time

    @property
    def geographic(self) -> bool:
        return self.lonlat is not None

    @property
    def lattice(self) -> dict[str, Any] | None:
        value = self.path.extra.get("lattice")
        return value if isinstance(value, dict) else None

    @property
    def times(self) -> FloatArray:
        """Field time (s; UNIX s on geographic fields) at each point."""
        return self.path.departure + self.point_time

    @cached_property
    def thinned(self) -> Thinned:
        """Waypoints where the route turns (``routes.thin``), made on first use and kept with the route."""
        if self.world is None:
            every = np.arange(len(self.points), dtype=np.int64)
            return Thinned(every, self.path.effort, self.path.effort, 0.0, 0.0)
        return thin_route(self.points, self.point_time, self.path.effort, self.path.departure, self.world)

    @cached_property
    def public(self) -> dict[str, Any]:
        """The route's JSON object (``PathPublic``), built on first use and kept (cached routes answer again for free)."""
        out = self.path.to_dict()
        out["step_effort"] = np.round(self.step_effort, 6).tolist()
        out["point_time"] = np.round(self.point_time, 3).tolist()
        out["duration"] = iso_duration(self.path.time)
        out["distance_to_goal"] = round(self.distance_to_goal, 6)
        out.update(self.field_keys)
        out["reason"] = self.reason
        if self.strategy is not None:
            out["strategy"] = self.strategy
        if self.lonlat is not None:
            out["distance_km"] = round(self.path.distance / 1000.0, 6)
            out["distance_to_goal_km"] = round(self.distance_to_goal / 1000.0, 6)
            if len(self.lonlat):
                out["lonlat"] = np.round(self.lonlat, 6).tolist()
            assert self.start_lonlat is not None
            out["start_lonlat"] = np.round(self.start_lonlat, 6).tolist()
        return out


def build_route(path: PathResult, world: World, planned: bool = False, strategy: str | None = None) -> Route:
    """The route value of ``path`` made in ``world``: per-step effort and clock, lon/lat, distance to the goal
    and, for a route that did not arrive, why (the planner's own reason when it gave one)."""
    points = np.asarray(path.points, dtype=np.float64).reshape(-1, 2)
    end = points[-1] if len(points) else np.asarray(path.start, dtype=np.float64)
    to_goal = float(world.ground_lengths(np.vstack([end, np.asarray(world.goal, dtype=np.float64)]))[0])
    frame = frame_of(world.flow)
    reason = None
    if not path.reached:
        given = path.extra.get("reason")
        where = f"{_distance_text(to_goal, frame is not None)} from the goal"
        default = f"the planner found no free route; it stops {where}" if planned else f"max_steps ({world.max_steps}) reached at {where}"
        reason = given if isinstance(given, str) and given else default
    lonlat = start_lonlat = None
    if frame is not None:
        lonlat = xy_to_lonlat(frame, points) if len(points) else np.zeros((0, 2))
        start_lonlat = xy_to_lonlat(frame, np.asarray([path.start], dtype=np.float64))[0]
    legs = path.legs
    if legs is None or len(legs.time) != len(points):
        raise ValueError("a route's maker hands over its legs (the effort and clock of every step it made)")
    if path.max_through_water_speed is None:  # a route of no steps (a start at the goal) needs nothing
        path.max_through_water_speed = legs.max_need
    return Route(
        path=path,
        distance_to_goal=to_goal,
        reason=reason,
        lonlat=lonlat,
        start_lonlat=start_lonlat,
        strategy=strategy,
        field_keys=data_span_public(world.flow),
        world=world,
    )


def build_routes(paths: list[PathResult], world: World, planned: bool = False, strategy: str | None = None) -> list[Route]:
    return [build_route(p, world, planned, strategy) for p in paths]
