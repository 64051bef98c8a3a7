"""Time-varying fields: closed forms, T = 1 identical to static, the timed planner vs brute force, strategies."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.strategies import Strategy, StrategyPlanner, cut_polyline
from app.domain.algorithms.timed import TimedConfig, TimedPlanner
from app.domain.algorithms.training import Algorithm, train
from app.domain.errors import InvalidInput
from app.domain.experiments import load_scenario, parse_scenario
from app.domain.fields.base import Bounds
from app.domain.fields.gridded import GriddedField
from app.domain.fields.lamb import LambField, Vortex, lamb_velocity
from app.domain.navigation import kernels as k
from app.domain.navigation.paths import rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def drifting_world(drift: tuple[float, float] = (0.5, 0.0)) -> World:
    """24 x 24 m, one vortex drifting across the straight line from (2, 12) to (22, 12)."""
    flow = LambField(Bounds(0, 24, 0, 24), (Vortex(6, 8, 4, 30, *drift), Vortex(18, 16, 3, -20)))
    return World(flow, (22.0, 12.0), Vessel(speed=1.0, step_length=8.0))


def test_drifting_vortex_matches_its_closed_form() -> None:
    world = drifting_world((0.3, -0.2))
    rng = np.random.default_rng(1)
    for t in (0.0, 7.5, 40.0):
        pts = rng.uniform(0, 24, (20, 2))
        moved = np.array([[6 + 0.3 * t, 8 - 0.2 * t, 4, 30], [18, 16, 3, -20]], dtype=np.float64)
        expected = lamb_velocity(moved, pts)
        compiled = np.array([k.flow_at(world.arrays, x, y, t) for x, y in pts])
        np.testing.assert_allclose(compiled, expected, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(world.flow.velocity(pts, t), expected, rtol=1e-12)


def linear_field() -> GriddedField:
    """Uniform flow whose u is 0.1, 0.5, 0.3 m/s at t = 0, 100, 300 s."""
    x = np.arange(0.0, 50.0, 5.0)
    y = np.arange(0.0, 40.0, 5.0)
    u = np.stack([np.full((y.size, x.size), c) for c in (0.1, 0.5, 0.3)])
    return GriddedField(x, y, u, np.zeros_like(u), times=np.array([0.0, 100.0, 300.0]))


@pytest.mark.parametrize(("t", "u"), [(-50.0, 0.1), (0.0, 0.1), (25.0, 0.2), (100.0, 0.5), (200.0, 0.4), (300.0, 0.3), (1e6, 0.3)])
def test_flow_is_linear_in_time_and_clamped(t: float, u: float) -> None:
    field = linear_field()
    world = World(field, (40.0, 20.0), Vessel(step_length=3.0))
    assert k.flow_at(world.arrays, 12.3, 17.0, t)[0] == pytest.approx(u, abs=1e-12)
    assert field.velocity(np.array([[12.3, 17.0]]), t)[0, 0] == pytest.approx(u, abs=1e-12)
    assert field.snapshot(t).velocity(np.array([[3.0, 3.0]]))[0, 0] == pytest.approx(u, abs=1e-12)


def test_effort_samples_each_midpoint_at_its_own_time() -> None:
    """Heading north at 1 m/s for 20 s through u(t) = 0.1 + 0.004 t: the SPEC midpoint rule, each sample at its time."""
    world = World(linear_field(), (40.0, 35.0), Vessel(speed=1.0, step_length=3.0))
    effort = world.polyline_effort(np.array([[10.0, 5.0], [10.0, 25.0]]), departure=10.0)
    times = 10.0 + (np.arange(8) + 0.5) / 8 * 20.0
    expected = np.mean(1.0 + (0.1 + 0.004 * times) ** 2) * 20.0
    assert effort == pytest.approx(expected, rel=1e-12)
    assert world.beyond_data(250.0, 100.0) == pytest.approx(50.0)
    assert world.beyond_data(0.0, 100.0) == 0.0


def test_one_snapshot_is_exactly_the_static_field() -> None:
    x = np.linspace(0, 30, 11)
    y = np.linspace(0, 20, 9)
    gx, gy = np.meshgrid(x, y)
    u, v = 0.3 * np.sin(gx / 5), 0.2 * np.cos(gy / 4)
    static = World(GriddedField(x, y, u, v), (25.0, 15.0), Vessel(step_length=2.0))
    one = World(GriddedField(x, y, u[None], v[None], times=np.array([5000.0])), (25.0, 15.0), Vessel(step_length=2.0))
    pts = np.array([[1.0, 1.0], [12.0, 7.0], [20.0, 18.0], [29.0, 3.0]])
    for departure in (-1e5, 0.0, 5000.0, 7e5):
        assert static.polyline_effort(pts, departure) == one.polyline_effort(pts, departure) == static.polyline_effort(pts, static.start_time)
    lamb = LambField(Bounds(0, 120, 0, 100), (Vortex(30, 30, 10, -50), Vortex(70, 70, 10, 50)))
    still = LambField(lamb.bounds, tuple(Vortex(v.x, v.y, v.delta, v.gamma, 0.0, 0.0) for v in lamb.vortices))
    a, b = World(lamb, (110, 90), Vessel()), World(still, (110, 90), Vessel())
    line = np.array([[10.0, 20.0], [60.0, 50.0], [110.0, 90.0]])
    assert a.polyline_effort(line, 123.0) == b.polyline_effort(line, b.start_time)


def test_static_tabular_learning_ignores_the_time_axis() -> None:
    """One time bin on a static field: the same Q-table and routes as before time existed, for any departure."""
    world = load_scenario(SCENARIOS / "paper-exp1.json").world
    one = train(world, Algorithm.QLEARNING, Reward.ENERGY, 300, 3)
    again = train(world, Algorithm.QLEARNING, Reward.ENERGY, 300, 3)
    np.testing.assert_array_equal(one.policy.q, again.policy.q)
    starts = np.array([[10.0, 20.0], [80.0, 10.0]])
    early, late = rollout(world, one.policy, starts, world.start_time), rollout(world, one.policy, starts, departure=5e4)
    assert [p.effort for p in early] == [p.effort for p in late]
    assert late[0].departure == 5e4 and late[0].to_dict()["arrival"] == pytest.approx(5e4 + late[0].time)


@pytest.mark.parametrize("name", ["paper-exp1"])
def test_timed_planner_on_a_static_field_is_the_static_optimum(name: str) -> None:
    scenario = load_scenario(SCENARIOS / f"{name}.json")
    starts = scenario.starts[[0, 3]]
    timed = TimedPlanner(scenario.world).routes(starts, scenario.world.start_time)
    static = Planner(scenario.world).routes(starts)
    for a, b, reference in zip(timed, static, [52.9, 36.4], strict=True):
        assert a.reached and a.effort == pytest.approx(reference, rel=0.02)
        assert a.effort <= b.effort * 1.005
        assert a.time == pytest.approx(a.distance / scenario.vessel.speed)


def closed_form(flow: LambField, pts: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Drifting Lamb vortices (n, 2) at per-point times: paper eq. (9) about the moved centres."""
    out = np.zeros_like(pts)
    for v in flow.vortices:
        dx = pts[:, 0] - (v.x + v.drift_u * times)
        dy = pts[:, 1] - (v.y + v.drift_v * times)
        r2 = np.maximum(dx * dx + dy * dy, 1e-300)
        f = v.gamma * -np.expm1(-r2 / v.delta**2) / (2 * np.pi * r2)
        out[:, 0] -= f * dy
        out[:, 1] += f * dx
    return out


