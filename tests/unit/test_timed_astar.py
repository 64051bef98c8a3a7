"""The time-dependent search's A* bound (issue 17's sweep: work every departure and start shares): it never
overestimates the effort left, and the search finds the same routes with it as by effort order alone."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.algorithms.timed import TimedPlanner
from app.domain.fields.gridded import GriddedField
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

STARTS = np.array([[3.0, 3.0], [3.0, 36.0], [30.0, 4.0], [52.0, 20.0]])


def _eddies(speeds: tuple[float, ...] = ()) -> World:
    """A metric gridded field of drifting eddies (4 snapshots, 600 s apart) up to about 0.7 m/s; vessel 1 m/s."""
    x, y = np.linspace(0.0, 60.0, 31), np.linspace(0.0, 40.0, 21)
    gx, gy = np.meshgrid(x, y)
    times = np.array([0.0, 600.0, 1200.0, 1800.0])
    u = np.stack([0.5 * np.sin((gy + 0.01 * t) / 6.0) * np.cos(gx / 9.0) + 0.15 for t in times])
    v = np.stack([0.4 * np.cos((gx - 0.008 * t) / 7.0) * np.sin(gy / 8.0) for t in times])
    return World(GriddedField(x, y, u, v, times=times), (57.0, 37.0), Vessel(step_length=2.0, speeds=speeds), max_steps=400)


def _plain(world: World) -> TimedPlanner:
    planner = TimedPlanner(world)
    planner._floor = np.zeros(planner.nx * planner.ny)  # effort order alone: the search before the bound
    return planner


@pytest.mark.parametrize("speeds", [(), (0.6, 1.0)])
def test_the_bound_is_below_every_routes_effort_and_changes_no_route(speeds: tuple[float, ...]) -> None:
    world = _eddies(speeds)
    bounded, plain = TimedPlanner(world), _plain(world)
    floor = bounded.effort_to_go()
    assert np.isfinite(floor).sum() > 0.9 * floor.size and floor.max() > 0.0
    b = world.bounds
    for departure in (450.0, 1500.0):  # inside an interval, and near the last snapshot
        for start in STARTS[1:] if speeds else STARTS:
            with_bound, alone = bounded.route(start, departure), plain.route(start, departure)
            assert with_bound.reached and alone.reached
            np.testing.assert_array_equal(with_bound.points, alone.points)
            assert with_bound.effort == alone.effort
            # From each lattice node the route passes, the effort it still spends is at least the bound there.
            assert with_bound.legs is not None
            left = with_bound.effort - np.concatenate([[0.0], np.cumsum(with_bound.legs.effort)])
            nodes = with_bound.points[1:-1]
            index = np.round((nodes[:, 1] - b.y_min) / bounded.cell).astype(int) * bounded.nx + np.round(
                (nodes[:, 0] - b.x_min) / bounded.cell
            ).astype(int)
            assert np.all(floor[index] <= left[1:-1] * (1 + 1e-9) + 1e-9)
    assert bounded.last_stored <= plain.last_stored


def test_analytic_fields_search_by_effort_alone() -> None:
    from app.domain.fields.base import Bounds
    from app.domain.fields.lamb import LambField, Vortex

    lamb = LambField(Bounds(0, 120, 0, 100), (Vortex(30, 30, 10, -50, 0.01, 0.0), Vortex(70, 70, 10, 50)))
    planner = TimedPlanner(World(lamb, (110, 90), Vessel()))
    assert not planner.effort_to_go().any()
