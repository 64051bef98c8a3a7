"""Vessels that choose their ground speed within a through-water limit, and routes that arrive by a time (issue 17 s1, s3).

Every need and time is checked against an independent computation here: the Lamb flow written out
(paper eq. 9, with drift), the midpoint rule's samples at their own times.
"""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np
import pytest

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.strategies import Strategy, plan_routes, reference_routes
from app.domain.algorithms.tabular import TabularConfig, train_tabular
from app.domain.algorithms.timed import TimedPlanner
from app.domain.errors import InvalidInput
from app.domain.experiments import parse_scenario
from app.domain.fields.base import Bounds
from app.domain.fields.lamb import LambField, Vortex
from app.domain.navigation import kernels as k
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

STRONG = [{"x": 25, "y": 30, "delta": 8, "gamma": 60}, {"x": 40, "y": 25, "delta": 6, "gamma": -48}]
"""Peak flow about 1.6 m/s: a 0.5 m/s vessel's least-effort route rides it and needs about 0.6 m/s through the water."""


def scenario(vessel: dict[str, Any], drift: tuple[float, float] | None = None) -> dict[str, Any]:
    vortices = [dict(v) for v in STRONG]
    if drift is not None:
        vortices[0]["drift"] = list(drift)
    return {"bounds": {"x_min": 0, "x_max": 60, "y_min": 0, "y_max": 60}, "vortices": vortices, "goal": [55, 50], "vessel": vessel}


def lamb_flow(x: float, y: float, t: float, drift: tuple[float, float]) -> tuple[float, float]:
    """Paper eq. 9 summed over STRONG, vortex 1 drifting with ``drift`` m/s."""
    u = v = 0.0
    for i, vortex in enumerate(STRONG):
        cx = vortex["x"] + (drift[0] * t if i == 0 else 0.0)
        cy = vortex["y"] + (drift[1] * t if i == 0 else 0.0)
        dx, dy = x - cx, y - cy
        r2 = dx * dx + dy * dy
        if r2 == 0:
            continue
        f = vortex["gamma"] / (2 * math.pi * r2) * (1 - math.exp(-r2 / vortex["delta"] ** 2))
        u -= f * dy
        v += f * dx
    return u, v


