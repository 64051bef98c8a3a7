"""The kernels on real geographic fields against WGS84 geodesics (pyproj.Geod): steps, routes, headings and
effort within 0.5 % (SPEC 1's geodesic rule), on a 70 x 35 degree gridded lon/lat field and the shared GLORYS file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.strategies import Strategy, StrategyPlanner
from app.domain.fields.gridded import GriddedField
from app.domain.fields.netcdf import open_current_file, regrid
from app.domain.fields.projection import GeoFrame
from app.domain.geo import BBox
from app.domain.navigation import kernels as k
from app.domain.navigation.environment import step_one
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

pyproj = pytest.importorskip("pyproj")
GEOD = pyproj.Geod(ellps="WGS84")
GLORYS = Path(__file__).resolve().parents[2] / "../shared/data/cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"
ATLANTIC = BBox(-80.0, 20.0, -10.0, 55.0)
"""The issue's largest box: 70 x 35 degrees of the North Atlantic."""
CURRENT = (0.4, -0.3)
"""A uniform current (east, north m/s): the effort of a leg then has a closed form in its geodesic length and azimuth."""


def atlantic_field(resolution: float = 0.25) -> GriddedField:
    """A uniform current on a regular lon/lat grid over ``ATLANTIC``, imported like a NetCDF file's."""
    lon = np.arange(ATLANTIC.lon_min, ATLANTIC.lon_max + 1e-9, resolution)
    lat = np.arange(ATLANTIC.lat_min, ATLANTIC.lat_max + 1e-9, resolution)
    shape = (lat.size, lon.size)
    return regrid(lon, lat, np.full(shape, CURRENT[0]), np.full(shape, CURRENT[1]), ATLANTIC, max_cells=10**6)


def geodesic_legs(lonlat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Length (m) and mid-leg heading (rad, counter-clockwise from east) of each leg of a lon/lat polyline."""
    lon, lat = lonlat[:, 0], lonlat[:, 1]
    _, _, length = GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    length = np.asarray(length)
    # The azimuth at each leg's midpoint: forward from the start over half the leg.
    az, _, _ = GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    mid_lon, mid_lat, _ = GEOD.fwd(lon[:-1], lat[:-1], az, length / 2)
    mid_az, _, _ = GEOD.inv(mid_lon, mid_lat, lon[1:], lat[1:])
    return length, np.deg2rad(90.0 - np.asarray(mid_az))


def expected_effort(lonlat: np.ndarray, speed: float) -> float:
    """SPEC 1's effort (kappa 1, beta 2) of a lon/lat polyline on the uniform ``CURRENT``, from geodesics alone."""
    length, heading = geodesic_legs(lonlat)
    sx = speed * np.cos(heading) - CURRENT[0]
    sy = speed * np.sin(heading) - CURRENT[1]
    return float(np.sum((sx**2 + sy**2) * length / speed))


def assert_geodesic_routes(paths: list[PathResult], frame: GeoFrame, speed: float) -> None:
    """Every route arrived, and its distance, time and effort are its geodesics' within 0.5 %."""
    for path in paths:
        assert path.reached
        lonlat = frame.to_lonlat(path.points)
        length, _ = geodesic_legs(lonlat)
        assert path.distance == pytest.approx(length.sum(), rel=0.005)
        assert path.time == pytest.approx(length.sum() / speed, rel=0.005)
        assert path.effort == pytest.approx(expected_effort(lonlat, speed), rel=0.005)


def heading_error(expected: np.ndarray, actual: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (np.asarray(expected) - np.asarray(actual)))))


@pytest.fixture(scope="module")
def atlantic() -> World:
    flow = atlantic_field()
    assert flow.geo is not None
    goal = flow.geo.to_xy(np.array([[-20.0, 50.0]]))[0]
    return World(flow, (float(goal[0]), float(goal[1])), Vessel(step_length=20_000.0), max_steps=400)


