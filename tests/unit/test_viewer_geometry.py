"""The viewer's pure builders (map frame, colours, meshes, formats, tables, charts) against truths checkable by hand (no browser, no server)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from app.domain.fields.projection import GeoFrame
from frontend import charts, colors, formats, mapframe, meshes, tables

BOUNDS = {"x_min": 0.0, "x_max": 120.0, "y_min": 0.0, "y_max": 100.0}


def grid_json(u: float, v: float, nx: int = 25, ny: int = 21, land: np.ndarray | None = None, v_fm: float | None = None) -> dict:
    """A ``/grid`` answer over BOUNDS with a uniform current; land cells carry null like the API may."""
    mask = np.zeros((ny, nx), bool) if land is None else land
    uu = [[None if mask[j, i] else u for i in range(nx)] for j in range(ny)]
    vv = [[None if mask[j, i] else v for i in range(nx)] for j in range(ny)]
    return {
        "bounds": BOUNDS,
        "x": np.linspace(0, 120, nx).tolist(),
        "y": np.linspace(0, 100, ny).tolist(),
        "u": uu,
        "v": vv,
        "land": mask.tolist(),
        "v_fm": float(np.hypot(u, v)) if v_fm is None else v_fm,
    }


def test_map_frame_round_trip_and_scale() -> None:
    paper = mapframe.MapFrame.from_bounds(BOUNDS)
    assert paper.scale == 1.0 and paper.scene_size == (120.0, 100.0)
    region = mapframe.MapFrame.from_bounds({"x_min": -5e5, "x_max": 5e5, "y_min": -2.5e5, "y_max": 2.5e5})
    assert region.scene_size == pytest.approx((120.0, 60.0))
    pts = np.array([[-5e5, -2.5e5], [1234.5, -999.0]])
    assert region.to_scene(pts)[0] == pytest.approx([0.0, 0.0])
    assert region.to_map(region.to_scene(pts)) == pytest.approx(pts)


def test_grid_from_json_turns_land_into_nan() -> None:
    land = np.zeros((21, 25), bool)
    land[3:6, 4:9] = True
    body = grid_json(0.5, 0.0, land=land)
    body["u"][0][0] = 0.0  # a land cell sent as 0 instead of null is still land
    body["land"][0][0] = True
    grid = mapframe.FieldGrid.from_json(body)
    assert np.isnan(grid.u[3:6, 4:9]).all() and np.isnan(grid.u[0, 0])
    assert np.isnan(grid.speed).sum() == land.sum() + 1
    assert grid.v_fm == 0.5


def test_grid_request_shape_keeps_cells_square() -> None:
    assert mapframe.grid_request_shape(BOUNDS) == (240, 200)
    assert mapframe.grid_request_shape({"x_min": 0, "x_max": 1e6, "y_min": 0, "y_max": 5e5}, 120) == (120, 60)


def test_speed_image_colours_rows_south_first_and_paints_land() -> None:
    x, y = np.linspace(0, 120, 13), np.linspace(0, 100, 11)
    u = np.tile(y[:, None] / 100.0, (1, x.size))  # speed grows northwards, 0 .. 1 m/s
    u[5, 6] = np.nan
    grid = mapframe.FieldGrid(x, y, u, np.zeros_like(u), v_fm=1.0, bounds=BOUNDS)
    img = colors.speed_image(grid)
    assert img.shape == (11, 13, 4) and img.dtype == np.uint8 and (img[..., 3] == 255).all()
    assert tuple(img[0, 0, :3]) == tuple(colors.colormap_rgb(0.0))  # row 0 is the south edge: slowest
    assert tuple(img[-1, 0, :3]) == tuple(colors.colormap_rgb(1.0))  # viridis yellow at V_fm
    assert tuple(img[5, 6, :3]) == colors.LAND_RGB
    assert img[-1, 0, 0] > 200 and img[0, 0, 2] > img[0, 0, 1]  # yellow north, purple south


def test_colorbar_html_has_gradient_and_ticks() -> None:
    bar = tables.colorbar_html(0.8)
    assert "linear-gradient" in bar and "m/s" in bar
    for tick in ("0", "0.2", "0.4", "0.6", "0.8"):
        assert f">{tick}</span>" in bar


@pytest.mark.parametrize(
    ("lo", "hi", "expected"), [(0, 120, [0, 25, 50, 75, 100]), (0, 100, [0, 20, 40, 60, 80, 100]), (-44.3, -40.1, [-44, -43, -42, -41])]
)
def test_nice_ticks(lo: float, hi: float, expected: list[float]) -> None:
    assert charts.nice_ticks(lo, hi) == pytest.approx(expected)


def test_arrows_in_a_uniform_current_point_downstream_with_length_by_speed() -> None:
    grid = mapframe.FieldGrid.from_json(grid_json(0.0, 0.5, v_fm=1.0))  # northward at half of V_fm
    frame = mapframe.MapFrame.from_bounds(BOUNDS)
    seg, rgb = meshes.arrow_segments(grid, frame, spacing_m=10.0)
    n_arrows = 12 * 10
    assert seg.shape == (3 * n_arrows, 2, 3) and rgb.shape == seg.shape and seg.dtype == np.float32
    shafts = seg[:n_arrows]
    d = shafts[:, 1, :2] - shafts[:, 0, :2]
    assert np.allclose(d[:, 0], 0.0, atol=1e-5) and np.allclose(d[:, 1], 0.9 * 10.0 * 0.5, atol=1e-4)
    assert np.allclose((shafts[:, 0, :2] + shafts[:, 1, :2]) / 2 % 10.0, 5.0, atol=1e-4)  # centred on the lattice
    barbs = seg[n_arrows:]
    assert np.allclose(barbs[:, 0, :2], np.tile(shafts[:, 1, :2], (2, 1)))  # barbs start at the tip
    assert (barbs[:, 1, 1] < barbs[:, 0, 1]).all()  # and point back upstream


def test_arrow_density_follows_spacing_skips_land_and_is_capped() -> None:
    land = np.zeros((21, 25), bool)
    land[:, :12] = True  # the western half is land
    grid = mapframe.FieldGrid.from_json(grid_json(1.0, 0.0, land=land))
    frame = mapframe.MapFrame.from_bounds(BOUNDS)
    coarse, _ = meshes.arrow_segments(grid, frame, 20.0)
    fine, _ = meshes.arrow_segments(grid, frame, 5.0)
    assert len(fine) > 10 * len(coarse)
    assert (coarse[:, :, 0].min(axis=1) > 50.0).all()  # no arrow over land
    capped, _ = meshes.arrow_segments(grid, frame, 0.1, max_arrows=500)
    assert len(capped) // 3 <= 500
    assert meshes.arrow_spacing(120.0, 30) == 4.0
    assert mapframe.visible_span(100.0, np.deg2rad(90.0)) == pytest.approx(200.0)


def polygon_area(p: np.ndarray) -> float:
    return 0.5 * abs(float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])))


def triangle_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = (verts[faces[:, k], :2].astype(np.float64) for k in range(3))
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


@pytest.mark.parametrize("clockwise", [False, True])
def test_ear_clipping_covers_a_concave_polygon_exactly(clockwise: bool) -> None:
    l_shape = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], float)
    if clockwise:
        l_shape = l_shape[::-1]
    faces = meshes.triangulate_polygon(l_shape)
    assert faces.shape == (4, 3)
    areas = triangle_areas(np.column_stack([l_shape, np.zeros(6)]), faces)
    assert (areas > 0).all()  # counter-clockwise, none flipped
    assert areas.sum() == pytest.approx(polygon_area(l_shape))  # = 6: the notch is not filled


def test_obstacle_mesh_flat_and_extruded() -> None:
    frame = mapframe.MapFrame.from_bounds(BOUNDS)
    square = [[10, 10], [20, 10], [20, 20], [10, 20], [10, 10]]  # closed ring, as GeoJSON writes it
    v_flat, f_flat = meshes.obstacles_mesh([square], frame)
    assert f_flat.shape == (2, 3) and np.allclose(v_flat[:, 2], 0.01)
    v3, f3 = meshes.obstacles_mesh([square, [[50, 50], [60, 50], [55, 60]]], frame, height=5.0)
    assert len(f3) == (2 + 2 * 4) + (1 + 2 * 3)  # caps plus two triangles per wall
    assert v3[:, 2].min() == pytest.approx(0.01) and v3[:, 2].max() == pytest.approx(5.01)
    assert f3.max() < len(v3)


def test_land_mesh_merges_rows_and_walls_the_coast() -> None:
    land = np.zeros((21, 25), bool)
    land[4:6, 10:13] = True  # a 3 x 2 block of 5 m cells
    grid = mapframe.FieldGrid.from_json(grid_json(1.0, 0.0, land=land))
    frame = mapframe.MapFrame.from_bounds(BOUNDS)
    verts, faces = meshes.land_mesh(grid, frame)
    assert len(faces) == 2 * 2  # one quad per row run
    assert triangle_areas(verts, faces).sum() == pytest.approx(15.0 * 10.0)
    _v3, f3 = meshes.land_mesh(grid, frame, height=3.0)
    assert len(f3) == 4 + 2 * (3 + 3 + 2 + 2)  # tops plus one wall per coast cell edge
    assert meshes.land_mesh(mapframe.FieldGrid.from_json(grid_json(1.0, 0.0)), frame)[1].shape == (0, 3)


def test_route_segments_chain_the_points() -> None:
    pts = np.array([[0, 0], [1, 0], [1, 2]], float)
    seg = meshes.route_segments(pts, z=0.1)
    assert seg.shape == (2, 2, 3)
    assert np.allclose(seg[0, 1], seg[1, 0]) and np.allclose(seg[:, :, 2], 0.1)
    lifted = meshes.route_segments(pts, heights=[0.0, 1.0, 3.0], z=0.1)
    assert lifted[1, 1, 2] == pytest.approx(3.1)


def test_route_colours_are_distinct_and_stable() -> None:
    keys = [(a, r) for a in ("sarsa", "qlearning", "dqn", "dueling_dqn") for r in ("energy", "lan")]
    colours = {colors.route_color(a, r) for a, r in keys}
    assert len(colours) == len(keys) and colors.PLANNER_RGB not in colours
    assert colors.route_color("planner", "energy") == colors.PLANNER_RGB
    assert colors.route_color("ppo", "energy") == colors.route_color("ppo", "energy")


def test_axis_labels_in_meters_and_lon_lat() -> None:
    labels = formats.axis_labels(BOUNDS, None)
    assert ((50.0, 0.0), "50 m") in labels and ((0.0, 40.0), "40 m") in labels
    frame = GeoFrame(lon0=-42.0, lat0=-24.0)
    (x0, y0), (x1, y1) = frame.to_xy(np.array([[-45.0, -26.5], [-39.0, -21.5]]))
    bounds = {"x_min": x0, "x_max": x1, "y_min": y0, "y_max": y1}
    # /grid's lon and lat of the lattice, as the API computes them (the viewer has no projection of its own)
    xs, ys = np.linspace(x0, x1, 31), np.linspace(y0, y1, 26)
    lon = frame.to_lonlat(np.column_stack([xs, np.zeros_like(xs)]))[:, 0]
    lat = frame.to_lonlat(np.column_stack([np.zeros_like(ys), ys]))[:, 1]
    nan = np.zeros((26, 31))
    grid = mapframe.FieldGrid(xs, ys, nan, nan, v_fm=1.0, bounds=bounds, lon=lon, lat=lat)
    geo_labels = dict((text, pos) for pos, text in formats.axis_labels(bounds, grid))
    assert {"44°W", "42°W", "40°W", "26°S", "22°S"} <= set(geo_labels)
    assert geo_labels["42°W"][0] == pytest.approx(0.0, abs=1e-6)  # the frame's centre meridian is x = 0
    # Latitude is not linear in the conformal frame's y: between the 26 samples it is within metres.
    assert geo_labels["24°S"][1] == pytest.approx(0.0, abs=10.0)


def test_points_read_in_lon_lat_or_metres_with_sensible_digits() -> None:
    assert formats.format_point((165712.3456, -225401.9)) == "165.71 km, -225.4 km"
    assert formats.format_point((12.345678, 80.0)) == "12.35 m, 80 m"
    frame = GeoFrame(lon0=-42.0, lat0=-24.0)
    xs, ys = np.linspace(-3e5, 3e5, 241), np.linspace(-2e5, 2e5, 161)  # as /grid samples a field: 240 cells along the longer side
    lon = frame.to_lonlat(np.column_stack([xs, np.zeros_like(xs)]))[:, 0]
    lat = frame.to_lonlat(np.column_stack([np.zeros_like(ys), ys]))[:, 1]
    grid = mapframe.FieldGrid(xs, ys, np.zeros((161, 241)), np.zeros((161, 241)), v_fm=1.0, bounds=BOUNDS, lon=lon, lat=lat)
    (want,) = frame.to_lonlat(np.array([[1e5, -5e4]]))
    assert formats.format_point((1e5, -5e4), grid) == f"{abs(want[0]):.4f}°W, {abs(want[1]):.4f}°S"


def test_route_table_lists_every_metric() -> None:
    rows = [
        tables.RouteRow("qlearning/energy s0", "10 m, 20 m", "0 s", "2.5 min", 123.4, 150.0, 141.0, 47, True, 1.12),
        tables.RouteRow("planner", "10 m, 20 m", "2016-09-14 12:00", "2016-09-17 12:00", 123456.4, 3 * 86400.0, 2.5e5, 40, True, 1.0),
    ]
    table = tables.route_table_html(rows)
    header, first, second = table.split("<tr>")[1:]
    heads = re.findall(r'<th title="([^"]*)"[^>]*>([^<]*)</th>', header)
    assert [h for _, h in heads] == ["route", "start", "dep.", "arr.", "effort (m²/s)", "time", "dist.", "steps", "reached", "effort ratio"]
    tips = dict((h, tip) for tip, h in heads)  # the short headers say in full what they are, with units
    assert "departure" in tips["dep."] and "UTC" in tips["dep."] and "arrival" in tips["arr."] and "distance sailed" in tips["dist."]
    cells = lambda row: [re.sub("<[^>]+>", "", c.split(">", 1)[1]) for c in row.split("</td>")[:-1]]  # noqa: E731
    assert cells(first)[2:] == ["0 s", "2.5 min", "123.4", "2.5 min", "141 m", "47", "yes", "1.120"]
    # UTC times lose their year in the cell (kept in its tooltip); a 6-digit effort reads as a whole number.
    assert cells(second)[2:5] == ["09-14 12:00", "09-17 12:00", "123456"] and cells(second)[5:7] == ["3 d", "250 km"]
    assert 'title="2016-09-14 12:00 UTC"' in second and 'title="2016-09-17 12:00 UTC"' in second
    assert "click" in tables.route_table_html([])


def test_legend_lists_labels_with_colours() -> None:
    legend = tables.legend_html([("qlearning/energy", (230, 57, 70)), ("planner <ref>", (255, 255, 255))])
    assert "rgb(230,57,70)" in legend and "planner &lt;ref&gt;" in legend


def test_the_shared_episode_axis_has_no_nan_for_any_curve() -> None:
    # the API's curves start at episode 1; an axis from 0 gave every series a leading NaN (a blank chart)
    axis = charts.shared_episode_axis([[1, 50, 100], [1, 80]])
    assert axis[0] == 1 and axis[-1] == 80
    assert np.isfinite(charts.resample_curve([1, 50, 100], [0.0, 1.0, 2.0], axis)).all()
    assert charts.shared_episode_axis([]).shape == (1,)


def test_curves_on_a_shared_axis_and_seed_bands() -> None:
    axis = np.array([0.0, 5.0, 10.0, 15.0])
    short = charts.resample_curve([0, 10], [0.0, 10.0], axis)
    assert short[:3] == pytest.approx([0.0, 5.0, 10.0]) and np.isnan(short[3])
    mean, lo, hi = charts.seed_band([np.array([1.0, 2.0, np.nan]), np.array([3.0, 6.0, 5.0])])
    assert mean == pytest.approx([2.0, 4.0, 5.0])
    assert hi - mean == pytest.approx([1.0, 2.0, 0.0])
    assert lo == pytest.approx(2 * mean - hi)


def test_top_down_pose_looks_straight_down_with_north_up() -> None:
    frame = mapframe.MapFrame.from_bounds(BOUNDS)
    (px, py, pz), look, fov = mapframe.top_down_pose(frame)
    assert look == (60.0, 50.0, 0.0) and px == 60.0
    assert 0 < 50.0 - py < 0.02 * pz  # a hair south of the nadir: screen-up is +y
    half_view = pz * np.tan(fov / 2)
    assert half_view > 50.0  # the whole height fits
    pos3, _, _ = mapframe.perspective_pose(frame)
    assert pos3[1] < 0 < pos3[2]
    # With the departure chart 40 units south of the map, the view is centred on both and fits both.
    (_, _, pz), look, fov = mapframe.top_down_pose(frame, below=40.0)
    assert look == (60.0, 30.0, 0.0) and pz * np.tan(fov / 2) > 70.0
