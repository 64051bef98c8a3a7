"""Routes and their metrics: a greedy policy rolled out from starts, with SPEC 1 accounting."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from app.domain.fields.base import FloatArray, is_geographic_flow
from app.domain.navigation.environment import VectorEnv
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import Legs, World


class Policy(Protocol):
    """Maps positions (n, 2) m at times (n,) s to heading indices (n,).

    A policy may also offer ``greedy_trace(world, starts, departure) -> Trace``: the same rollout
    done in compiled code (tabular policies do), which ``rollout`` then uses; and ``position_only``
    (True when its actions depend on the position alone: no time bins, no time input), which lets
    ``rollout`` end a route that came back to an earlier point (it could only loop from there).
    """

    def act(self, positions: FloatArray, times: FloatArray | None = None) -> NDArray[np.int64]: ...


CYCLE_TOLERANCE = 1e-9
"""A route is back at an earlier point when within this many step lengths of it."""


def first_return(points: FloatArray, tolerance: float) -> tuple[int, int] | None:
    """(k, j): the first point k of a polyline (m, 2) that is within ``tolerance`` m of an earlier point j, or None."""
    for k in range(1, len(points)):
        gaps = np.hypot(*(points[:k] - points[k]).T)
        j = int(np.argmin(gaps))
        if gaps[j] <= tolerance:
            return k, j
    return None


class Trace(NamedTuple):
    """Raw rollout of n vessels: ``points`` (n, max_steps + 1, 2) m, valid up to ``steps`` + 1; ``speeds``
    (n, max_steps) the ground speed of each step's action (m/s); ``step_effort`` (n, max_steps) what the
    environment charged each step (they sum to ``effort``)."""

    points: FloatArray
    steps: NDArray[np.int64]
    effort: FloatArray
    moved: NDArray[np.int64]
    reached: NDArray[np.bool_]
    speeds: FloatArray
    step_effort: FloatArray

    @classmethod
    def empty(cls, n: int, max_steps: int) -> Trace:
        """Zeroed arrays for n vessels, for a compiled rollout to fill."""
        return cls(
            np.zeros((n, max_steps + 1, 2)),
            np.zeros(n, dtype=np.int64),
            np.zeros(n),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=bool),
            np.zeros((n, max_steps)),
            np.zeros((n, max_steps)),
        )


def format_time(seconds: float, geographic: bool) -> str | float:
    """ISO 8601 UTC on geographic fields (times are UNIX s), seconds on metric ones."""
    if geographic:
        return datetime.fromtimestamp(seconds, tz=UTC).isoformat().replace("+00:00", "Z")
    return round(float(seconds), 6)


@dataclass
class PathResult:
    """A route from ``start``: effort (SPEC 1), time s, distance m, steps, reached, points (k, 2) m.

    ``departure`` s (field time), ``beyond_data_s`` the voyage's seconds past the field's last
    time; ``geographic`` renders departure/arrival as ISO times. ``leg_speeds`` (k - 1,): the ground
    speed of each leg, m/s (None: the vessel's ``speed`` on every leg); ``arrive_by`` the deadline it was planned for.
    """

    start: tuple[float, float]
    reached: bool
    steps: int
    effort: float
    time: float
    distance: float
    points: FloatArray
    effort_ratio: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    departure: float = 0.0
    beyond_data_s: float = 0.0
    geographic: bool = False
    leg_speeds: FloatArray | None = None
    arrive_by: float | None = None
    max_through_water_speed: float | None = None
    """The largest through-water speed (m/s) any step of the route needs (``legs.max_need``)."""
    legs: Legs | None = field(default=None, repr=False)
    """Each step's effort and need, and the clock, as the rollout or planner that made the route had them
    (what the route value shows; nothing computes them again). A route of one point needs none."""

    def __post_init__(self) -> None:
        if self.legs is None and np.asarray(self.points).reshape(-1, 2).shape[0] <= 1:
            self.legs = Legs(np.zeros(0), np.zeros(1), np.zeros(0))

    @property
    def arrival(self) -> float:
        return self.departure + self.time

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "departure": format_time(self.departure, self.geographic),
            "arrival": format_time(self.arrival, self.geographic),
            "beyond_data_s": round(float(self.beyond_data_s), 6),
            "start": [float(self.start[0]), float(self.start[1])],
            "reached": bool(self.reached),
            "steps": int(self.steps),
            "effort": round(float(self.effort), 6),
            "time": round(float(self.time), 6),
            "distance": round(float(self.distance), 6),
            "effort_ratio": None if self.effort_ratio is None else round(float(self.effort_ratio), 6),
            "points": np.round(np.asarray(self.points, dtype=np.float64).reshape(-1, 2), 4).tolist(),
        }
        if self.leg_speeds is not None:
            out["leg_speed"] = np.round(np.asarray(self.leg_speeds, dtype=np.float64), 6).tolist()
        if self.arrive_by is not None:
            out["arrive_by"] = format_time(self.arrive_by, self.geographic)
        if self.max_through_water_speed is not None:
            out["max_through_water_speed"] = round(float(self.max_through_water_speed), 6)
        out.update(self.extra)
        return out


def stepwise_trace(world: World, policy: Policy, starts: FloatArray, departure: float) -> Trace:
    """Roll out any policy by batched environment steps (one ``act`` call per step)."""
    n = starts.shape[0]
    env = VectorEnv(world, n, Reward.ENERGY)
    env.place(starts, departure)
    trace = [starts.copy()]
    effort = np.zeros(n)
    moved = np.zeros(n, dtype=np.int64)
    steps = np.zeros(n, dtype=np.int64)
    reached = np.zeros(n, dtype=bool)
    speeds = np.zeros((n, world.max_steps))
    step_effort = np.zeros((n, world.max_steps))
    active = np.ones(n, dtype=bool)
    action_speed = world.actions.speed
    for t in range(world.max_steps):
        actions = policy.act(env.positions, env.now)
        speeds[:, t] = action_speed[actions]
        before = env.positions.copy()
        res = env.step(actions)
        # Vessels already finished stay where they were and accrue nothing.
        env.positions[~active] = before[~active]
        step_effort[:, t] = np.where(active, res.efforts, 0.0)
        effort += step_effort[:, t]
        moved += active & ~res.blocked
        steps += active
        reached |= active & res.reached
        trace.append(env.positions.copy())
        active &= ~res.done
        if not active.any():
            break
    return Trace(np.stack(trace, axis=1), steps, effort, moved, reached, speeds, step_effort)


def is_geographic(world: World) -> bool:
    return is_geographic_flow(world.flow)


def rollout(world: World, policy: Policy, starts: FloatArray, departure: float) -> list[PathResult]:
    """Follow ``policy`` greedily from each start (n, 2), departing at ``departure`` s, until the goal or ``max_steps``.
    Each route's legs are the rollout's own: the effort the environment charged, the clock it ran on."""
    starts = np.atleast_2d(np.asarray(starts, dtype=np.float64))
    t0 = world.check_departure(departure)
    compiled = getattr(policy, "greedy_trace", None)
    trace = compiled(world, starts, t0) if compiled is not None else stepwise_trace(world, policy, starts, t0)
    points, steps, effort, moved, reached, speeds, step_effort = trace
    geographic = is_geographic(world)
    chooses = len(world.vessel.speed_set) > 1
    position_only = bool(getattr(policy, "position_only", False))
    tolerance = CYCLE_TOLERANCE * world.vessel.step_length
    out = []
    for i in range(starts.shape[0]):
        reason = None
        loop = None if reached[i] or not position_only else first_return(points[i, : steps[i] + 1], tolerance)
        if loop is not None:  # the route can only go round that loop again: end it at the return
            k, j = loop
            steps[i] = k
            effort[i] = step_effort[i, :k].sum()
            moved[i] = int(np.count_nonzero(np.any(points[i, 1 : k + 1] != points[i, :k], axis=1)))
            reason = (
                f"cycle: at step {k} the route is back where it was at step {j}; the policy acts on the position alone, "
                f"so it would go round this loop until max_steps ({world.max_steps})"
            )
        n = int(steps[i])
        route = points[i, : n + 1]
        # A step takes its dt (its step length over its speed), blocked or not: the environment's clock.
        seconds = world.vessel.step_length / speeds[i, :n]
        clock = np.concatenate([[0.0], np.cumsum(seconds)])
        legs = Legs(step_effort[i, :n].copy(), clock, world.step_needs(route, t0 + clock, speeds[i, :n]))
        # One speed: steps x dt, as before speeds existed; several: each step's own duration.
        duration = float(n * world.vessel.dt) if not chooses else float(seconds.sum())
        out.append(
            PathResult(
                start=(float(starts[i, 0]), float(starts[i, 1])),
                reached=bool(reached[i]),
                steps=n,
                effort=float(effort[i]),
                time=duration,
                distance=float(moved[i] * world.vessel.step_length),
                points=route,
                departure=t0,
                beyond_data_s=world.beyond_data(t0, duration),
                geographic=geographic,
                leg_speeds=speeds[i, :n].copy() if chooses else None,
                max_through_water_speed=legs.max_need,
                extra={} if reason is None else {"reason": reason},
                legs=legs,
            )
        )
    return out
