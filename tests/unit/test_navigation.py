"""Vessel model, effort integral, obstacles, rewards and the vectorised environment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.domain.errors import InvalidInput
from app.domain.fields import Bounds, LambField, Vortex
from app.domain.navigation import kernels as k
from app.domain.navigation.environment import VectorEnv, step_one
from app.domain.navigation.obstacles import ObstacleMap, points_in_polygon, validate_polygon
from app.domain.navigation.rewards import Reward
from app.domain.navigation.vessel import Vessel, headings
from app.domain.navigation.world import World
from tests.conftest import uniform_field


def test_sixteen_headings() -> None:
    h = headings()
    assert h.shape == (16, 2)
    assert np.allclose(np.hypot(h[:, 0], h[:, 1]), 1.0)
    assert np.allclose(h[4], [0.0, 1.0], atol=1e-12)  # theta_4 = pi / 2 is north


def test_effort_on_uniform_current_by_hand() -> None:
    """Current (0.3, -0.2), heading east at 1 m/s for 3 m: E = ((1 - 0.3)^2 + 0.2^2) * 3 s."""
    world = World(uniform_field(0.3, -0.2), (35.0, 25.0), Vessel(speed=1.0, step_length=3.0))
    x, y, reward, effort, blocked, reached, done = step_one(world, (10.0, 10.0), 0, 0, Reward.ENERGY, world.start_time)
    assert (x, y) == pytest.approx((13.0, 10.0))
    assert effort == pytest.approx(((1 - 0.3) ** 2 + 0.2**2) * 3.0)
    assert reward == pytest.approx(-effort)
    assert not blocked and not reached and not done


def test_effort_scales_with_kappa_beta_and_speed() -> None:
    """beta = 3, kappa = 2, speed 2 m/s heading north in still water: 2 * 2^3 * (3 m / 2 m/s)."""
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(speed=2.0, step_length=3.0, kappa=2.0, beta=3.0))
    effort = step_one(world, (10.0, 10.0), 4, 0, Reward.ENERGY, world.start_time)[3]
    assert effort == pytest.approx(2 * 2.0**3 * 1.5)


def test_effort_of_a_vortex_step_matches_fine_quadrature() -> None:
    field = LambField(Bounds(0, 120, 0, 100), (Vortex(30, 30, 10, -50), Vortex(70, 30, 10, 50)))
    world = World(field, (110.0, 90.0), Vessel())
    a, b = np.array([40.0, 28.0]), np.array([43.0, 28.0])
    t = (np.arange(100_000) + 0.5) / 100_000
    pts = a + t[:, None] * (b - a)
    still = np.array([1.0, 0.0]) - field.velocity(pts)
    fine = float(np.mean(np.sum(still**2, axis=1)) * 3.0)
    # 8-sample midpoint rule: within 0.5 % of the exact integral on a 3 m step.
    assert world.polyline_effort(np.vstack([a, b]), world.start_time) == pytest.approx(fine, rel=5e-3)


def test_blocked_step_stays_and_pays_obstacle_penalty() -> None:
    wall = np.array([[11.0, 0.0], [12.0, 0.0], [12.0, 30.0], [11.0, 30.0]])
    world = World(uniform_field(0.1, 0.0), (35.0, 25.0), Vessel(step_length=3.0), (wall,))
    x, y, reward, effort, blocked, _, _ = step_one(world, (10.0, 10.0), 0, 0, Reward.ENERGY, world.start_time)
    assert blocked and (x, y) == (10.0, 10.0)
    hold = 0.1**2 * 3.0  # holding station against the current for dt
    assert effort == pytest.approx(hold)
    assert reward == pytest.approx(-hold - (2 * world.v_fm) ** 2 * 3.0)


def test_leaving_the_workspace_is_blocked() -> None:
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0))
    assert step_one(world, (1.0, 10.0), 8, 0, Reward.ENERGY, world.start_time)[4]  # west out of x_min = 0


def test_thin_obstacle_between_samples_is_still_caught() -> None:
    """A 0.35 m wall: sampled every <= step/10 (0.3 m), a 3 m step across it must be blocked."""
    wall = np.array([[11.5, 0.0], [11.85, 0.0], [11.85, 30.0], [11.5, 30.0]])
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0), (wall,))
    for x0 in np.linspace(8.6, 11.4, 15):
        assert step_one(world, (float(x0), 10.0), 0, 0, Reward.ENERGY, world.start_time)[4]


def test_timeout_adds_goal_distance_penalty() -> None:
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0), max_steps=5)
    x, y, reward, effort, _, reached, done = step_one(world, (10.0, 10.0), 0, 4, Reward.ENERGY, world.start_time)
    assert done and not reached
    assert reward == pytest.approx(-effort - 5.0 * math.hypot(35 - x, 25 - y))


def test_lan_reward_by_hand() -> None:
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0))
    x, y, reward, *_ = step_one(world, (10.0, 10.0), 0, 7, Reward.LAN, world.start_time)
    d = math.hypot(35 - x, 25 - y)
    assert reward == pytest.approx(-1.0 * 5.0 * d + 0.1 * 7)
    # Arriving: + r_ter, and the terminal distance term.
    x, y, reward, _, _, reached, done = step_one(world, (31.0, 25.0), 0, 3, Reward.LAN, world.start_time)
    assert reached and done
    d = math.hypot(35 - x, 25 - y)
    assert reward == pytest.approx(-5.0 * d + 0.1 * 3 + 100.0 - 5.0 * d)


def test_goal_reached_within_radius() -> None:
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0))
    assert world.radius == 3.0
    *_, reached, done = step_one(world, (29.5, 25.0), 0, 0, Reward.ENERGY, world.start_time)
    assert reached and done


def test_vector_env_equals_single_steps() -> None:
    field = LambField(Bounds(0, 120, 0, 100), (Vortex(30, 30, 10, -50), Vortex(70, 70, 10, 50)))
    island = validate_polygon("o", [[50, 40], [60, 40], [60, 55], [50, 55]])
    world = World(field, (110.0, 90.0), Vessel(), (island,), max_steps=30)
    env = VectorEnv(world, 64, Reward.ENERGY, seed=3)
    positions = env.reset()
    rng = np.random.default_rng(0)
    for t in range(20):
        actions = rng.integers(0, 16, 64)
        res = env.step(actions)
        for n in range(64):
            single = step_one(world, (positions[n, 0], positions[n, 1]), int(actions[n]), t, Reward.ENERGY, world.start_time)
            assert (res.positions[n, 0], res.positions[n, 1]) == pytest.approx(single[:2])
            assert res.rewards[n] == pytest.approx(single[2])
            assert res.efforts[n] == pytest.approx(single[3])
            assert res.blocked[n] == single[4]
        positions = res.positions


def test_random_starts_are_free_and_away_from_goal() -> None:
    island = validate_polygon("o", [[20, 5], [30, 5], [30, 25], [20, 25]])
    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0), (island,))
    env = VectorEnv(world, 2000, seed=1)
    starts = env.reset()
    assert not world.obstacles.is_blocked(starts).any()
    assert not points_in_polygon(starts, island).any()
    assert (np.hypot(starts[:, 0] - 35, starts[:, 1] - 25) >= 3.0).all()
    assert world.bounds.contains(starts).all()
    # Uniform: both halves of the free area are visited.
    assert (starts[:, 0] < 20).mean() == pytest.approx(20 / 30, abs=0.05)


def test_raster_is_conservative() -> None:
    poly = validate_polygon("o", [[10.1, 10.1], [17.3, 11.2], [13.2, 18.9]])
    raster = ObstacleMap.build(Bounds(0, 30, 0, 30), 0.5, (poly,))
    inside = np.random.default_rng(2).uniform(10, 19, (20000, 2))
    inside = inside[points_in_polygon(inside, poly)]
    assert raster.is_blocked(inside).all()


@pytest.mark.parametrize(
    ("vertices", "reason"),
    [
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "self-intersecting"),
        ([[0, 0], [1, 1]], "at least 3"),
        ([[0, 0], [1, float("nan")], [1, 0]], "finite"),
        ([[0, 0], [1, 1], [2, 2]], "zero area"),
        ("nope", "list of"),
    ],
)
def test_bad_polygons_are_rejected(vertices: object, reason: str) -> None:
    with pytest.raises(InvalidInput, match=reason):
        validate_polygon("obstacles[0]", vertices)


def test_goal_inside_obstacle_is_rejected() -> None:
    island = validate_polygon("o", [[30, 20], [38, 20], [38, 28], [30, 28]])
    with pytest.raises(InvalidInput) as err:
        World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0), (island,))
    assert err.value.field == "goal"


def test_rng_is_reproducible() -> None:
    a, b = k.seed_state(7), k.seed_state(7)
    assert [k.rng_next(a) for _ in range(5)] == [k.rng_next(b) for _ in range(5)]
    values = np.array([k.rng_next(a) for _ in range(20000)])
    assert values.min() >= 0 and values.max() < 1 and abs(values.mean() - 0.5) < 0.01
