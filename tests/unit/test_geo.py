"""Geography helpers: boxes, lon/lat <-> metres, GeoJSON obstacles, lon/lat on routes and scenarios."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.domain.errors import InvalidInput
from app.domain.fields import GriddedField
from app.domain.geo import BBox, geojson_obstacles, lonlat_to_xy, parse_bbox, resolve_geographic_keys, xy_to_lonlat
from app.domain.navigation.paths import PathResult
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import Legs, World
from app.domain.routes import build_route

SQUARE = [[-45.2, -27.2], [-45.0, -27.2], [-45.0, -27.0], [-45.2, -27.0], [-45.2, -27.2]]


def test_parse_bbox_forms_and_errors() -> None:
    assert parse_bbox("-50,-30,-40,-25") == BBox(-50, -30, -40, -25)
    assert parse_bbox([310, -30, 320, -25]) == BBox(-50, -30, -40, -25)
    for bad in ([-40, -30, -50, -25], [170, 0, 190, 5], [-50, -25, -40, -30], [-50, -30, -40], "a,b,c,d", [-50, -30, float("nan"), -25], [-50, -91, -40, 0]):
        with pytest.raises(InvalidInput) as err:
            parse_bbox(bad, "request.bbox")
        assert err.value.field.startswith("request.bbox")


def test_lonlat_round_trip_and_scale() -> None:
    frame = BBox(-50, -30, -40, -25).frame
    assert (frame.lon0, frame.lat0) == (-45.0, -27.5)
    xy = lonlat_to_xy(frame, [[-45.0, -27.5], [-44.0, -27.5], [-45.0, -26.5], [315.0, -27.5]], "starts", many=True)
    np.testing.assert_allclose(xy[0], [0, 0], atol=1e-9)
    # A degree east along the centre parallel and a degree north of the centre: their WGS84 geodesic lengths
    # (pyproj.Geod(ellps="WGS84").inv: 98,811.9 m and 110,803.5 m), the frame being true to scale at its centre.
    assert xy[1, 0] == pytest.approx(98_811.9, rel=1e-5)  # the parallel's arc, 0.2 m longer than the geodesic
    assert frame.ground_length(xy[0], xy[2])[0] == pytest.approx(110_803.5, rel=1e-5)
    np.testing.assert_allclose(xy[3], xy[0], atol=1e-6)  # 315 E is 45 W
    back = xy_to_lonlat(frame, xy)
    np.testing.assert_allclose(back[:3], [[-45.0, -27.5], [-44.0, -27.5], [-45.0, -26.5]], atol=1e-9)
    for bad, field in (([-45.0, 95.0], "goal"), ([-45.0], "goal"), (["x", 1.0], "goal")):
        with pytest.raises(InvalidInput) as err:
            lonlat_to_xy(frame, bad, "goal")
        assert err.value.field == field
    with pytest.raises(InvalidInput) as err:
        lonlat_to_xy(frame, [[-45, -27], [-45]], "starts", many=True)
    assert err.value.field == "starts[1]"


@pytest.mark.parametrize(
    ("geojson", "count"),
    [
        ({"type": "Polygon", "coordinates": [SQUARE]}, 1),
        ({"type": "MultiPolygon", "coordinates": [[SQUARE], [[[p[0] + 0.5, p[1]] for p in SQUARE]]]}, 2),
        ({"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [SQUARE]}}, 1),
        ({"type": "Feature", "properties": {}, "geometry": None}, 0),
        ({"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [SQUARE]}}] * 3}, 3),
    ],
)
def test_geojson_kinds(geojson: dict[str, Any], count: int) -> None:
    frame = BBox(-46, -28, -44, -26).frame
    polygons = geojson_obstacles(geojson, frame)
    assert len(polygons) == count
    if count:
        expected = frame.to_xy(np.array(SQUARE[:-1]))
        np.testing.assert_allclose(polygons[0], expected)


@pytest.mark.parametrize(
    ("geojson", "field"),
    [
        ({"type": "Polygon", "coordinates": [SQUARE[:-1]]}, "obstacles.coordinates[0]"),
        ({"type": "Polygon", "coordinates": [SQUARE, SQUARE]}, "obstacles.coordinates[1]"),
        ({"type": "Point", "coordinates": [-45, -27]}, "obstacles.type"),
        ({"type": "Polygon", "coordinates": [[[-45.2, -27.2], [-45.0, -27.0], [-45.0, -27.2], [-45.2, -27.0], [-45.2, -27.2]]]}, "obstacles.coordinates[0]"),
        ({"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [[[-45, -27], [-45, 99], [-44, -27], [-45, -27]]]}}]},
         "obstacles.features[0].geometry.coordinates[0][1]"),
        ({"type": "FeatureCollection", "features": [{"type": "Polygon"}]}, "obstacles.features[0]"),
        ([1, 2], "obstacles"),
    ],
)
def test_malformed_geojson_names_the_field(geojson: Any, field: str) -> None:
    with pytest.raises(InvalidInput) as err:
        geojson_obstacles(geojson, BBox(-46, -28, -44, -26).frame)
    assert err.value.field == field


def _geo_field(box: BBox) -> GriddedField:
    frame = box.frame
    corner = frame.to_xy(np.array([[box.lon_min, box.lat_min], [box.lon_max, box.lat_max]]))
    x = np.linspace(corner[0, 0], corner[1, 0], 25)
    y = np.linspace(corner[0, 1], corner[1, 1], 25)
    return GriddedField(x, y, np.full((25, 25), 0.2), np.zeros((25, 25)), geo=frame)


def test_geojson_obstacle_blocks_in_the_world() -> None:
    box = BBox(-46, -28, -44, -26)
    field = _geo_field(box)
    polygons = geojson_obstacles({"type": "Polygon", "coordinates": [SQUARE]}, box.frame)
    goal = tuple(box.frame.to_xy(np.array([[-44.5, -26.5]]))[0])
    world = World(field, goal, Vessel(step_length=5_000.0), polygons)  # type: ignore[arg-type]
    inside = box.frame.to_xy(np.array([[-45.1, -27.1]]))[0]
    with pytest.raises(InvalidInput, match="obstacle"):
        world.check_free("start", inside)
    world.check_free("start", box.frame.to_xy(np.array([[-45.5, -27.5]]))[0])


def test_route_values_carry_lonlat_only_on_geographic_fields() -> None:
    box = BBox(-46, -28, -44, -26)
    field = _geo_field(box)
    points = box.frame.to_xy(np.array([[-45.5, -27.5], [-45.0, -27.0]]))
    legs = Legs(np.array([1.0]), np.array([0.0, 1.0]), np.array([0.0]))
    path = PathResult((float(points[0, 0]), float(points[0, 1])), True, 1, 1.0, 1.0, 1.0, points, legs=legs)
    d = build_route(path, World(field, tuple(points[1]), Vessel(step_length=5_000.0))).public  # type: ignore[arg-type]
    np.testing.assert_allclose(d["lonlat"], [[-45.5, -27.5], [-45.0, -27.0]], atol=1e-6)
    np.testing.assert_allclose(d["start_lonlat"], [-45.5, -27.5], atol=1e-6)
    metric = GriddedField(np.arange(3.0), np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 3)))
    plain = PathResult((0.0, 0.0), True, 0, 0.0, 0.0, 0.0, np.zeros((1, 2)))
    assert "lonlat" not in build_route(plain, World(metric, (1.0, 1.0), Vessel(step_length=0.5))).public


def test_resolve_geographic_keys() -> None:
    doc: dict[str, Any] = {
        "field": {"netcdf": "x.nc", "bbox": [-46, -28, -44, -26]},
        "goal_lonlat": [-44.5, -26.5],
        "starts_lonlat": [[-45.5, -27.5]],
        "obstacles_geojson": {"type": "Polygon", "coordinates": [SQUARE]},
        "obstacles": [[[0, 0], [1000, 0], [0, 1000]]],
    }
    out = resolve_geographic_keys(doc)
    frame = BBox(-46, -28, -44, -26).frame
    np.testing.assert_allclose(out["goal"], frame.to_xy(np.array([[-44.5, -26.5]]))[0])
    np.testing.assert_allclose(out["starts"], frame.to_xy(np.array([[-45.5, -27.5]])))
    assert len(out["obstacles"]) == 2 and "goal_lonlat" not in out and "goal_lonlat" in doc
    plain = {"goal": [1, 2]}
    assert resolve_geographic_keys(plain) is plain
    with pytest.raises(InvalidInput) as err:
        resolve_geographic_keys({**doc, "goal": [0, 0]})
    assert err.value.field == "scenario.goal_lonlat"
    with pytest.raises(InvalidInput) as err:
        resolve_geographic_keys({"goal_lonlat": [-45, -27], "bounds": {}})
    assert err.value.field == "scenario.field.bbox"


def test_one_adapter_wraps_clips_and_refuses_outside() -> None:
    from app.domain.fields.base import Bounds
    from app.domain.geo import parse_obstacles

    box = BBox(-46, -28, -44, -26)
    frame = box.frame
    island = [[p[0] + 360.0, p[1]] for p in SQUARE]  # 0-360 longitudes
    (wrapped,) = parse_obstacles({"type": "Polygon", "coordinates": [island]}, frame)
    np.testing.assert_allclose(wrapped, frame.to_xy(np.array(SQUARE[:-1])), atol=1e-6)

    bounds = Bounds(0, 100, 0, 100)
    (clipped,) = parse_obstacles([[[-1e9, 40], [1e9, 40], [1e9, 60], [-1e9, 60]]], None, bounds)
    assert np.abs(clipped).max() <= 101
    with pytest.raises(InvalidInput) as err:
        parse_obstacles([[[0, 0], [1, 0], [1, 1]], [[200, 200], [300, 200], [300, 300]]], None, bounds)
    assert err.value.field == "obstacles[1]"
    with pytest.raises(InvalidInput) as err:
        parse_obstacles({"type": "Polygon", "coordinates": [[[0, 0, 0, 0], [1, 0], [1, 1], [0, 0]]]}, None, bounds)
    assert err.value.field == "obstacles.coordinates[0][0]"