def brute_force(world: World, h: float, start: tuple[int, int], max_moves: int, arrive_by: float = math.inf) -> float:
    """Exact least effort over every 8-neighbour lattice path of at most ``max_moves`` moves (that reaches
    the goal by ``arrive_by`` s), around the world's obstacles.

    The first leg may go straight to any node within 2 cells, as the planner's entry legs do. States (node, a, b, c):
    a axial and b diagonal moves and c knight's entry legs so far fix the time exactly, ``(a + b sqrt 2 + c sqrt 5) h / V``.
    Efforts from the NumPy closed form (not the kernels).
    """
    flow = world.flow
    b_ = world.bounds
    nx = round(b_.width / h) + 1
    ny = round(b_.height / h) + 1
    speed = world.vessel.speed
    gx, gy = np.meshgrid(b_.x_min + np.arange(nx) * h, b_.y_min + np.arange(ny) * h)
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    goal = np.asarray(world.goal)
    moves = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]

    def effort(p0: np.ndarray, p1: np.ndarray, t0: float) -> np.ndarray:
        d = p1 - p0
        length = np.hypot(*d.T)
        dur = length / speed
        heading = np.where(length[:, None] > 0, d / np.maximum(length, 1e-300)[:, None] * speed, 0.0)
        acc = np.zeros(len(p0))
        for s in (np.arange(8) + 0.5) / 8:
            pts = p0 + s * d
            times = t0 + s * dur
            uv = closed_form(flow, pts, times)
            acc += ((heading - uv) ** 2).sum(axis=1)
        return acc * dur / 8

    best: dict[tuple[int, int, int], np.ndarray] = {}
    first = start[1] * nx + start[0]
    best[(0, 0, 0)] = np.full(nx * ny, np.inf)
    best[(0, 0, 0)][first] = 0.0
    for di in range(-2, 3):
        for dj in range(-2, 3):
            i, j = start[0] + di, start[1] + dj
            n = j * nx + i
            if (di, dj) == (0, 0) or not (0 <= i < nx and 0 <= j < ny) or world.segment_blocked(nodes[first], nodes[n]):
                continue
            key = {1: (1, 0, 0), 2: (0, 1, 0), 4: (2, 0, 0), 5: (0, 0, 1), 8: (0, 2, 0)}[di * di + dj * dj]
            arr = best.setdefault(key, np.full(nx * ny, np.inf))
            arr[n] = min(arr[n], float(effort(nodes[first][None], nodes[n][None], 0.0)[0]))
    answer = math.inf
    near = np.hypot(*(nodes - goal).T) <= 2 * h + 1e-9
    free = ~world.obstacles.is_blocked(nodes)
    near &= free & np.array([not world.segment_blocked(p, goal) for p in nodes])
    open_move = np.array([[not world.segment_blocked(p, p + h * np.array(m, dtype=np.float64)) for m in moves] for p in nodes])
    for total in range(max_moves + 1):
        for a, c in itertools.product(range(total + 1), (0, 1)):
            b = total - a - c
            cur = best.get((a, b, c))
            if b < 0 or cur is None:
                continue
            t = (a + b * math.sqrt(2) + c * math.sqrt(5)) * h / speed
            live = np.flatnonzero(np.isfinite(cur))
            leg = live[near[live]]
            leg = leg[t + np.hypot(*(nodes[leg] - goal).T) / speed <= arrive_by]
            if len(leg):
                answer = min(answer, float(np.min(cur[leg] + effort(nodes[leg], np.repeat(goal[None], len(leg), 0), t))))
            for key, group in (((a + 1, b, c), range(4)), ((a, b + 1, c), range(4, 8))):
                if sum(key) > max_moves:
                    continue
                src_dst = []
                for m in group:
                    i, j = live % nx + moves[m][0], live // nx + moves[m][1]
                    ok = (i >= 0) & (j >= 0) & (i < nx) & (j < ny) & open_move[live, m]
                    ok[ok] &= free[(j * nx + i)[ok]]
                    src_dst.append((live[ok], (j * nx + i)[ok]))
                src = np.concatenate([sd[0] for sd in src_dst])
                dst = np.concatenate([sd[1] for sd in src_dst])
                cost = cur[src] + effort(nodes[src], nodes[dst], t)
                arr = best.setdefault(key, np.full(nx * ny, np.inf))
                np.minimum.at(arr, dst, cost)
    return answer


