"""NetCDF import: every file layout users have, onto the metric frame, against the analytic truth."""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.domain.errors import InvalidInput
from app.domain.experiments import load_scenario
from app.domain.fields.netcdf import open_current_file
from app.domain.geo import BBox
from tests.unit.currents_files import DEPTHS, STEP, truth, write_currents

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data" / "cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"
REPO = Path(__file__).resolve().parents[2]
BOX = [-45.5, -27.5, -44.5, -27.0]


def _node_lonlat(field) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """lon/lat (ny, nx) of the metric grid's nodes, through the field's own frame."""
    gx, gy = np.meshgrid(field.x, field.y)
    lonlat = field.geo.to_lonlat(np.column_stack([gx.ravel(), gy.ravel()]))
    return lonlat[:, 0].reshape(gx.shape), lonlat[:, 1].reshape(gx.shape)


def _assert_truth(field, level: int = 0, step: int = 0) -> None:  # type: ignore[no-untyped-def]
    lon, lat = _node_lonlat(field)
    u, v = truth(lon, lat, level, step)
    water = ~field.land_mask
    np.testing.assert_allclose(field.u[0][water], u[water], atol=2e-3)
    np.testing.assert_allclose(field.v[0][water], v[water], atol=2e-3)


def test_subset_output_surface_nearest_time_and_exact_box(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "subset.nc", land=[(-45.0, -27.25)])
    field, meta = open_current_file(path, BOX, "2024-03-01T11:20:00Z")
    assert meta.time == datetime(2024, 3, 1, 11)
    assert meta.depth == pytest.approx(DEPTHS[0], abs=1e-6)
    assert meta.variables == ("uo", "vo")
    # The workspace is the requested box in the frame about its centre.
    b, geo = field.bounds, field.geo
    assert geo is not None
    corners = geo.to_lonlat(np.array([[b.x_min, b.y_min], [b.x_max, b.y_max]]))
    np.testing.assert_allclose(corners, [[-45.5, -27.5], [-44.5, -27.0]], atol=1e-9)
    assert field.u.shape[1:] == meta.shape == (7, 13)
    _assert_truth(field, level=0, step=1)
    # The one land node is land after regridding, and only it.
    assert field.land_mask.sum() == 1
    assert field.is_land(geo.to_xy(np.array([[-45.0, -27.25]])))[0]
    assert meta.land_fraction == pytest.approx(1 / 91)


def test_nearest_depth_level(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "levels.nc")
    field, meta = open_current_file(path, BOX, "2024-03-01T12:00", depth=4.9)
    assert meta.depth == pytest.approx(5.078224, abs=1e-5)
    _assert_truth(field, level=4, step=2)


def test_packed_motu_file_with_lat_lon_names_0_360_and_descending_latitude(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "motu.nc", names=("lat", "lon"), lon360=True, descending_lat=True, packed=True, land=[(-45.0, -27.25)])
    field, meta = open_current_file(path, BOX, "2024-03-01T10:00")
    assert meta.time == datetime(2024, 3, 1, 10)
    assert meta.data_extent.lon_min == pytest.approx(-45.5, abs=1e-4)
    # Packing quantises to 6e-4 m/s; orientation errors would be ~0.1 m/s.
    _assert_truth(field, level=0, step=0)
    assert field.geo is not None and field.is_land(field.geo.to_xy(np.array([[-45.0, -27.25]])))[0]


def test_box_given_in_0_360_matches_the_same_box_in_minus_180_180(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "a.nc", lon360=True)
    east, _ = open_current_file(path, [314.5, -27.5, 315.5, -27.0], "2024-03-01T10:00")
    west, _ = open_current_file(path, BOX, "2024-03-01T10:00")
    np.testing.assert_array_equal(east.u, west.u)


def test_no_depth_and_no_time_dimension(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "flat.nc", depths=None, time_dim=False, fill="nan")
    field, meta = open_current_file(path, BOX, "2030-01-01T00:00")
    assert meta.depth is None and meta.time is None
    _assert_truth(field)


