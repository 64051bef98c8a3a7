"""The full-knowledge planner against optima known in closed form and the calibration notes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.domain.algorithms.planner import Planner, lattice_offsets
from app.domain.experiments import load_scenario
from app.domain.navigation.obstacles import points_in_polygon, validate_polygon
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World
from tests.conftest import SCENARIOS, uniform_field


def straight_effort(start: np.ndarray, goal: np.ndarray, c: np.ndarray, speed: float = 1.0) -> float:
    """Effort of the straight route in a uniform current c (beta = 2, kappa = 1): the optimum.

    Along any route at ground speed V, E = integral (V^2 - 2 V d.c + |c|^2) dt = L (V + |c|^2 / V)
    - 2 c . (goal - start): the second term does not depend on the route, so the shortest wins.
    """
    length = float(np.hypot(*(goal - start)))
    return length * (speed + c @ c / speed) - 2 * float((goal - start) @ c)


def test_32_headings() -> None:
    offsets = lattice_offsets(3)
    assert len(offsets) == 32
    angles = np.sort(np.arctan2(offsets[:, 1], offsets[:, 0]))
    assert np.max(np.diff(angles)) < 2 * np.pi / 16  # finer than the vessel's 16 headings


@pytest.mark.parametrize("current", [(0.0, 0.0), (0.4, 0.1), (-0.3, 0.5)])
def test_uniform_current_optimum(current: tuple[float, float]) -> None:
    c = np.array(current)
    world = World(uniform_field(*current), (35.0, 25.0), Vessel(step_length=3.0))
    start = np.array([4.3, 3.7])
    route = Planner(world).route(start)
    best = straight_effort(start, np.array([35.0, 25.0]), c)
    assert route.reached
    assert route.effort >= best * 0.999  # nothing beats the optimum
    assert route.effort == pytest.approx(best, rel=0.02)  # lattice within 2 %
    assert route.points[-1].tolist() == [35.0, 25.0]  # to the goal itself
    assert route.time == pytest.approx(route.distance / 1.0)


def test_routes_avoid_obstacles() -> None:
    island = validate_polygon("o", [[15, 0], [20, 0], [20, 22], [15, 22]])
    world = World(uniform_field(0.0, 0.0), (35.0, 5.0), Vessel(step_length=3.0), (island,))
    route = Planner(world).route(np.array([5.0, 5.0]))
    assert route.reached
    dense = np.vstack([np.linspace(a, b, 50) for a, b in zip(route.points[:-1], route.points[1:], strict=True)])
    assert not points_in_polygon(dense, island).any()
    assert route.points[:, 1].max() >= 22.0  # round the top of the wall
    # Shortest way round: up to the corner (15, 22), over, and down to the goal.
    assert route.distance == pytest.approx(math.hypot(10, 17) + 5 + math.hypot(15, 17), rel=0.03)


def test_unreachable_goal_is_reported() -> None:
    wall = validate_polygon("o", [[15, -1], [20, -1], [20, 31], [15, 31]])
    world = World(uniform_field(0.0, 0.0), (35.0, 5.0), Vessel(step_length=3.0), (wall,))
    route = Planner(world).route(np.array([5.0, 5.0]))
    assert not route.reached and route.effort_ratio is None


@pytest.mark.parametrize(
    ("name", "efforts"),
    [("paper-exp1", [52.9, 39.4, 39.3, 36.4]), ("paper-exp2", [66.2, 47.9, 45.4, 36.4])],
)
def test_the_calibration_optimum(name: str, efforts: list[float]) -> None:
    """shared/notes/calibration.md: Dijkstra, 0.5 m lattice, 32 headings (a few per cent tolerance)."""
    scenario = load_scenario(SCENARIOS / f"{name}.json")
    routes = Planner(scenario.world).routes(scenario.starts)
    assert [r.effort for r in routes] == pytest.approx(efforts, rel=0.02)
    if name == "paper-exp1":
        assert [r.time for r in routes] == pytest.approx([163.9, 174.5, 176.9, 86.7], rel=0.02)


def test_exp2_routes_are_collision_free() -> None:
    scenario = load_scenario(SCENARIOS / "paper-exp2.json")
    routes = Planner(scenario.world).routes(scenario.starts)
    assert all(r.reached for r in routes)
    for r in routes:
        dense = np.vstack([np.linspace(a, b, 30) for a, b in zip(r.points[:-1], r.points[1:], strict=True)])
        for poly in scenario.polygons:
            assert not points_in_polygon(dense, poly).any()
    # The islands force detours: every route costs at least the obstacle-free optimum.
    free = Planner(World(scenario.flow, scenario.goal, scenario.vessel)).routes(scenario.starts)
    assert all(r.effort >= f.effort * 0.999 for r, f in zip(routes, free, strict=True))


def test_basin_lattice_keeps_a_quarter_step() -> None:
    """A 70 x 35 degree box (about 5,950 x 3,890 km) with 20 km steps: cell <= step / 4 (SPEC 2), not coarsened."""
    from app.domain.algorithms.planner import PlannerConfig, _lattice_cell

    cell = _lattice_cell(5.95e6, 3.89e6, 20_000.0, PlannerConfig())
    assert cell <= 5_000.0
    assert (5.95e6 / cell + 1) * (3.89e6 / cell + 1) <= PlannerConfig().max_nodes


def test_coarsening_is_reported() -> None:
    from app.domain.algorithms.planner import PlannerConfig

    world = World(uniform_field(0.0, 0.0), (35.0, 25.0), Vessel(step_length=3.0))
    fine = Planner(world).lattice
    assert fine.cell_per_step == pytest.approx(1 / 6) and not fine.coarsened
    coarse = Planner(world, PlannerConfig(fine_nodes=500, max_nodes=1000)).lattice
    assert coarse.coarsened and coarse.cell_per_step > 0.25 and coarse.nx * coarse.ny <= 1000
    assert Planner(world, PlannerConfig(fine_nodes=500, max_nodes=100_000)).lattice.cell_per_step == pytest.approx(0.25)


def test_static_and_timed_planners_search_one_lattice_on_a_big_box() -> None:
    """One lattice rule for both planners (issue 19): a 2,000 x 1,000 m box at 5 m steps needs 2.9 M nodes at a sixth
    of a step, over the 250 k fine budget, so both search a quarter step (1.25 m: 1,601 x 801 nodes); the timed planner
    kept a sixth of a step up to 8 M nodes. Timed routes carry their lattice like static ones."""
    from app.domain.algorithms.timed import TimedPlanner
    from app.domain.fields.base import Bounds
    from app.domain.fields.lamb import LambField, Vortex

    flow = LambField(Bounds(0, 2000, 0, 1000), (Vortex(1000, 500, 100, 300, 0.5, 0.0),))
    world = World(flow, (1800.0, 800.0), Vessel(step_length=5.0))
    static, timed = Planner(world), TimedPlanner(world)
    assert static.cell == timed.cell == 1.25
    assert static.lattice == timed.lattice
    assert (timed.lattice.nx, timed.lattice.ny, timed.lattice.cell_per_step) == (1601, 801, 0.25)
    route = timed.route(np.array([1780.0, 780.0]), departure=0.0)
    assert route.reached and route.to_dict()["lattice"] == static.lattice.to_dict()