def test_every_step_is_its_length_on_the_ground_with_its_true_heading(atlantic: World) -> None:
    """env_step from random places in the box in all 16 headings: the geodesic length and azimuth of each step, and its effort."""
    frame = atlantic.flow.geo  # type: ignore[attr-defined]
    rng = np.random.default_rng(0)
    starts = frame.to_xy(np.column_stack([rng.uniform(-78, -12, 320), rng.uniform(21, 54, 320)]))
    actions = np.arange(len(starts)) % 16
    ends, efforts = [], []
    for (x, y), a in zip(starts, actions, strict=True):
        x1, y1, _r, effort, blocked, _reached, _done = step_one(atlantic, (x, y), int(a), 0, Reward.ENERGY, atlantic.start_time)
        assert not blocked
        ends.append((x1, y1))
        efforts.append(effort)
    a_ll, b_ll = frame.to_lonlat(starts), frame.to_lonlat(np.array(ends))
    az, _, dist = GEOD.inv(a_ll[:, 0], a_ll[:, 1], b_ll[:, 0], b_ll[:, 1])
    assert np.max(np.abs(np.asarray(dist) / 20_000.0 - 1)) < 1e-3
    assert np.max(heading_error(np.deg2rad(90.0 - np.asarray(az)), 2 * np.pi * actions / 16)) < np.deg2rad(0.25)
    want = [expected_effort(np.vstack([p, q]), 1.0) for p, q in zip(a_ll, b_ll, strict=True)]
    np.testing.assert_allclose(efforts, want, rtol=0.005)