def test_undeclared_fill_value_is_land(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "raw.nc", fill="undeclared", land=[(-45.0, -27.25)], times=("2024-03-01T10:00",))
    field, meta = open_current_file(path, BOX)
    assert field.land_mask.sum() == 1
    assert meta.max_speed < 2.0


def test_box_off_the_grid_keeps_the_native_nodes_around_it(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "off.nc", times=("2024-03-01T10:00",))
    box = [-45.43, -27.41, -44.61, -27.02]
    field, meta = open_current_file(path, box)
    # The native nodes covering the box, one beyond each side (no resampling); the workspace is the box.
    lon_nodes = math.ceil((box[2] + 46.0) / STEP) - math.floor((box[0] + 46.0) / STEP) + 1
    assert meta.shape[1] == lon_nodes == meta.native_shape[1]
    corners = field.geo.to_lonlat(np.array([[field.bounds.x_min, field.bounds.y_min], [field.bounds.x_max, field.bounds.y_max]]))
    assert np.allclose(corners, [box[:2], box[2:]], atol=1e-9)
    # Bilinear interpolation reproduces the linear truth between native nodes.
    _assert_truth(field)
    dx, dy = field.spacing
    assert dx == pytest.approx(STEP * np.deg2rad(1) * 6_371_008.8 * np.cos(np.deg2rad(-27.215)), rel=0.05)
    assert dy == pytest.approx(STEP * np.deg2rad(1) * 6_371_008.8, rel=0.1)  # 0.39 deg in 5 cells, not 4.68


def test_coast_water_keeps_its_flow(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "coast.nc", land_west_of=-45.0, times=("2024-03-01T10:00",))
    field, meta = open_current_file(path, [-45.3, -27.5, -44.7, -27.0])
    lon, _ = _node_lonlat(field)
    assert np.all(field.land_mask == (lon < -45.0 - STEP / 2))
    assert 0.3 < meta.land_fraction < 0.6
    # Water next to land is not dragged toward zero by the NaN corners.
    first_water = field.u[0][:, np.argmax(~field.land_mask[0])]
    assert np.all(np.isfinite(first_water)) and np.all(first_water > 0.25)


def test_upload_bytes_equal_the_file(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "up.nc", packed=True)
    from_path, _ = open_current_file(path, BOX, "2024-03-01T12:00")
    from_bytes, meta = open_current_file(path.read_bytes(), BOX, "2024-03-01T12:00")
    np.testing.assert_array_equal(from_path.u, from_bytes.u)
    assert meta.source == "upload"


@pytest.mark.parametrize(
    ("box", "time", "depth", "max_cells", "field"),
    [
        ([-50.0, -27.5, -49.0, -27.0], "2024-03-01T12:00", None, 250_000, "bbox"),
        (BOX, "2024-03-09T12:00", None, 250_000, "time"),
        (BOX, None, None, 250_000, "time"),
        (BOX, "2024-03-01T12:00", -1.0, 250_000, "depth"),
        (BOX, "2024-03-01T12:00", None, 50, "bbox"),
        (BOX, "yesterday", None, 250_000, "time"),
        ([-44.0, -27.5, -45.0, -27.0], "2024-03-01T12:00", None, 250_000, "bbox"),
    ],
)
def test_unusable_requests_name_the_field(tmp_path: Path, box: list[float], time: str | None, depth: float | None, max_cells: int, field: str) -> None:
    path = write_currents(tmp_path / "f.nc")
    with pytest.raises(InvalidInput) as err:
        open_current_file(path, box, time, depth, max_cells)
    assert err.value.field == field


def test_cap_refusal_names_the_settings_that_lift_it(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "f.nc")
    with pytest.raises(InvalidInput) as err:
        open_current_file(path, BOX, "2024-03-01T12:00", None, 50)
    for setting in ("FLOWROUTE_MAX_FIELD_CELLS", "field.max_cells", "--max-cells"):
        assert setting in err.value.reason


