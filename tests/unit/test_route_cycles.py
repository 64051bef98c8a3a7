"""A greedy route that comes back to where it was ends there and says why (issue 20: SARSA's looping routes)."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.algorithms.policy import TabularPolicy
from app.domain.fields import Bounds
from app.domain.navigation.paths import rollout
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World
from app.domain.routes import build_route
from tests.conftest import uniform_field

BOUNDS = Bounds(0, 30, 0, 12)
EAST, WEST = 0, 8  # headings 2 pi k / 16


def looping_table(bins: int = 1) -> np.ndarray:
    """Q-values on a 1 m grid: every cell steers east, but the cells 10 <= x < 12 steer west."""
    q = np.zeros((12, 30, 16))
    q[:, :, EAST] = 1.0
    q[:, 10:12, EAST] = 0.0
    q[:, 10:12, WEST] = 1.0
    return q if bins == 1 else np.repeat(q[None], bins, axis=0)


@pytest.fixture
def still_water() -> World:
    return World(uniform_field(0.0, 0.0, BOUNDS), (27.0, 3.0), Vessel(speed=1.0, step_length=1.5), max_steps=60)


def test_a_loop_is_cut_at_its_return_with_a_cycle_reason(still_water: World) -> None:
    """From (9, 6): east to (10.5, 6), west back to (9, 6): the route ends at step 2, having spent two still-water steps.

    Effort of a still-water step: kappa * speed^2 * dt = 1 * 1 * 1.5 = 1.5.
    """
    policy = TabularPolicy(looping_table(), BOUNDS, {"algorithm": "sarsa"})
    (path,) = rollout(still_water, policy, np.array([[9.0, 6.0]]), still_water.start_time)
    assert not path.reached and path.steps == 2
    np.testing.assert_allclose(path.points, [[9.0, 6.0], [10.5, 6.0], [9.0, 6.0]], atol=1e-12)
    assert path.effort == pytest.approx(3.0) and path.time == pytest.approx(3.0) and path.distance == pytest.approx(3.0)
    route = build_route(path, still_water)
    assert route.reason is not None and route.reason.startswith("cycle: at step 2 the route is back where it was at step 0")
    assert route.public["reason"] == route.reason and route.public["steps"] == 2


def test_a_route_that_arrives_is_not_touched(still_water: World) -> None:
    policy = TabularPolicy(looping_table(), BOUNDS, {"algorithm": "sarsa"})
    (path,) = rollout(still_water, policy, np.array([[13.0, 3.0]]), still_water.start_time)  # east of the loop: straight to the goal
    assert path.reached and "reason" not in path.extra and path.steps == 9  # 13 + 9 * 1.5 = 26.5, within 1.5 m of 27


def test_a_time_aware_policy_is_not_cut(still_water: World) -> None:
    """With time bins the same place can mean another action later: no cycle is proven, the route runs to max_steps."""
    policy = TabularPolicy(looping_table(bins=2), BOUNDS, {"algorithm": "sarsa", "time_bins": {"origin": 0.0, "width": 1e9}})
    (path,) = rollout(still_water, policy, np.array([[9.0, 6.0]]), still_water.start_time)
    assert path.steps == 60 and "reason" not in path.extra
    assert build_route(path, still_water).reason.startswith("max_steps (60)")  # type: ignore[union-attr]
