"""Route strategies on a time-varying field, all scored through time (SPEC 1 effort at each midpoint's own time).

- ``static``: plan on the snapshot at departure and follow that route (what a single-forecast
  planner does);
- ``replan``: every ``replan_every`` s, plan again from where the vessel is on the snapshot of
  that moment and follow the new route (an operator with daily forecasts); every start moves in
  step, so one snapshot's search serves them all and is dropped before the next;
- ``timed``: the time-dependent planner (``TimedPlanner``), the yardstick.

On a static field the three coincide up to lattice details.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from app.domain.algorithms.cancel import CancelFlag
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


def scored(
    world: World, start: FloatArray, points: FloatArray, departure: float, reached: bool, speeds: FloatArray | None = None
) -> PathResult:
    """A route following ``points`` from ``departure``, leg i at ground ``speeds[i]`` (default: the vessel's speed),
    its effort integrated through time (a leg of no length, where a cut fell on a vertex, is dropped)."""
    seg = world.ground_lengths(points) if len(points) > 1 else np.zeros(0)
    if np.any(seg == 0.0):
        keep = np.concatenate([[True], seg > 0.0])
        points, speeds, seg = points[keep], None if speeds is None else speeds[seg > 0.0], seg[seg > 0.0]
    distance = float(seg.sum())
    duration = distance / world.vessel.speed if speeds is None else float((seg / speeds).sum())
    legs = world.legs(points, departure, speeds)
    return PathResult(
        start=(float(start[0]), float(start[1])),
        reached=reached,
        steps=len(points) - 1,
        effort=float(legs.effort.sum()),
        time=duration,
        distance=distance,
        points=points,
        departure=departure,
        beyond_data_s=world.beyond_data(departure, duration),
        geographic=is_geographic(world),
        leg_speeds=speeds,
        max_through_water_speed=legs.max_need,
        legs=legs,
    )


class StrategyPlanner:
    """Routes by one ``Strategy`` for given departures; the last snapshot's planner is kept (a replan's are not).

    ``max_replans`` bounds a ``replan`` route's plans (default: ``work.replans``, what the work estimate
    counted); a route that needs more stops there, not reached."""

    def __init__(
        self,
        world: World,
        strategy: Strategy = Strategy.TIMED,
        replan_every: float = DEFAULT_REPLAN_EVERY,
        planner_config: PlannerConfig | None = None,
        timed_config: TimedConfig | None = None,
        max_replans: int | None = None,
    ) -> None:
        if not (math.isfinite(replan_every) and replan_every > 0):
            raise InvalidInput("replan_every", "must be a positive number of seconds")
        self.world = world
        self.strategy = strategy
        self.replan_every = replan_every
        self.planner_config = planner_config
        self.timed_config = timed_config
        self.max_replans = max_replans if max_replans is not None else replan_count(world, replan_every)[0]
        self._snapshot: tuple[float, Planner] | None = None
        self._timed: TimedPlanner | None = None

    def snapshot_planner(self, t: float) -> Planner:
        """The static planner on the field frozen at ``t`` (one for a static field); only the last one is kept."""
        key = 0.0 if self.world.flow.is_static else float(t)
        if self._snapshot is None or self._snapshot[0] != key:
            self._snapshot = None  # free the old search before building the next
            self._snapshot = (key, Planner(self.world.snapshot(t), self.planner_config))
        return self._snapshot[1]

    def route(self, start: FloatArray, departure: float, cancel: CancelFlag | None = None) -> PathResult:
        return self.routes(np.asarray(start, dtype=np.float64)[None], departure, cancel)[0]

    def routes(
        self, starts: FloatArray, departure: float, cancel: CancelFlag | None = None, arrive_by: float | None = None
    ) -> list[PathResult]:
        """Every start's route leaving at ``departure`` (the ``timed`` strategy's arriving by ``arrive_by`` s);
        ``Cancelled`` once ``cancel`` is set."""
        starts = np.atleast_2d(np.asarray(starts, dtype=np.float64))
        cancel = cancel or CancelFlag()
        t0 = self.world.check_departure(departure)
        if arrive_by is not None and self.strategy is not Strategy.TIMED:
            raise InvalidInput("arrive_by", "needs strategy timed (the time-dependent search meets the deadline)")
        if self.strategy is Strategy.TIMED:
            if self._timed is None:
                self._timed = TimedPlanner(self.world, self.timed_config)
            return self._timed.routes(starts, t0, cancel, arrive_by)
        if self.strategy is Strategy.STATIC:
            planner = self.snapshot_planner(t0)
            out = []
            for start in starts:
                cancel.check()
                plan = planner.route(start)
                out.append(scored(self.world, start, plan.points, t0, plan.reached, plan.leg_speeds))
            return out
        return self._replan(starts, t0, cancel)

    def _replan(self, starts: FloatArray, t0: float, cancel: CancelFlag) -> list[PathResult]:
        """Every start in step: at each re-plan time one snapshot search, each start's route from where it is now."""
        leg = self.world.vessel.speed * self.replan_every
        chooses = len(self.world.vessel.speed_set) > 1
        goal = np.asarray(self.world.goal, dtype=np.float64)
        traces = [start[None].copy() for start in starts]
        legs: list[FloatArray] = [np.zeros(0) for _ in starts]  # each trace's leg speeds (vessels that choose speeds)

        def speeds_of(i: int, more: FloatArray | None = None) -> FloatArray | None:
            if not chooses:
                return None
            return legs[i] if more is None else np.concatenate([legs[i], more])

        done: dict[int, PathResult] = {}
        now = t0
        for _ in range(self.max_replans):
            active = [i for i in range(len(starts)) if i not in done]
            if not active:
                break
            planner = self.snapshot_planner(now)
            for i in active:
                cancel.check()
                points = traces[i]
                plan = planner.route(points[-1])
                if not plan.reached:
                    done[i] = scored(self.world, starts[i], points, t0, False, speeds_of(i))
                elif len(plan.points) == 1:  # within the goal disc: finish at the goal point like every planned route
                    at_goal = not np.any(points[-1] != goal)
                    last_leg = None if at_goal else np.array([self.world.vessel.speed])
                    done[i] = scored(
                        self.world, starts[i], points if at_goal else np.vstack([points, goal]), t0, True, speeds_of(i, last_leg)
                    )
                elif self.world.flow.is_static:
                    done[i] = scored(self.world, starts[i], np.vstack([points, plan.points[1:]]), t0, True, speeds_of(i, plan.leg_speeds))
                else:
                    seg = self.world.ground_lengths(plan.points)
                    if plan.leg_speeds is None:
                        head, last = cut_polyline(plan.points, leg, seg)
                    else:  # cut where ``replan_every`` s of the plan's own clock end
                        head, last = cut_polyline(plan.points, self.replan_every, seg / plan.leg_speeds)
                        legs[i] = np.concatenate([legs[i], plan.leg_speeds[: len(head) - 1]])
                    traces[i] = np.vstack([points, head[1:]])
                    if last:
                        done[i] = scored(self.world, starts[i], traces[i], t0, True, speeds_of(i))
            now += self.replan_every
        self._snapshot = None  # a replan's searches are not kept
        return [done.get(i) or scored(self.world, starts[i], traces[i], t0, False, speeds_of(i)) for i in range(len(starts))]