def test_all_land_region_is_refused(tmp_path: Path) -> None:
    path = write_currents(tmp_path / "land.nc", land_west_of=-44.0)
    with pytest.raises(InvalidInput, match="all land") as err:
        open_current_file(path, BOX, "2024-03-01T12:00")
    assert err.value.field == "bbox"


def test_not_a_netcdf_file(tmp_path: Path) -> None:
    bogus = tmp_path / "x.nc"
    bogus.write_text("hello")
    for source in (bogus, b"hello"):
        with pytest.raises(InvalidInput) as err:
            open_current_file(source, BOX)
        assert err.value.field == "file"


def test_scenario_with_a_netcdf_field(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    write_currents(tmp_path / "data" / "cur.nc", land_west_of=-45.3)
    frame = BBox(*BOX).frame
    goal = frame.to_xy(np.array([[-44.6, -27.1]]))[0].tolist()
    start = frame.to_xy(np.array([[-45.1, -27.4]]))[0].tolist()
    doc = {"name": "real", "field": {"netcdf": "data/cur.nc", "bbox": BOX, "time": "2024-03-01T12:00Z"}, "goal": goal, "starts": [start]}
    (tmp_path / "s.json").write_text(json.dumps(doc))
    scenario = load_scenario(tmp_path / "s.json")
    assert scenario.flow.geo is not None  # type: ignore[attr-defined]
    assert scenario.world.obstacles.is_blocked(frame.to_xy(np.array([[-45.45, -27.25]])))[0]
    doc["field"]["bbox"] = [-60, -27.5, -59, -27]  # type: ignore[index]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(InvalidInput) as err:
        load_scenario(tmp_path / "bad.json")
    assert err.value.field == "scenario.field.bbox"
    doc["field"] = {"netcdf": "data/missing.nc", "bbox": BOX}
    (tmp_path / "missing.json").write_text(json.dumps(doc))
    with pytest.raises(InvalidInput) as err:
        load_scenario(tmp_path / "missing.json")
    assert err.value.field == "scenario.field.netcdf"


def test_cli_field_import_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_currents(tmp_path / "c.nc")
    assert main(["field", "import", str(path), "--bbox=-45.5,-27.5,-44.5,-27", "--time", "2024-03-01T12:00", "--json"]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["shape"] == [7, 13] and meta["time"] == "2024-03-01T12:00:00Z" and meta["bbox"] == BOX
    assert main(["field", "import", str(path), "--bbox=-45.5,-27.5,-44.5,-27"]) == 2
    assert "time" in capsys.readouterr().err


@pytest.mark.skipif(not SHARED.is_file(), reason="the shared CMEMS file is not present")
def test_shared_glorys_file() -> None:
    field, meta = open_current_file(SHARED, [-50, -30, -40, -25], "2016-09-15T12:00")
    assert meta.shape == (61, 121) and meta.native_shape == (61, 121)
    assert meta.time == datetime(2016, 9, 15, 12)
    assert meta.depth == pytest.approx(0.494025, abs=1e-5)
    assert meta.dataset_id == "cmems_mod_glo_phy_my_0.083_P1D-m"
    assert meta.attributes["source"] == "MERCATOR GLORYS12V1"
    assert meta.land_fraction == pytest.approx(0.117, abs=0.002)
    # The native nodes' peak (1.605 m/s): the field keeps the data's rows (a copy resampled onto rows even in
    # Mercator northing fell up to a third of a row between them and interpolated this peak down to 1.506).
    assert meta.max_speed == pytest.approx(1.605, abs=0.002)
    # Land sits in the west (the Brazilian coast), open ocean in the east.
    assert field.land_mask[:, 0].mean() > 0.5 and field.land_mask[:, -1].sum() == 0


@pytest.mark.skipif(not SHARED.is_file(), reason="the shared CMEMS file is not present")
def test_exp5_scenario_loads_with_starts_in_open_water() -> None:
    scenario = load_scenario(REPO / "scenarios" / "exp5-santos.json")
    assert scenario.starts.shape == (4, 2)
    assert not scenario.world.obstacles.is_blocked(scenario.starts).any()
