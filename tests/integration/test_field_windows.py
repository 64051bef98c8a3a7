"""Issue 18: time axes of uploaded files cannot multiply the service's memory or hold its threads.

On the long-lived ``service`` of conftest (a real `flowroute serve`, SQLite and PostgreSQL). The
files are small and compress well; on the code before the fix the first decoded its whole window to
float64 (~0.6 GB for this one, gigabytes for the issue's) and the second held an API thread for
about 16 minutes (the speed scan sampled each of its 10,000 snapshots in Python). Checked by hand on
that code; here the answers must come fast, so a regression fails on the client's timeout.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import numpy as np
import pandas as pd
import xarray as xr

STEP = 1.0 / 12.0


def window_file(path: Path, n_lon: int, n_lat: int, steps: int) -> tuple[Path, np.ndarray]:
    """An hourly (time, lat, lon) uo/vo file from 2024-01-01, zlib-compressed; returns it and its u (steps,)."""
    lon = -46.0 + STEP * np.arange(n_lon)
    lat = -28.0 + STEP * np.arange(n_lat)
    u = (0.3 + 0.2 * np.sin(np.arange(steps))).astype(np.float32)  # uniform in space, so regridding keeps it
    values = np.broadcast_to(u[:, None, None], (steps, n_lat, n_lon))
    ds = xr.Dataset(
        {
            "uo": (("time", "latitude", "longitude"), values, {"standard_name": "eastward_sea_water_velocity", "units": "m s-1"}),
            "vo": (("time", "latitude", "longitude"), np.zeros_like(values), {"standard_name": "northward_sea_water_velocity", "units": "m s-1"}),
        },
        coords={
            "time": pd.date_range("2024-01-01", periods=steps, freq="h"),
            "latitude": ("latitude", lat, {"standard_name": "latitude", "units": "degrees_north"}),
            "longitude": ("longitude", lon, {"standard_name": "longitude", "units": "degrees_east"}),
        },
    )
    encoding = {name: {"dtype": "float32", "zlib": True, "complevel": 9} for name in ("uo", "vo")}
    encoding["time"] = {"units": "hours since 1950-01-01", "dtype": "float64"}
    ds.to_netcdf(path, engine="h5netcdf", encoding=encoding)
    return path, u


def post(client: httpx.Client, path: Path, bbox: str, start: str, end: str, timeout: float) -> httpx.Response:
    form = {"source": "netcdf", "bbox": bbox, "time_start": start, "time_end": end, "name": f"window-{time.time()}"}
    return client.post("/v1/fields", files={"file": (path.name, path.read_bytes(), "application/x-netcdf")}, data=form, timeout=timeout)


def test_a_window_of_too_many_values_is_refused_before_it_is_decoded(client: httpx.Client, tmp_path: Path) -> None:
    """60 x 60 nodes (under the node cap) x 1,200 hourly steps = 4.3 million values: over 16 x the cap."""
    path, _ = window_file(tmp_path / "long.nc", 60, 60, 1200)
    assert path.stat().st_size < 1_000_000
    started = time.monotonic()
    response = post(client, path, "-46,-28,-41.1,-23.1", "2024-01-01T00:00:00Z", "2024-03-01T00:00:00Z", timeout=30)
    elapsed = time.monotonic() - started
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["loc"][-1] == "time_end"
    assert "time_start .. time_end" in detail["msg"] and "4,000,000" in detail["msg"] and "FLOWROUTE_MAX_FIELD_CELLS" in detail["msg"]
    assert "(1200, 60, 60)" not in detail["msg"] and "shape" not in detail["msg"]
    assert elapsed < 15, f"the refusal took {elapsed:.1f} s"
    # The same file over a window within the cap is a field with exactly those steps.
    ok = post(client, path, "-46,-28,-41.1,-23.1", "2024-01-01T00:00:00Z", "2024-01-03T23:00:00Z", timeout=60)
    assert ok.status_code in (200, 201), ok.text
    assert len(ok.json()["times"]) == 72


def test_ten_thousand_hourly_steps_answer_in_seconds_with_the_exact_top_speed(client: httpx.Client, tmp_path: Path) -> None:
    path, u = window_file(tmp_path / "hourly.nc", 4, 4, 10_000)
    started = time.monotonic()
    response = post(client, path, "-46,-28,-45.75,-27.75", "2024-01-01T00:00:00Z", "2025-03-01T00:00:00Z", timeout=30)
    elapsed = time.monotonic() - started
    assert response.status_code in (200, 201), response.text
    field = response.json()
    assert len(field["times"]) == 10_000 and field["times"][-1] == "2025-02-20T15:00:00Z"
    assert abs(field["v_fm"] - float(np.abs(u).max())) < 1e-6  # uniform flow: the top speed is the file's largest u
    assert elapsed < 20, f"the upload took {elapsed:.1f} s"
