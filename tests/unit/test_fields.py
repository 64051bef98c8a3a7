"""Flow fields against independent truths: the Lamb closed form and exact bilinear sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.domain.errors import InvalidInput
from app.domain.fields import Bounds, GeoFrame, GriddedField, LambField, Vortex, max_flow_speed
from app.domain.navigation import kernels as k
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World


def test_single_lamb_vortex_matches_closed_form() -> None:
    """Tangential speed Gamma / (2 pi r) * (1 - exp(-r^2/delta^2)), counter-clockwise for Gamma > 0."""
    field = LambField(Bounds(0, 100, 0, 100), (Vortex(50, 50, 10, 50),))
    for r in (0.5, 5.0, 10.0, 30.0):
        for angle in (0.0, 1.0, 2.5):
            p = np.array([[50 + r * math.cos(angle), 50 + r * math.sin(angle)]])
            u, v = field.velocity(p)[0]
            speed = 50 / (2 * math.pi * r) * (1 - math.exp(-(r**2) / 100))
            assert math.hypot(u, v) == pytest.approx(speed, rel=1e-12)
            # Perpendicular to the radius, rotating counter-clockwise.
            assert u * math.cos(angle) + v * math.sin(angle) == pytest.approx(0.0, abs=1e-12)
            assert -u * math.sin(angle) + v * math.cos(angle) == pytest.approx(speed, rel=1e-12)
    assert np.allclose(field.velocity(np.array([[50.0, 50.0]])), 0.0)


def test_superposition_and_compiled_kernel_agree() -> None:
    vortices = (Vortex(30, 30, 10, -50), Vortex(70, 70, 10, 50), Vortex(30, 70, 8, 20))
    field = LambField(Bounds(0, 120, 0, 100), vortices)
    points = np.random.default_rng(0).uniform([0, 0], [120, 100], (200, 2))
    total = sum(LambField(field.bounds, (v,)).velocity(points) for v in vortices)
    assert np.allclose(field.velocity(points), total, atol=1e-14)
    a = World(field, (110, 90), Vessel()).arrays
    compiled = np.array([k.flow_at(a, x, y, 0.0) for x, y in points])
    assert np.allclose(compiled, field.velocity(points), atol=1e-12)


def test_bilinear_sampling_is_exact_on_a_linear_field() -> None:
    x = np.linspace(-5, 15, 21)
    y = np.linspace(0, 12, 13)
    gx, gy = np.meshgrid(x, y)
    field = GriddedField(x, y, 0.3 + 0.02 * gx - 0.05 * gy, -0.1 + 0.04 * gx + 0.01 * gy)
    points = np.random.default_rng(1).uniform([-5, 0], [15, 12], (500, 2))
    expected = np.column_stack([0.3 + 0.02 * points[:, 0] - 0.05 * points[:, 1], -0.1 + 0.04 * points[:, 0] + 0.01 * points[:, 1]])
    assert np.allclose(field.velocity(points), expected, atol=1e-12)
    a = World(field, (10, 6), Vessel(step_length=1.0)).arrays
    compiled = np.array([k.flow_at(a, px, py, 0.0) for px, py in points])
    assert np.allclose(compiled, expected, atol=1e-12)


def test_uneven_rows_are_bilinear_between_their_own_northings() -> None:
    """A geographic import keeps the data's latitude rows (uneven in the frame): the kernel bisects them,
    and between two rows the flow is linear in y, as ``velocity`` says; peaks at nodes stay peaks."""
    x = np.linspace(0.0, 20.0, 11)
    y = np.cumsum(np.r_[0.0, np.linspace(1.0, 2.0, 9)])  # gaps growing 1 -> 2 m, like Mercator rows poleward
    rng = np.random.default_rng(3)
    u, v = rng.normal(size=(y.size, x.size)), rng.normal(size=(y.size, x.size))
    field = GriddedField(x, y, u, v, workspace=Bounds(1.0, 19.0, 0.5, float(y[-1]) - 0.5))
    assert not field.even_rows and field.bounds.x_min == 1.0 and field.bounds.y_max == y[-1] - 0.5
    points = rng.uniform([0.0, y[0]], [20.0, y[-1]], (400, 2))
    j = np.clip(np.searchsorted(y, points[:, 1], side="right") - 1, 0, y.size - 2)
    i = np.clip(np.floor(points[:, 0] / 2.0).astype(int), 0, x.size - 2)
    ty = (points[:, 1] - y[j]) / (y[j + 1] - y[j])
    tx = points[:, 0] / 2.0 - i
    expected = np.column_stack(
        [
            g[j, i] * (1 - tx) * (1 - ty) + g[j, i + 1] * tx * (1 - ty) + g[j + 1, i] * (1 - tx) * ty + g[j + 1, i + 1] * tx * ty
            for g in (u, v)
        ]
    )
    assert np.allclose(field.velocity(points), expected, atol=1e-12)
    a = World(field, (10.0, 6.0), Vessel(step_length=1.0)).arrays
    compiled = np.array([k.flow_at(a, px, py, 0.0) for px, py in points])
    assert np.allclose(compiled, expected, atol=1e-12)
    nodes = [(float(x[c]), float(y[r])) for r in (0, 4, 9) for c in (0, 5, 10)]
    assert np.allclose([k.flow_at(a, px, py, 0.0) for px, py in nodes], [(u[r, c], v[r, c]) for r in (0, 4, 9) for c in (0, 5, 10)], atol=1e-12)


def test_nan_cells_are_land_and_carry_no_flow() -> None:
    x = np.arange(0.0, 10.0)
    y = np.arange(0.0, 8.0)
    u = np.ones((8, 10))
    u[:, 7:] = np.nan
    field = GriddedField(x, y, u, np.zeros((8, 10)))
    assert field.is_land(np.array([[8.0, 4.0], [2.0, 4.0]])).tolist() == [True, False]
    assert field.velocity(np.array([[9.0, 3.0]]))[0, 0] == 0.0
    world = World(field, (2.0, 2.0), Vessel(step_length=1.0))
    with pytest.raises(InvalidInput, match="obstacle or on land"):
        world.check_free("start", np.array([8.5, 4.0]))


@pytest.mark.parametrize(
    ("x", "reason"),
    [(np.array([0.0, 2.0, 1.0]), "increasing"), (np.array([0.0, 1.0, 3.0]), "evenly"), (np.array([0.0]), "two")],
)
def test_gridded_field_rejects_bad_axes(x: np.ndarray, reason: str) -> None:
    with pytest.raises(InvalidInput, match=reason):
        GriddedField(x, np.arange(3.0), np.zeros((3, x.size)), np.zeros((3, x.size)))


def test_all_land_region_is_rejected() -> None:
    nan = np.full((3, 3), np.nan)
    with pytest.raises(InvalidInput, match="all land"):
        GriddedField(np.arange(3.0), np.arange(3.0), nan, nan)


def test_v_fm_of_paper_field_is_resolved() -> None:
    """Max speed of an isolated vortex: at r = 1.1209 delta, 0.6382 Gamma / (2 pi delta)."""
    field = LambField(Bounds(0, 100, 0, 100), (Vortex(50, 50, 10, 50),))
    assert max_flow_speed(field, 0.05) == pytest.approx(0.63817 * 50 / (2 * math.pi * 10), rel=1e-3)


def test_geo_frame_round_trip_and_scale() -> None:
    frame = GeoFrame(-45.0, -27.5)
    lonlat = np.array([[-50.0, -30.0], [-40.0, -25.0], [-45.0, -27.5]])
    assert np.allclose(frame.to_lonlat(frame.to_xy(lonlat)), lonlat)
    assert frame.to_xy(lonlat)[2] == pytest.approx([0.0, 0.0])
    # One degree of latitude north of the centre is its WGS84 meridian arc on the ground
    # (pyproj.Geod(ellps="WGS84").inv(-45, -27.5, -45, -26.5): 110,803.5 m); the frame is conformal, k < 1 towards the equator.
    north = frame.to_xy(np.array([[-45.0, -26.5]]))
    assert frame.ground_length(np.zeros((1, 2)), north)[0] == pytest.approx(110_803.5, rel=1e-5)
    assert north[0, 1] < 110_803.5