def leg_needs(path: PathResult, speed: float, drift: tuple[float, float] = (0.0, 0.0)) -> list[float]:
    """Largest ||v_ground - v_flow|| over 8 midpoint samples of each leg, each at its own time."""
    pts = np.asarray(path.points)
    speeds = [speed] * (len(pts) - 1) if path.leg_speeds is None else list(path.leg_speeds)
    now = path.departure
    out = []
    for (x0, y0), (x1, y1), v in zip(pts[:-1], pts[1:], speeds, strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        duration = length / v
        need = 0.0
        for j in range(8):
            f = (j + 0.5) / 8
            u, w = lamb_flow(x0 + f * (x1 - x0), y0 + f * (y1 - y0), now + f * duration, drift)
            need = max(need, math.hypot(v * (x1 - x0) / length - u, v * (y1 - y0) / length - w))
        out.append(need)
        now += duration
    return out


@pytest.mark.parametrize("drift", [None, (0.02, 0.01)])
def test_a_through_water_limit_bounds_every_leg_of_both_planners(drift: tuple[float, float] | None) -> None:
    start = np.array([[5.0, 8.0]])
    d = drift or (0.0, 0.0)
    free = parse_scenario(scenario({"speed": 0.5, "step_length": 4}, drift)).world
    capped = parse_scenario(scenario({"speed": 0.5, "step_length": 4, "max_through_water": 0.5}, drift)).world
    unconstrained = reference_routes(free, start, free.start_time)[0]
    assert unconstrained.reached and max(leg_needs(unconstrained, 0.5, d)) > 0.55  # what the issue found: a glider cannot fly it
    routes = [TimedPlanner(capped).route(start[0], capped.start_time), plan_routes(capped, start, Strategy.TIMED, capped.start_time)[0]]
    if drift is None:  # the static planner costs every edge on one snapshot: its guarantee holds on a static field
        routes.append(Planner(capped).route(start[0]))
    for route in routes:
        assert route.reached
        needs = leg_needs(route, 0.5, d)
        assert max(needs) <= 0.5 + 1e-9
        assert route.to_dict()["max_through_water_speed"] == pytest.approx(max(needs), abs=1e-6)
        assert route.effort >= unconstrained.effort - 1e-6  # a constraint never lowers the optimum


def test_a_start_with_no_feasible_route_says_the_limit() -> None:
    world = parse_scenario(scenario({"speed": 0.5, "step_length": 4, "max_through_water": 0.2})).world
    for route in (Planner(world).route(np.array([5.0, 8.0])), TimedPlanner(world).route(np.array([5.0, 8.0]), world.start_time)):
        assert not route.reached
        assert route.extra["reason"] == "no route within max_through_water 0.2 m/s"


def test_speeds_choose_per_leg_and_the_clock_follows_them() -> None:
    world = parse_scenario(scenario({"speeds": [0.25, 0.5], "step_length": 4, "max_through_water": 0.5})).world
    assert world.vessel.speed == 0.5 and world.n_actions == 32
    assert world.actions.speed.tolist() == [0.25] * 16 + [0.5] * 16 and world.actions.heading.tolist() == list(range(16)) * 2
    route = TimedPlanner(world).route(np.array([5.0, 8.0]), world.start_time)
    assert route.reached and route.leg_speeds is not None and set(route.leg_speeds) <= {0.25, 0.5}
    legs = np.hypot(*np.diff(route.points, axis=0).T)
    assert route.time == pytest.approx(float((legs / route.leg_speeds).sum()), rel=1e-9)
    assert max(leg_needs(route, 0.5)) <= 0.5 + 1e-9
    assert route.legs is not None
    times = route.legs.time
    assert times[-1] - times[0] == pytest.approx(route.time, rel=1e-9)


def test_learners_treat_an_infeasible_step_as_blocked_and_act_over_headings_and_speeds() -> None:
    world = parse_scenario(scenario({"speeds": [0.25, 0.5], "step_length": 4, "max_through_water": 0.5})).world
    a = world.arrays
    # At (25, 36) the flow runs west at ~0.44 m/s: heading east (action 16: 0.5 m/s) needs ~0.9 m/s through the water.
    u, _ = lamb_flow(25.0, 36.0, 0.0, (0.0, 0.0))
    assert u < -0.4
    x, y, _, effort, blocked, _, _ = k.env_step_at(a, 25.0, 36.0, 16, 0, 0.0, k.REWARD_ENERGY)
    assert blocked and (x, y) == (25.0, 36.0)
    assert effort == pytest.approx(k.hold_effort_at(a, 25.0, 36.0, 0.0, 0.5))
    # Heading west with the current at 0.25 m/s is within the limit.
    assert not k.env_step_at(a, 25.0, 36.0, 8, 0, 0.0, k.REWARD_ENERGY)[4]
    result = train_tabular(world, Reward.ENERGY, 200, 0, False, TabularConfig(grid_x=6, grid_y=6))
    assert result.policy.q.shape == (6, 6, 32)
    path = rollout(world, result.policy, np.array([[5.0, 8.0]]), world.start_time)[0]
    assert path.leg_speeds is not None and len(path.leg_speeds) == path.steps
    assert path.time == pytest.approx(float((world.vessel.step_length / path.leg_speeds).sum()))


def test_vessel_speeds_are_validated_naming_the_field() -> None:
    cases = [({"speeds": [0.5, -1]}, "scenario.vessel.speeds"), ({"speeds": [0.5, 0.5]}, "scenario.vessel.speeds"),
             ({"speed": 1, "speeds": [0.5]}, "scenario.vessel.speed"), ({"max_through_water": 0}, "scenario.vessel.max_through_water"),
             ({"speeds": []}, "scenario.vessel.speeds")]  # fmt: skip
    for vessel, name in cases:
        with pytest.raises(InvalidInput) as err:
            parse_scenario(scenario(vessel))
        assert err.value.field == name


# --- without speeds and a limit every number is what it was (values computed on the code before speeds existed) ---


def _hash(a: Any) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def _small(drift: float) -> World:
    flow = LambField(Bounds(0, 24, 0, 24), (Vortex(6, 8, 4, 30, drift, 0.0), Vortex(18, 16, 3, -20)))
    return World(flow, (22.0, 12.0), Vessel(speed=1.0, step_length=3.0), max_steps=40)


def test_without_speeds_or_a_limit_q_tables_and_routes_are_as_before() -> None:
    """Pinned on the code before speeds existed. Q-values to 1e-12 and their greedy actions exactly: numba's
    compiled kernels round in the last bit differently from one compile context to another (FMA contraction
    as they are inlined), on the old code as on this one; the planners' numbers are exact."""
    static, drifting = _small(0.0), _small(0.5)
    q = train_tabular(static, Reward.ENERGY, 300, 0, False, TabularConfig(grid_x=8, grid_y=8)).policy.q
    assert q.shape == (8, 8, 16) and q.sum() == pytest.approx(-13961.95106544951, rel=1e-12)
    assert _hash(q.reshape(-1, 16).argmax(axis=1)) == "f3665a4265e6aa5b"
    sarsa = train_tabular(drifting, Reward.ENERGY, 300, 0, True, TabularConfig(grid_x=8, grid_y=8, time_bins=4)).policy
    assert sarsa.q.sum() == pytest.approx(-25425.547431007617, rel=1e-12)
    assert _hash(sarsa.q.reshape(-1, 16).argmax(axis=1)) == "517ad2b2e5a79719"
    assert rollout(drifting, sarsa, np.array([[2.0, 12.0]]), drifting.start_time)[0].effort == pytest.approx(124.41622921184275, rel=1e-12)
    plan = Planner(static).route(np.array([2.0, 12.0]))
    assert (plan.effort, plan.time, _hash(np.round(plan.points, 9))) == (14.0802239346411, 47.95097033918409, "86a6cebdadb7e7a0")
    timed = TimedPlanner(drifting).route(np.array([2.0, 12.0]), drifting.start_time)
    assert (timed.effort, timed.time, _hash(np.round(timed.points, 9))) == (13.101690337888847, 34.490564648826414, "24077516b752f627")
    assert plan.leg_speeds is None and timed.leg_speeds is None


# --- arrive by a time ---


def calm(speeds: list[float]) -> World:
    """A weak vortex: still-water effort is about speed x distance, so the least-effort route goes slowly."""
    bounds = {"x_min": 0, "x_max": 40, "y_min": 0, "y_max": 30}
    vortices = [{"x": 20, "y": 15, "delta": 5, "gamma": 3}]
    return parse_scenario({"bounds": bounds, "vortices": vortices, "goal": [36, 25], "vessel": {"speeds": speeds, "step_length": 3}}).world


def test_arrive_by_gives_the_least_effort_route_that_meets_the_deadline() -> None:
    world = calm([0.5, 1.0])
    start = np.array([[4.0, 5.0]])
    straight = math.hypot(32, 20)
    free = reference_routes(world, start, world.start_time)[0]
    assert free.reached and free.time > 1.6 * straight  # the least-effort route sails mostly at 0.5 m/s
    deadline = 1.3 * straight  # reachable only on mostly fast legs
    bound = plan_routes(world, start, Strategy.TIMED, world.start_time, arrive_by=deadline)[0]
    assert bound.reached and bound.arrival <= deadline + 1e-9
    assert bound.effort >= free.effort
    assert bound.leg_speeds is not None and 1.0 in bound.leg_speeds
    legs = np.hypot(*np.diff(bound.points, axis=0).T)
    assert bound.time == pytest.approx(float((legs / bound.leg_speeds).sum()), rel=1e-9)
    assert bound.to_dict()["arrive_by"] == pytest.approx(deadline)
    # A deadline no vessel can meet: not reached, the reason gives the earliest feasible arrival.
    too_soon = 0.9 * straight
    late = plan_routes(world, start, Strategy.TIMED, world.start_time, arrive_by=too_soon)[0]
    assert not late.reached
    earliest = TimedPlanner(world).earliest_arrival(start[0], world.start_time)
    assert earliest is not None and straight <= earliest <= 1.05 * straight  # at 1 m/s, about the straight line
    assert late.extra["reason"] == f"arrive_by cannot be met: the earliest feasible arrival is {round(earliest, 6)} s"
    with pytest.raises(InvalidInput) as err:
        plan_routes(world, start, Strategy.STATIC, world.start_time, arrive_by=deadline)
    assert err.value.field == "arrive_by"


def test_dqn_and_the_gym_envs_act_over_headings_and_speeds() -> None:
    from app.domain.algorithms.training import Algorithm, train
    from app.domain.gym_env import NavigationEnv, NavigationVectorEnv

    spec = parse_scenario({**scenario({"speeds": [0.25, 0.5], "step_length": 4, "max_through_water": 0.5}, (0.02, 0.0)), "max_steps": 10})
    world = spec.world
    result = train(world, Algorithm.DQN, Reward.ENERGY, 3, seed=0, hyperparameters={"num_envs": 2, "learning_starts": 10_000})
    actions = result.policy.act(np.array([[5.0, 8.0], [30.0, 40.0]]), np.zeros(2))
    assert result.policy.q_values(np.array([[5.0, 8.0]]), np.zeros(1)).shape == (1, 32) and actions.max() < 32
    env = NavigationEnv(spec)
    assert env.action_space.n == 32
    env.reset(options={"start": [5.0, 8.0], "departure": 0.0})
    _, _, _, _, info = env.step(16 + 2)  # heading north at 0.5 m/s: 8 s
    assert env.elapsed == 8.0 and not info["blocked"]
    env.step(2)  # north at 0.25 m/s: 16 s more
    assert env.elapsed == 24.0
    vec = NavigationVectorEnv(2, spec)
    assert vec.single_action_space.n == 32
    vec.reset(seed=0, options={"starts": [[5.0, 8.0], [5.0, 8.0]]})
    vec.step(np.array([2, 18]))
    assert vec.env.now.tolist() == [16.0, 8.0]
    with pytest.raises(InvalidInput):
        vec.step(np.array([32, 0]))