@pytest.mark.parametrize("drift", [(0.5, 0.0), (0.0, 0.4)])
def test_timed_planner_is_within_two_percent_of_brute_force(drift: tuple[float, float]) -> None:
    world = drifting_world(drift)
    planner = TimedPlanner(world, TimedConfig(cell_fraction=0.25, reach=1))
    h = planner.cell
    assert h == 2.0
    route = planner.route(np.array([2.0, 12.0]), world.start_time)
    exact = brute_force(world, h, (1, 6), 22)
    assert route.reached
    assert route.effort == pytest.approx(exact, rel=0.02)
    # The route's own accounting is the time-integrated effort of its points.
    assert route.effort == pytest.approx(world.polyline_effort(route.points, world.start_time), rel=1e-9)


def test_arrive_by_around_an_island_is_the_brute_force_optimum() -> None:
    """A deadline 1.2 x the shortest time around an island: the least-effort route sails north of it and arrives late,
    so the answer is the cheapest route through the gap south of it. With the straight line to the goal as the bound on
    the time left, labels that could never arrive in time filled the nodes' fronts: 38.8 against 28.5."""
    flow = LambField(Bounds(0, 24, 0, 24), (Vortex(6, 8, 4, 30, 0.5, 0.0), Vortex(18, 16, 3, -20)))
    island = np.array([[11.0, 2.0], [13.0, 2.0], [13.0, 18.0], [11.0, 18.0]])
    world = World(flow, (22.0, 12.0), Vessel(speed=1.0, step_length=8.0), polygons=(island,))
    planner = TimedPlanner(world, TimedConfig(cell_fraction=0.25, reach=1))
    start = np.array([2.0, 12.0])
    free = planner.route(start, world.start_time)
    deadline = 32.0  # 1.2 x the shortest route's 26.6 s
    assert free.reached and free.time > deadline
    route = planner.route(start, world.start_time, arrive_by=deadline)
    exact = brute_force(world, planner.cell, (1, 6), 16, deadline)
    assert route.reached and route.time <= deadline
    assert route.effort == pytest.approx(exact, rel=0.02)
    assert route.effort == pytest.approx(world.polyline_effort(route.points, world.start_time), rel=1e-9)


