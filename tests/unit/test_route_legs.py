"""The route value shows the legs its maker computed (issue 19): a rollout's step efforts are what the
environment charged on its own clock, a planner's legs are its polyline's; checked against the closed-form
effort of a field that is uniform in space and linear in time, and nothing integrates them again."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.algorithms.policy import TabularPolicy
from app.domain.algorithms.timed import TimedPlanner
from app.domain.fields.gridded import GriddedField
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World
from app.domain.routes.route import build_route

U0, B, V0 = 0.1, 2e-4, 0.05  # u(t) = U0 + B t m/s, v = V0: uniform in space, linear in time (snapshots at 0 and 1000 s)
T_END = 1000.0


def _world(max_steps: int = 20) -> World:
    x, y = np.linspace(0.0, 60.0, 13), np.linspace(0.0, 40.0, 9)
    times = np.array([0.0, T_END])
    u = np.stack([np.full((9, 13), U0 + B * t) for t in times])
    v = np.full((2, 9, 13), V0)
    return World(GriddedField(x, y, u, v, times=times), (5.0, 35.0), Vessel(step_length=3.0), max_steps=max_steps)


def _flow(t: float) -> tuple[float, float]:
    return U0 + B * min(max(t, 0.0), T_END), V0


def _move_effort(d: np.ndarray, t1: float, t2: float, speed: float = 1.0) -> float:
    """Closed form of the integral of ||speed d - v_f(t)||^2 over [t1, t2] (within the snapshots: u linear in t)."""
    a, c = speed * d[0] - U0, speed * d[1] - V0
    along = ((a - B * t1) ** 3 - (a - B * t2) ** 3) / (3 * B)
    return along + c * c * (t2 - t1)


def _hold_effort(t1: float, dt: float) -> float:
    u, v = _flow(t1 + 0.5 * dt)
    return (u * u + v * v) * dt


class East:
    position_only = False  # a route that holds at the edge is not cut as a cycle

    def act(self, positions: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
        return np.zeros(len(positions), dtype=np.int64)


def _expected(path: PathResult, dt: float) -> np.ndarray:
    out = []
    for i in range(path.steps):
        t1 = path.departure + i * dt
        a, b = path.points[i], path.points[i + 1]
        moved = not np.array_equal(a, b)
        out.append(_move_effort((b - a) / np.hypot(*(b - a)), t1, t1 + dt) if moved else _hold_effort(t1, dt))
    return np.array(out)


@pytest.mark.parametrize("compiled", [False, True])
def test_a_rollout_hands_over_the_efforts_it_charged_and_its_own_clock(compiled: bool) -> None:
    world = _world()
    assert world.actions.heading[0] == 0 and world.arrays.dirs[0, 0] == 1.0  # action 0 heads east
    bins = {"time_bins": {"origin": 0.0, "width": 1e6}}  # time bins: not position-only either
    policy = TabularPolicy(np.tile(np.eye(16)[0], (2, 4, 6, 1)), world.bounds, bins) if compiled else East()
    (path,) = rollout(world, policy, np.array([[40.0, 20.0]]), 100.0)
    assert path.legs is not None and path.steps == 20
    dt = world.vessel.dt
    moved = np.any(np.diff(path.points, axis=0) != 0, axis=1)
    assert 4 <= moved.sum() < path.steps  # it moves east, then holds at the box's edge
    np.testing.assert_allclose(path.legs.effort, _expected(path, dt), rtol=1e-6)
    np.testing.assert_allclose(path.legs.time, np.arange(path.steps + 1) * dt, rtol=1e-12)
    assert path.legs.effort.sum() == pytest.approx(path.effort, rel=1e-12)
    d = build_route(path, world).public
    np.testing.assert_allclose(d["step_effort"], path.legs.effort, atol=1e-6)
    np.testing.assert_allclose(d["point_time"], path.legs.time, atol=1e-3)
    # The largest need: the first step's first effort sample (east into the weakest eastward flow), SPEC 1's
    # midpoint rule with 8 samples.
    assert d["max_through_water_speed"] == pytest.approx(np.hypot(1.0 - _flow(100.0 + dt / 16)[0], V0), abs=1e-6)


def test_a_planned_route_hands_over_its_polylines_legs() -> None:
    world = _world(max_steps=200)
    path = TimedPlanner(world).route(np.array([50.0, 5.0]), 50.0)
    assert path.reached and path.legs is not None and path.steps >= 2
    seconds = np.hypot(*np.diff(path.points, axis=0).T) / world.vessel.speed
    np.testing.assert_allclose(path.legs.time, np.concatenate([[0.0], np.cumsum(seconds)]), rtol=1e-12)
    t = path.departure + path.legs.time
    expected = [
        _move_effort((b - a) / np.hypot(*(b - a)), t[i], t[i + 1])
        for i, (a, b) in enumerate(zip(path.points[:-1], path.points[1:], strict=True))
    ]
    np.testing.assert_allclose(path.legs.effort, expected, rtol=1e-6)
    assert path.legs.effort.sum() == pytest.approx(path.effort, rel=1e-6)


def test_the_route_value_refuses_a_route_without_its_legs() -> None:
    """``build_route`` puts the route together; it does not go back to the kernels for what its maker had."""
    world = _world()
    points = np.array([[40.0, 20.0], [43.0, 20.0]])
    bare = PathResult((40.0, 20.0), False, 1, 1.0, 3.0, 3.0, points)
    with pytest.raises(ValueError, match="legs"):
        build_route(bare, world)
    assert build_route(PathResult((40.0, 20.0), False, 0, 0.0, 0.0, 0.0, points[:1]), world).public["step_effort"] == []