def replan_count(world: World, replan_every: float = DEFAULT_REPLAN_EVERY) -> tuple[int, float]:
    """Plans a ``replan`` route may need, and the route length (ground m) that count covers: a route at
    most the box's perimeter long, at the vessel's slowest speed, one plan per ``replan_every`` s."""
    b = world.bounds
    perimeter = 2.0 * (b.width + b.height) / world.scale_range[0]  # ground m (a frame metre is 1/k of one, k >= k_min)
    slowest = min(getattr(world.vessel, "speed_set", None) or (world.vessel.speed,))
    return max(1, math.ceil(perimeter / (slowest * replan_every))), perimeter


def reference_routes(
    world: World, starts: FloatArray, departure: float, cancel: CancelFlag | None = None, arrive_by: float | None = None
) -> list[PathResult]:
    """The yardstick of every ``effort_ratio``: the time-dependent planner's routes (arriving by ``arrive_by`` s).

    On a static field without a deadline its answers are the static planner's (tests), so the static
    planner's single backward search, which serves any number of starts, stands in for it there.
    """
    t0 = world.check_departure(departure)
    if world.flow.is_static and arrive_by is None:
        return [scored_plan(world, p, t0) for p in Planner(world).routes(starts)]
    return TimedPlanner(world).routes(starts, t0, cancel, arrive_by)


def scored_plan(world: World, plan: PathResult, departure: float) -> PathResult:
    """A static planner's route with its departure, arrival and data horizon set."""
    plan.departure = departure
    plan.beyond_data_s = world.beyond_data(departure, plan.time)
    plan.geographic = is_geographic(world)
    return plan


def plan_routes(
    world: World,
    starts: FloatArray,
    strategy: Strategy,
    departure: float,
    cancel: CancelFlag | None = None,
    arrive_by: float | None = None,
    reference: list[PathResult] | None = None,
) -> list[PathResult]:
    """``strategy``'s routes, with ``effort_ratio`` relative to the time-dependent planner's (its work:
    ``work.strategy_work``); ``Cancelled`` once ``cancel`` is set. ``arrive_by`` (s) needs ``timed``.
    ``reference``: those time-dependent routes when the caller has them already (``plan_all``)."""
    if arrive_by is not None and strategy is not Strategy.TIMED:
        raise InvalidInput("arrive_by", "needs strategy timed (the time-dependent search meets the deadline)")
    if strategy is Strategy.TIMED or world.flow.is_static:
        if reference is not None and arrive_by is None:
            return [replace(p, extra=dict(p.extra)) for p in reference]
        return reference_routes(world, starts, departure, cancel, arrive_by)
    paths = StrategyPlanner(world, strategy).routes(starts, departure, cancel)
    for path, ref in zip(paths, reference if reference is not None else reference_routes(world, starts, departure, cancel), strict=True):
        path.effort_ratio = path.effort / ref.effort if path.reached and ref.reached and ref.effort > 0 else None
    return paths


ALL = "all"
"""``--strategy all`` (CLI) / ``"strategy": "all"`` (``/plan``): every strategy's routes in one answer."""
ALL_ORDER = (Strategy.STATIC, Strategy.REPLAN, Strategy.TIMED)


def plan_all(
    world: World,
    starts: FloatArray,
    departure: float,
    cancel: CancelFlag | None = None,
    timed: list[PathResult] | None = None,
) -> dict[Strategy, list[PathResult]]:
    """The routes of ``static``, ``replan`` and ``timed`` from each start (each with ``extra["strategy"]``), on one
    ``timed`` search (``timed``: those routes when the caller has them): it is both ``timed``'s answer and the
    yardstick of the others' ``effort_ratio`` (asked one by one, ``static`` and ``replan`` each run it again)."""
    timed = timed if timed is not None else reference_routes(world, starts, departure, cancel)
    out = {s: plan_routes(world, starts, s, departure, cancel, reference=timed) for s in ALL_ORDER[:2]}
    out[Strategy.TIMED] = timed
    for strategy, paths in out.items():
        for path in paths:
            path.extra["strategy"] = strategy.value
    return out