def test_strategies_through_time_order() -> None:
    world = drifting_world((0.5, 0.0))
    start = np.array([2.0, 12.0])
    efforts = {s: StrategyPlanner(world, s, replan_every=4.0).route(start, world.start_time).effort for s in Strategy}
    assert efforts[Strategy.TIMED] <= efforts[Strategy.STATIC] * 1.0001
    assert efforts[Strategy.TIMED] <= efforts[Strategy.REPLAN] * 1.0001
    assert efforts[Strategy.REPLAN] <= efforts[Strategy.STATIC] * 1.05
    static_world = drifting_world((0.0, 0.0))
    same = {s: StrategyPlanner(static_world, s).route(start, static_world.start_time).effort for s in Strategy}
    assert same[Strategy.STATIC] == same[Strategy.REPLAN]
    assert same[Strategy.TIMED] == pytest.approx(same[Strategy.STATIC], rel=0.01)


def test_cut_polyline() -> None:
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    head, whole = cut_polyline(pts, 5.0)
    assert not whole
    np.testing.assert_allclose(head, [[0, 0], [3, 0], [3, 2]])
    assert cut_polyline(pts, 7.0)[1]


def test_tabular_time_bins_learn_on_a_drifting_field() -> None:
    world = drifting_world((0.5, 0.0))
    result = train(world, Algorithm.QLEARNING, Reward.ENERGY, 300, 0, {"time_bins": 4, "grid_x": 8, "grid_y": 8})
    assert result.policy.q.shape == (4, 8, 8, 16)
    paths = rollout(world, result.policy, np.array([[2.0, 12.0]]), departure=3.0)
    assert paths[0].departure == 3.0
    with pytest.raises(InvalidInput, match="time_bins"):
        train(world, Algorithm.QLEARNING, Reward.ENERGY, 10, 0, {"time_bins": 0})


def test_scenario_drift_and_departure() -> None:
    data = {
        "bounds": {"x_min": 0, "x_max": 24, "y_min": 0, "y_max": 24},
        "vortices": [{"x": 6, "y": 8, "delta": 4, "gamma": 30, "drift": [0.5, 0]}],
        "goal": [22, 12],
        "starts": [[2, 12]],
        "departure": 12.5,
        "vessel": {"speed": 1.5},
    }
    scenario = parse_scenario(data)
    assert scenario.departure == 12.5 and scenario.vessel.speed == 1.5
    assert isinstance(scenario.flow, LambField) and scenario.flow.vortices[0].drift_u == 0.5
    with pytest.raises(InvalidInput, match=r"scenario\.vortices\[0\]\.drift"):
        parse_scenario({**data, "vortices": [{"x": 6, "y": 8, "delta": 4, "gamma": 30, "drift": [1]}]})
    with pytest.raises(InvalidInput, match=r"scenario\.departure"):
        parse_scenario({**data, "departure": "soon"})
