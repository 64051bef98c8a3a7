"""Writers of small current files in the layouts users have (tests write their own files).

The velocity is an analytic function of lon/lat so tests know the truth at any point:
``u = U0 + U1 * (lon - LON_REF)``, ``v = V0 + V1 * (lat - LAT_REF)`` plus ``LEVEL_STEP`` per
depth level and ``TIME_STEP`` per time step, so a wrong level, time or orientation shows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

STEP = 1.0 / 12.0
LON_REF, LAT_REF = -45.0, -27.0
U0, U1, V0, V1 = 0.3, 0.05, -0.2, 0.08
LEVEL_STEP = 0.1
TIME_STEP = 0.01
DEPTHS = (0.49402499, 1.541375, 2.645669, 3.819495, 5.078224)


def truth(lon: np.ndarray, lat: np.ndarray, level: int = 0, step: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The analytic (u, v) m/s at lon/lat for depth ``level`` and time ``step``."""
    extra = LEVEL_STEP * level + TIME_STEP * step
    return U0 + U1 * (np.asarray(lon) - LON_REF) + extra, V0 + V1 * (np.asarray(lat) - LAT_REF) + extra


def write_currents(
    path: Path,
    lon_range: tuple[float, float] = (-46.0, -44.0),
    lat_range: tuple[float, float] = (-28.0, -26.5),
    times: tuple[str, ...] = ("2024-03-01T10:00", "2024-03-01T11:00", "2024-03-01T12:00"),
    depths: tuple[float, ...] | None = DEPTHS,
    land: list[tuple[float, float]] | None = None,
    land_west_of: float | None = None,
    names: tuple[str, str] = ("latitude", "longitude"),
    lon360: bool = False,
    descending_lat: bool = False,
    packed: bool = False,
    fill: str = "netcdf-default",
    time_dim: bool = True,
    attrs: dict[str, str] | None = None,
) -> Path:
    """Write a (time, depth, lat, lon) uo/vo file; ``land`` lists lon/lat nodes set to NaN.

    ``fill``: "netcdf-default" (subset(): float32, _FillValue 9.96921e36), "nan", or
    "undeclared" (9.96921e36 written without a _FillValue attribute). ``packed``: int16 with
    scale_factor 0.0006103701889514923, _FillValue -32767, NETCDF3_CLASSIC (old MOTU files).
    """
    lon = np.round(np.arange(lon_range[0], lon_range[1] + STEP / 2, STEP), 6)
    lat = np.round(np.arange(lat_range[0], lat_range[1] + STEP / 2, STEP), 6)
    glon, glat = np.meshgrid(lon, lat)
    n_levels = len(depths) if depths else 1
    u = np.empty((len(times), n_levels, lat.size, lon.size))
    v = np.empty_like(u)
    for t in range(len(times)):
        for k in range(n_levels):
            u[t, k], v[t, k] = truth(glon, glat, k, t)
    mask = np.zeros(glon.shape, dtype=bool)
    for lo, la in land or []:
        mask |= (np.abs(glon - lo) < 1e-6) & (np.abs(glat - la) < 1e-6)
    if land_west_of is not None:
        mask |= glon < land_west_of - 1e-9
    u[:, :, mask] = np.nan
    v[:, :, mask] = np.nan
    lat_name, lon_name = names
    lon_values = np.where(lon < 0, lon + 360.0, lon) if lon360 else lon
    if descending_lat:
        lat, u, v = lat[::-1], u[:, :, ::-1], v[:, :, ::-1]
    dims: list[str] = ["time", "depth", lat_name, lon_name]
    if not depths:
        u, v, dims = u[:, 0], v[:, 0], ["time", lat_name, lon_name]
    if not time_dim:
        u, v, dims = u[0], v[0], dims[1:]
    var_attrs = {"units": "m s-1", "unit_long": "Meters per second", "valid_min": -5.0, "valid_max": 5.0}
    coords: dict[str, tuple[str, np.ndarray, dict[str, str]]] = {
        lat_name: (lat_name, lat.astype("float32"), {"standard_name": "latitude", "units": "degrees_north"}),
        lon_name: (lon_name, lon_values.astype("float32"), {"standard_name": "longitude", "units": "degrees_east"}),
    }
    if time_dim:
        coords["time"] = ("time", pd.to_datetime(list(times)).values, {"standard_name": "time", "axis": "T"})
    if depths:
        coords["depth"] = ("depth", np.asarray(depths, dtype="float32"), {"standard_name": "depth", "units": "m", "positive": "down"})
    ds = xr.Dataset(
        {
            "uo": (dims, u, {**var_attrs, "standard_name": "eastward_sea_water_velocity", "long_name": "Eastward velocity"}),
            "vo": (dims, v, {**var_attrs, "standard_name": "northward_sea_water_velocity", "long_name": "Northward velocity"}),
        },
        coords=coords,
        attrs={"Conventions": "CF-1.8", "source": "MOI GLO12", "institution": "Mercator Ocean International", **(attrs or {})},
    )
    encoding: dict[str, dict[str, object]] = {}
    if time_dim:
        encoding["time"] = {"units": "hours since 1950-01-01", "calendar": "gregorian", "dtype": "float64"}
    for name in ("uo", "vo"):
        if packed:
            encoding[name] = {"dtype": "int16", "scale_factor": 0.0006103701889514923, "add_offset": 0.0, "_FillValue": -32767}
        elif fill == "nan":
            encoding[name] = {"dtype": "float32", "_FillValue": np.float32(np.nan)}
        elif fill == "undeclared":
            ds[name] = ds[name].fillna(9.96921e36)
            encoding[name] = {"dtype": "float32", "_FillValue": None}
        else:
            encoding[name] = {"dtype": "float32", "_FillValue": np.float32(9.96921e36)}
    for name in coords:
        encoding.setdefault(name, {})["_FillValue"] = None
    if packed:
        ds.to_netcdf(path, format="NETCDF3_CLASSIC", engine="netcdf4", encoding=encoding)
    else:
        ds.to_netcdf(path, engine="h5netcdf", encoding=encoding)
    return path
