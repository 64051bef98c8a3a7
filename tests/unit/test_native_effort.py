"""Issue 17 s5: the effort a route reports is the effort on the data as given (SPEC: the native grid).

The import used to resample the native lon/lat rows (and, on a box off the grid, the columns) onto
a grid even in the conformal frame, which smoothed the current's peaks: on this box a 0.5 m/s
glider's reported `timed` effort was 1.4 % above the effort on the native grid (0.8 % on the other
route; failed before the fix). The re-integration here is independent of the product's field code:
the file read with xarray, bilinear on its own lon/lat arrays (scipy), linear between snapshots,
ground velocity from WGS84 geodesics (pyproj), SPEC's effort (8 midpoint samples per leg,
``kappa * ||v_ground - v_flow||^2 * dt``) along the route's points at the vessel's ground speed.
"""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import xarray as xr
from pyproj import Geod
from scipy.interpolate import RegularGridInterpolator

from app.cli import main

GLORYS = Path(__file__).resolve().parents[3] / "shared" / "data" / "cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"
BOX = [-48.93, -27.96, -45.04, -25.07]
"""Off the 1/12 degree grid on every side (the old resampling shifted columns as well as rows)."""
GOAL, START = [-47.5, -25.5], [-46.0, -26.5]
DEPARTURE = "2016-09-14T12:00:00Z"


def native_effort(route: dict[str, Any], speed: float, path: Path = GLORYS) -> tuple[float, float]:
    """(effort, duration s) of a route's lon/lat points at ground ``speed`` from its departure, on the file's native grid."""
    ds = xr.open_dataset(path, engine="netcdf4")
    lon = ds["longitude"].values.astype(np.float64)
    lat = ds["latitude"].values.astype(np.float64)
    times = ds["time"].values.astype("datetime64[s]").astype(np.int64).astype(np.float64)
    uo = np.nan_to_num(ds["uo"].isel(depth=0).values.astype(np.float64))  # land is still water (a no-flow coast)
    vo = np.nan_to_num(ds["vo"].isel(depth=0).values.astype(np.float64))
    ds.close()
    geod = Geod(ellps="WGS84")
    p = np.asarray(route["lonlat"], dtype=np.float64)
    azimuth, _, length = geod.inv(p[:-1, 0], p[:-1, 1], p[1:, 0], p[1:, 1])
    dt = np.asarray(length) / speed
    clock = np.concatenate([[0.0], np.cumsum(dt)])
    s = (np.arange(8) + 0.5) / 8
    samples = p[:-1, None, :] + s[None, :, None] * (p[1:] - p[:-1])[:, None, :]  # (legs, 8, lon/lat)
    t0 = datetime.fromisoformat(route["departure"].replace("Z", "+00:00")).timestamp()
    t = np.clip(t0 + clock[:-1, None] + s[None, :] * dt[:, None], times[0], times[-1]).ravel()
    i = np.minimum(np.searchsorted(times, t, side="right") - 1, times.size - 2)
    w = (t - times[i]) / (times[i + 1] - times[i])
    points = samples.reshape(-1, 2)[:, ::-1]  # (lat, lon)
    flow = np.zeros((t.size, 2))
    for c, field in enumerate((uo, vo)):
        at = np.stack([RegularGridInterpolator((lat, lon), field[k])(points) for k in range(times.size)])
        flow[:, c] = at[i, np.arange(t.size)] * (1 - w) + at[i + 1, np.arange(t.size)] * w
    heading = np.deg2rad(np.asarray(azimuth))
    ground = speed * np.column_stack([np.sin(heading), np.cos(heading)])  # east, north
    thrust2 = np.sum((np.repeat(ground, 8, axis=0) - flow) ** 2, axis=1).reshape(-1, 8)
    return float(np.sum(thrust2.mean(axis=1) * dt)), float(clock[-1])


def scenario(speed: float, starts: list[list[float]]) -> dict[str, Any]:
    """The GLORYS box's scenario at ``speed`` from ``starts`` (lon/lat): the test's and bench/native_effort.py's."""
    return {
        "name": "native-effort",
        "field": {"netcdf": str(GLORYS), "bbox": BOX, "time": ["2016-09-14T12:00:00Z", "2016-09-16T12:00:00Z"]},
        "departure": DEPARTURE,
        "vessel": {"speed": speed},
        "goal_lonlat": GOAL,
        "starts_lonlat": starts,
    }


def timed_route(tmp_path: Path, speed: float, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    path = tmp_path / f"native-{speed}.json"
    path.write_text(json.dumps(scenario(speed, [START])))
    capsys.readouterr()
    assert main(["plan", str(path), "--strategy", "timed", "--json"]) == 0
    (route,) = json.loads(capsys.readouterr().out)["paths"]
    assert route["reached"]
    return dict(route)


@pytest.mark.skipif(not GLORYS.is_file(), reason="needs ../shared/data's GLORYS file")
@pytest.mark.parametrize("speed", [0.5, 2.0])
def test_timed_effort_is_the_effort_on_the_native_grid(tmp_path: Path, capsys: pytest.CaptureFixture[str], speed: float) -> None:
    route = timed_route(tmp_path, speed, capsys)
    effort, duration = native_effort(route, speed)
    assert route["time"] == pytest.approx(duration, rel=1e-4)  # the same clock: geodesic legs at the ground speed
    assert route["effort"] == pytest.approx(effort, rel=0.01)
