"""The conformal frame against WGS84 geodesics (pyproj.Geod): distances, headings, routes within 0.5 %."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.fields.projection import GeoFrame

pyproj = pytest.importorskip("pyproj")
GEOD = pyproj.Geod(ellps="WGS84")
# A 70 x 35 degree North Atlantic box (the largest) and the GLORYS file's 30 x 45 degree one.
BOXES = [(-80.0, -10.0, 20.0, 55.0), (-70.0, -40.0, -70.0, -25.0)]


def _random_points(box: tuple[float, float, float, float], n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lon0, lon1, lat0, lat1 = box
    return np.column_stack([rng.uniform(lon0, lon1, n), rng.uniform(lat0, lat1, n)])


def _frame(box: tuple[float, float, float, float]) -> GeoFrame:
    return GeoFrame(0.5 * (box[0] + box[1]), 0.5 * (box[2] + box[3]))


@pytest.mark.parametrize("box", BOXES)
def test_round_trip(box: tuple[float, float, float, float]) -> None:
    frame = _frame(box)
    ll = _random_points(box, 200, 0)
    np.testing.assert_allclose(frame.to_lonlat(frame.to_xy(ll)), ll, atol=1e-9)


@pytest.mark.parametrize("box", BOXES)
def test_steps_are_their_length_on_the_ground_with_true_headings(box: tuple[float, float, float, float]) -> None:
    """20 km steps in the 16 headings from anywhere in the box: geodesic length and azimuth."""
    frame = _frame(box)
    starts = _random_points(box, 300, 1)
    heading = np.repeat(2 * np.pi * np.arange(16) / 16, len(starts) // 16 + 1)[: len(starts)]
    xy = frame.to_xy(starts)
    ends = frame.to_lonlat(frame.step(xy, heading, 20_000.0))
    azimuth, _, dist = GEOD.inv(starts[:, 0], starts[:, 1], ends[:, 0], ends[:, 1])
    assert np.max(np.abs(np.asarray(dist) / 20_000.0 - 1)) < 0.005
    # Azimuth is clockwise from north; the frame's heading counter-clockwise from east.
    true_heading = np.deg2rad(90.0 - np.asarray(azimuth))
    error = np.angle(np.exp(1j * (true_heading - heading)))
    assert np.max(np.abs(error)) < np.deg2rad(0.5)
    # The frame's own ground length of each step agrees too.
    np.testing.assert_allclose(frame.ground_length(xy, frame.to_xy(ends)), dist, rtol=0.005)


@pytest.mark.parametrize("box", BOXES)
def test_a_long_route_is_its_geodesic_length(box: tuple[float, float, float, float]) -> None:
    """A route of 20 km legs across the box's diagonal: the frame's summed length within 0.5 % of the geodesics'."""
    frame = _frame(box)
    lon0, lon1, lat0, lat1 = box
    route = np.column_stack([np.linspace(lon0 + 1, lon1 - 1, 400), np.linspace(lat0 + 1, lat1 - 1, 400)])
    _, _, legs = GEOD.inv(route[:-1, 0], route[:-1, 1], route[1:, 0], route[1:, 1])
    xy = frame.to_xy(route)
    assert frame.ground_length(xy[:-1], xy[1:]).sum() == pytest.approx(np.sum(legs), rel=0.005)


def test_the_equirectangular_frame_fails_at_basin_scale() -> None:
    """Why the frame is conformal: the equirectangular one it replaced is off east-west by far more than 0.5 %."""
    box = BOXES[0]
    lat0 = 0.5 * (box[2] + box[3])
    metres_per_degree_east = np.deg2rad(1.0) * 6_371_008.8 * np.cos(np.deg2rad(lat0))  # the old frame's x scale
    a = np.array([[-75.0, 52.0], [-75.0, 22.0]])
    _, _, dist = GEOD.inv(a[:, 0], a[:, 1], a[:, 0] + 1.0, a[:, 1])
    assert np.max(np.abs(metres_per_degree_east / np.asarray(dist) - 1)) > 0.2
    frame = _frame(box)
    ground = frame.ground_length(frame.to_xy(a), frame.to_xy(a + np.array([1.0, 0.0])))
    np.testing.assert_allclose(ground, dist, rtol=1e-4)