class Heading:
    """A policy that always steers one heading."""

    def __init__(self, action: int) -> None:
        self.action = action

    def act(self, positions: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
        return np.full(len(positions), self.action, dtype=np.int64)


@pytest.mark.parametrize("action", [0, 3, 6, 10, 14])
def test_a_route_across_the_box_is_its_geodesic_length_and_effort(atlantic: World, action: int) -> None:
    """A rollout of up to 400 steps across the box: distance, time and effort against the geodesics of its lon/lat points."""
    frame = atlantic.flow.geo  # type: ignore[attr-defined]
    start = frame.to_xy(np.array([[-45.0, 37.5]]))
    (path,) = rollout(atlantic, Heading(action), start, atlantic.start_time)
    moved = np.flatnonzero(np.any(np.diff(path.points, axis=0) != 0, axis=1))
    assert len(moved) > 40
    lonlat = frame.to_lonlat(path.points[: moved[-1] + 2])
    length, _ = geodesic_legs(lonlat)
    assert path.distance == pytest.approx(length.sum(), rel=0.005)
    legs = lonlat[np.concatenate([moved, [moved[-1] + 1]])]  # the points the vessel moved between
    assert path.legs is not None
    moved_effort = float(np.sum(path.legs.effort[moved]))  # the rollout's own step efforts
    assert moved_effort == pytest.approx(expected_effort(legs, 1.0), rel=0.005)
    assert atlantic.polyline_effort(path.points[[*moved, moved[-1] + 1]], atlantic.start_time) == pytest.approx(moved_effort, rel=1e-9)


def test_point_times_run_on_the_ground_clock_of_learned_and_planned_routes(atlantic: World) -> None:
    """The answers' ``point_time``: a learned step takes dt (its step_length on the ground), a blocked one dt too, and a
    planner's polyline leg its geodesic length over the speed (by frame metres, a day from 10°S to 40°S was 45 min off)."""
    frame = atlantic.flow.geo  # type: ignore[attr-defined]
    dt = atlantic.vessel.step_length / atlantic.vessel.speed
    (path,) = rollout(atlantic, Heading(3), frame.to_xy(np.array([[-45.0, 37.5]])), atlantic.start_time)
    assert path.legs is not None
    times = path.departure + path.legs.time  # the rollout's own clock
    assert np.diff(times) == pytest.approx(np.full(len(times) - 1, dt), rel=1e-3)
    assert times[0] == path.departure and times[-1] - times[0] == pytest.approx(path.time, rel=1e-4)
    lonlat = np.column_stack([np.full(31, -30.0), np.linspace(20.0, 50.0, 31)])
    lonlat[::3, 1] += 0.3  # uneven legs
    points = frame.to_xy(lonlat)
    length, _ = geodesic_legs(lonlat)
    legs = np.diff(atlantic.legs(points, 100.0).time)
    assert legs == pytest.approx(length / atlantic.vessel.speed, rel=0.002)
    frame_legs = np.hypot(*np.diff(points, axis=0).T) / atlantic.vessel.speed
    assert np.abs(frame_legs - legs).max() > 0.2 * legs.max()  # frame metres are not the ground's here


def test_goal_distance_is_ground_metres(atlantic: World) -> None:
    """The goal radius is one step on the ground: a step that ends 0.9 step from the goal arrives, 1.1 steps does not."""
    frame = atlantic.flow.geo  # type: ignore[attr-defined]
    goal_ll = frame.to_lonlat(np.asarray([atlantic.goal]))[0]
    for factor, reached in ((0.9, True), (1.1, False)):
        # Start two steps plus factor away due west, heading east: the step ends factor steps west of the goal.
        lon, lat, _ = GEOD.fwd(goal_ll[0], goal_ll[1], -90.0, (1.0 + factor) * 20_000.0)
        x, y = frame.to_xy(np.array([[lon, lat]]))[0]
        out = step_one(atlantic, (x, y), 0, 0, Reward.ENERGY, atlantic.start_time)
        assert bool(out[5]) is reached


def test_the_planner_keeps_a_quarter_step_on_the_ground_and_reports_ground_routes() -> None:
    """The 70 x 35 degree box, 100 km steps: node spacing <= step/4 on the ground everywhere; routes' distance and effort
    are their geodesics'."""
    flow = atlantic_field(0.5)
    frame = flow.geo
    assert frame is not None
    goal = frame.to_xy(np.array([[-20.0, 50.0]]))[0]
    world = World(flow, (float(goal[0]), float(goal[1])), Vessel(step_length=100_000.0))
    planner = Planner(world)
    lattice = planner.lattice
    assert not lattice.coarsened and lattice.cell_per_step <= 0.25 + 1e-9
    b = world.bounds
    # The widest ground spacing is at the southern edge (nearest the equator, where k is least).
    row = frame.to_lonlat(np.array([[b.x_min, b.y_min], [b.x_min + planner.cell, b.y_min], [b.x_min, b.y_min + planner.cell]]))
    _, _, spacing = GEOD.inv(row[[0, 0], 0], row[[0, 0], 1], row[1:, 0], row[1:, 1])
    assert np.max(spacing) <= 100_000.0 / 4 * 1.001
    assert lattice.cell == pytest.approx(np.max(spacing), rel=1e-3)
    starts = frame.to_xy(np.array([[-75.0, 25.0], [-70.0, 52.0], [-30.0, 22.0]]))
    assert_geodesic_routes(planner.routes(starts), frame, world.vessel.speed)


@pytest.mark.parametrize("strategy", list(Strategy))
def test_every_strategy_reports_ground_routes_and_arrival_times(strategy: Strategy) -> None:
    """The timed planner's label clocks and the strategies' scoring count ground metres: on the 70 x 35 degree box a
    route's time is its geodesic length over the speed, and its distance and effort are its geodesics'."""
    flow = atlantic_field(0.5)
    frame = flow.geo
    assert frame is not None
    goal = frame.to_xy(np.array([[-20.0, 50.0]]))[0]
    world = World(flow, (float(goal[0]), float(goal[1])), Vessel(step_length=100_000.0))
    planner = StrategyPlanner(world, strategy, replan_every=86_400.0)
    assert_geodesic_routes(planner.routes(frame.to_xy(np.array([[-75.0, 25.0], [-30.0, 22.0]])), world.start_time), frame, world.vessel.speed)


def test_metric_fields_see_a_constant_scale_of_one(atlantic: World) -> None:
    """Metric worlds (gridded or analytic) pass the kernels the one-entry table [1.0]; geographic ones a table spanning the box."""
    flow = atlantic.flow
    metric = World(GriddedField(flow.x, flow.y, flow.u, flow.v), atlantic.goal, atlantic.vessel)  # type: ignore[attr-defined]
    assert metric.arrays.params[k.P_KY0 :].tolist() == [0.0, 1.0, 1.0] and metric.scale_range == (1.0, 1.0)
    kmin, kmax = atlantic.scale_range
    assert 0.8 < kmin < 0.9 and 1.3 < kmax < 1.4  # cos(37.5) / cos(20) and cos(37.5) / cos(55), about
    frame = flow.geo  # type: ignore[attr-defined]
    ys = np.linspace(flow.bounds.y_min, flow.bounds.y_max, 97)
    a = atlantic.arrays
    np.testing.assert_allclose([k.scale_at(a.params, y) for y in ys], frame.scale(ys), rtol=1e-6)


@pytest.mark.skipif(not GLORYS.is_file(), reason="the shared GLORYS file is absent")
def test_glorys_basin_steps_and_routes_are_geodesic() -> None:
    """The whole shared GLORYS file (lon -70..-40, lat -70..-25): steps in 16 headings and a long route, against pyproj,
    with the field's own currents (the effort's geometry: duration and heading, on the field's sampled flow)."""
    flow = open_current_file(GLORYS, [-70.0, -70.0, -40.0, -25.0], "2016-09-15T12:00:00Z").field
    frame = flow.geo
    assert frame is not None
    goal = frame.to_xy(np.array([[-54.0, -36.0]]))[0]
    world = World(flow, (float(goal[0]), float(goal[1])), Vessel(step_length=18_530.0), max_steps=600)
    rng = np.random.default_rng(1)
    starts = frame.to_xy(np.column_stack([rng.uniform(-60, -42, 400), rng.uniform(-68, -27, 400)]))
    starts = starts[~world.obstacles.is_blocked(starts)]
    checked = 0
    for i, (x, y) in enumerate(starts):
        a = i % 16
        x1, y1, _r, effort, blocked, _reached, _done = step_one(world, (x, y), a, 0, Reward.ENERGY, world.start_time)
        if blocked:
            continue
        checked += 1
        ll = frame.to_lonlat(np.array([[x, y], [x1, y1]]))
        az, _, dist = GEOD.inv(ll[0, 0], ll[0, 1], ll[1, 0], ll[1, 1])
        assert dist == pytest.approx(18_530.0, rel=1e-3)
        assert heading_error(np.deg2rad(90.0 - az), 2 * np.pi * a / 16) < np.deg2rad(0.25)
        # Effort from the geodesic: eight samples of the field's flow along the step, the true heading, ground time.
        t = (np.arange(8) + 0.5) / 8
        uv = flow.velocity(np.column_stack([x + t * (x1 - x), y + t * (y1 - y)]))
        h = 2 * np.pi * a / 16
        want = np.mean((np.cos(h) - uv[:, 0]) ** 2 + (np.sin(h) - uv[:, 1]) ** 2) * dist
        assert effort == pytest.approx(want, rel=0.005)
    assert checked > 200
    (path,) = rollout(world, Heading(2), frame.to_xy(np.array([[-62.0, -60.0]])), world.start_time)  # north-east across the Drake Passage's lee
    lonlat = frame.to_lonlat(path.points)
    length, _ = geodesic_legs(lonlat)
    assert length.sum() > 500_000 and path.distance == pytest.approx(length.sum(), rel=0.005)
