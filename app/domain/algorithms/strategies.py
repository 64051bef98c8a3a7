"""Route strategies on a time-varying field, all scored through time (SPEC 1 effort at each midpoint's own time).

- ``static``: plan on the snapshot at departure and follow that route (what a single-forecast
  planner does);
- ``replan``: every ``replan_every`` s, plan again from where the vessel is on the snapshot of
  that moment and follow the new route (an operator with daily forecasts);
- ``timed``: the time-dependent planner (``TimedPlanner``), the yardstick.

On a static field the three coincide up to lattice details.
"""

from __future__ import annotations

import math

import numpy as np

from app.domain.algorithms.planner import Planner, PlannerConfig
from app.domain.algorithms.timed import TimedConfig, TimedPlanner
from app.domain.errors import Choice, InvalidInput
from app.domain.fields.base import FloatArray
from app.domain.navigation.paths import PathResult, is_geographic
from app.domain.navigation.world import World

DEFAULT_REPLAN_EVERY = 86_400.0


class Strategy(Choice):
    STATIC = "static"
    REPLAN = "replan"
    TIMED = "timed"


def cut_polyline(points: FloatArray, length: float, seg: FloatArray | None = None) -> tuple[FloatArray, bool]:
    """The first ``length`` m of ``points`` (k, 2), and whether that is the whole polyline; ``seg``:
    each leg's length in the metres ``length`` counts (ground metres on a geographic field; default: the points' own)."""
    seg = np.hypot(*np.diff(points, axis=0).T) if seg is None else seg
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if length >= cum[-1]:
        return points, True
    i = int(np.searchsorted(cum, length, side="right"))  # points[i - 1] is before the cut, points[i] after
    f = (length - cum[i - 1]) / seg[i - 1]
    cut = points[i - 1] + f * (points[i] - points[i - 1])
    return np.vstack([points[:i], cut]), False


def scored(world: World, start: FloatArray, points: FloatArray, departure: float, reached: bool) -> PathResult:
    """A route following ``points`` from ``departure`` at the vessel's speed, its effort integrated through time."""
    seg = world.ground_lengths(points) if len(points) > 1 else np.zeros(0)
    distance = float(seg.sum())
    duration = distance / world.vessel.speed
    return PathResult(
        start=(float(start[0]), float(start[1])),
        reached=reached,
        steps=len(points) - 1,
        effort=world.polyline_effort(points, departure) if len(points) > 1 else 0.0,
        time=duration,
        distance=distance,
        points=points,
        departure=departure,
        beyond_data_s=world.beyond_data(departure, duration),
        geographic=is_geographic(world),
    )


class StrategyPlanner:
    """Routes by one ``Strategy`` for given departures; the planners are built once per snapshot time."""

    def __init__(
        self,
        world: World,
        strategy: Strategy = Strategy.TIMED,
        replan_every: float = DEFAULT_REPLAN_EVERY,
        planner_config: PlannerConfig | None = None,
        timed_config: TimedConfig | None = None,
    ) -> None:
        if not (math.isfinite(replan_every) and replan_every > 0):
            raise InvalidInput("replan_every", "must be a positive number of seconds")
        self.world = world
        self.strategy = strategy
        self.replan_every = replan_every
        self.planner_config = planner_config
        self.timed_config = timed_config
        self._planners: dict[float, Planner] = {}
        self._timed: TimedPlanner | None = None

    def snapshot_planner(self, t: float) -> Planner:
        """The static planner on the field frozen at ``t`` (one for a static field)."""
        key = 0.0 if self.world.flow.is_static else float(t)
        if key not in self._planners:
            self._planners[key] = Planner(self.world.snapshot(t), self.planner_config)
        return self._planners[key]

    def route(self, start: FloatArray, departure: float | None = None) -> PathResult:
        start = np.asarray(start, dtype=np.float64)
        t0 = self.world.departure_or_default(departure)
        if self.strategy is Strategy.TIMED:
            if self._timed is None:
                self._timed = TimedPlanner(self.world, self.timed_config)
            return self._timed.route(start, t0)
        if self.strategy is Strategy.STATIC:
            plan = self.snapshot_planner(t0).route(start)
            return scored(self.world, start, plan.points, t0, plan.reached)
        return self._replan(start, t0)

    def _replan(self, start: FloatArray, t0: float) -> PathResult:
        leg = self.world.vessel.speed * self.replan_every
        points = start[None].copy()
        now = t0
        for _ in range(10_000):
            plan = self.snapshot_planner(now).route(points[-1])
            if not plan.reached:
                return scored(self.world, start, points, t0, False)
            if len(plan.points) == 1:  # within the goal disc: finish at the goal point like every planned route
                goal = np.asarray(self.world.goal, dtype=np.float64)
                return scored(self.world, start, np.vstack([points, goal]) if np.any(points[-1] != goal) else points, t0, True)
            if self.world.flow.is_static:
                return scored(self.world, start, np.vstack([points, plan.points[1:]]), t0, True)
            head, last = cut_polyline(plan.points, leg, self.world.ground_lengths(plan.points))
            points = np.vstack([points, head[1:]])
            if last:
                return scored(self.world, start, points, t0, True)
            now += self.replan_every
        return scored(self.world, start, points, t0, False)

    def routes(self, starts: FloatArray, departure: float | None = None) -> list[PathResult]:
        return [self.route(s, departure) for s in np.atleast_2d(starts)]


def reference_routes(world: World, starts: FloatArray, departure: float | None = None) -> list[PathResult]:
    """The yardstick of every ``effort_ratio``: the time-dependent planner's routes.

    On a static field its answers are the static planner's (tests), so the static planner's
    single backward search, which serves any number of starts, stands in for it there.
    """
    if world.flow.is_static:
        t0 = world.departure_or_default(departure)
        return [scored_plan(world, p, t0) for p in Planner(world).routes(starts)]
    return TimedPlanner(world).routes(starts, departure)


def scored_plan(world: World, plan: PathResult, departure: float) -> PathResult:
    """A static planner's route with its departure, arrival and data horizon set."""
    plan.departure = departure
    plan.beyond_data_s = world.beyond_data(departure, plan.time)
    plan.geographic = is_geographic(world)
    return plan


def plan_routes(world: World, starts: FloatArray, strategy: Strategy, departure: float | None = None) -> list[PathResult]:
    """``strategy``'s routes, with ``effort_ratio`` relative to the time-dependent planner's."""
    if strategy is Strategy.TIMED or world.flow.is_static:
        return reference_routes(world, starts, departure)
    paths = StrategyPlanner(world, strategy).routes(starts, departure)
    for path, ref in zip(paths, reference_routes(world, starts, departure), strict=True):
        path.effort_ratio = path.effort / ref.effort if path.reached and ref.reached and ref.effort > 0 else None
    return paths
