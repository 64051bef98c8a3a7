"""geographic fields move to the conformal frame: metres stored in the old equirectangular frame are re-expressed

Until revision 0004 a geographic field's metres were equirectangular about its centre
(x = R cos(lat0) dlon, y = R dlat); the product now uses a conformal WGS84 Mercator frame
about the box's centre, so the same metres name other places. For each geographic field this
reads its stored NetCDF for the nodes the import keeps (grid shape, peak speed), takes its
bounds from the box, and moves every stored point through lon/lat into the new frame: the
field's default starts and each job's goal and obstacles.

A policy was learned on the old frame's cells and would steer to the wrong places. A running
job is queued again (running -> queued, a transition of the queue): it trains anew. A succeeded
job stays succeeded (a finished job never changes status) but loses its policy, curve and
checkpoint, and hands its place in its batch to a queued copy with the same parameters, so
nothing accepted is lost; its ``error`` names the copy.

Frozen: this file imports nothing from ``app``. The frame and the import's node selection are
copies of app/domain/fields/projection.py and app/domain/fields/netcdf.py as of commit a15e005
(error checks dropped: a stored field passed them when it was created), so later changes to the
product's import do not change what this revision does.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-20
"""

import math
import uuid
from collections.abc import Sequence
from datetime import datetime
from typing import Any

import numpy as np
import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD_EARTH_RADIUS_M = 6_371_008.8
"""The sphere of the old equirectangular frame."""
WGS84_A = 6_378_137.0
WGS84_E = math.sqrt((1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563))
CHECKPOINT_NAMESPACE = uuid.UUID("6f1d3c52-6a0e-4c1b-9a53-1f0d6a2b7c13")
"""app/storage/checkpoints.py: a job's checkpoint blob id is uuid5(this, job id)."""

U_NAMES = ("uo", "u", "water_u", "ugos", "eastward_velocity")
V_NAMES = ("vo", "v", "water_v", "vgos", "northward_velocity")
U_STANDARD = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity", "sea_water_x_velocity")
V_STANDARD = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity", "sea_water_y_velocity")
DEPTH_NAMES = ("depth", "deptht", "depthu", "depthv", "lev", "z", "elevation")
MAX_ABS_SPEED = 100.0
"""Components beyond this (m/s) are undeclared fill values, i.e. land."""

fields = sa.table(
    "fields", sa.column("id", sa.String), sa.column("spec", sa.JSON), sa.column("bounds", sa.JSON), sa.column("grid_shape", sa.JSON),
    sa.column("v_fm", sa.Float), sa.column("geo", sa.JSON), sa.column("data_blob_id", sa.String),
)  # fmt: skip
blobs = sa.table("blobs", sa.column("id", sa.String), sa.column("data", sa.LargeBinary))

RETRAIN = {
    "status": "queued", "attempts": 0, "worker_id": None, "heartbeat_at": None, "episodes_done": 0, "env_steps": 0,
    "smoothed_return": None, "progress_goal_rate": None, "error": None, "started_at": None, "finished_at": None,
    "wall_seconds": None, "final_return": None, "goal_rate": None, "cancel_requested": False, "policy_blob_id": None, "curve_blob_id": None,
}  # fmt: skip
"""A job queued afresh: what a new submission has."""


def old_to_lonlat(xy: Any, lon0: float, lat0: float) -> np.ndarray:
    """The old frame's inverse: metres about (lon0, lat0) -> degrees."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    m = np.deg2rad(1.0) * OLD_EARTH_RADIUS_M
    return np.column_stack([p[:, 0] / (m * np.cos(np.deg2rad(lat0))) + lon0, p[:, 1] / m + lat0])


def _isometric_latitude(lat_rad: Any) -> Any:
    s = np.sin(lat_rad)
    return np.arctanh(s) - WGS84_E * np.arctanh(WGS84_E * s)


def conformal_xy(lonlat: Any, lon0: float, lat0: float) -> np.ndarray:
    """Degrees -> the conformal (ellipsoidal Mercator) frame about (lon0, lat0), m (``GeoFrame.to_xy``)."""
    p = np.atleast_2d(np.asarray(lonlat, dtype=np.float64))
    phi0 = np.deg2rad(lat0)
    r0 = float(np.cos(phi0) * WGS84_A / np.sqrt(1.0 - (WGS84_E * np.sin(phi0)) ** 2))
    return np.column_stack([r0 * np.deg2rad(p[:, 0] - lon0), r0 * (_isometric_latitude(np.deg2rad(p[:, 1])) - _isometric_latitude(phi0))])


def _variable(ds: Any, names: tuple[str, ...], standard: tuple[str, ...]) -> str:
    for name, var in ds.data_vars.items():
        if var.attrs.get("standard_name") in standard:
            return str(name)
    return next(n for n in names if n in ds.data_vars)


def _coord(ds: Any, names: tuple[str, ...], standard: str, units: tuple[str, ...]) -> str | None:
    for name, var in ds.variables.items():
        if var.attrs.get("standard_name") == standard or var.attrs.get("units") in units:
            return str(name)
    return next((n for n in names if n in ds.variables), None)


def _time(da: Any, tname: str | None, time: datetime | None, time_end: datetime | None) -> Any:
    """The nearest time step, or with ``time_end`` every step in [time, time_end], time first."""
    if tname is None or tname not in da.coords or tname not in da.dims:
        return da
    times = np.atleast_1d(da[tname].values).astype("datetime64[s]")
    if time_end is not None:
        inside = np.flatnonzero((times >= np.datetime64(time, "s")) & (times <= np.datetime64(time_end, "s")))
        inside = inside[np.argsort(times[inside], kind="stable")]
        contiguous = bool(np.all(np.diff(inside) == 1))
        return da.isel({tname: slice(int(inside[0]), int(inside[-1]) + 1) if contiguous else inside}).transpose(tname, ...)
    index = 0 if time is None else int(np.argmin(np.abs((times - np.datetime64(time, "s")).astype(np.int64))))
    return da.isel({tname: index})


def _depth(da: Any, ds: Any, depth: float | None) -> Any:
    """The level nearest ``depth`` (default: the surface); ``elevation`` axes are negated."""
    dname = next((n for n in DEPTH_NAMES if n in da.dims or n in da.coords), None)
    if dname is None:
        dname = next((str(n) for n, c in da.coords.items() if c.attrs.get("positive") in ("up", "down") and str(n) in da.dims), None)
    if dname is None:
        return da
    levels = np.atleast_1d(np.asarray(ds[dname].values, dtype=np.float64))
    depths = -levels if dname == "elevation" or ds[dname].attrs.get("positive") == "up" else levels
    index = int(np.argmin(np.abs(depths - (depth or 0.0))))
    return da.isel({dname: index}) if dname in da.dims else da


def _cut(axis: np.ndarray, lo: float, hi: float) -> slice:
    """The nodes covering [lo, hi] plus one beyond each side."""
    i0 = max(0, int(np.searchsorted(axis, lo, side="right")) - 1)
    i1 = min(axis.size - 1, int(np.searchsorted(axis, hi, side="left")))
    return slice(i0, max(i1, i0 + 1) + 1)


def _is_even(axis: np.ndarray) -> bool:
    steps = np.diff(axis)
    spacing = float(steps.mean())
    return bool(np.max(np.abs(steps - spacing)) <= 1e-6 * max(spacing, 1.0) + 1e-3 * spacing)


def _even_columns(lon: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uneven longitudes resampled onto even columns at their median spacing, linear over water."""
    if _is_even(lon):
        return lon, u, v
    nx = max(2, round((lon[-1] - lon[0]) / float(np.median(np.diff(lon)))) + 1)
    target = np.linspace(lon[0], lon[-1], nx)
    f = np.interp(target, lon, np.arange(lon.size, dtype=np.float64))
    i0 = np.minimum(np.floor(f).astype(np.int64), lon.size - 2)
    tx = f - i0
    water = ~(np.isnan(u) | np.isnan(v)).any(axis=0)
    w0, w1 = (1 - tx) * water[:, i0], tx * water[:, i0 + 1]
    land = ~water[:, np.rint(f).astype(np.int64)] | (w0 + w1 <= 0)
    out = []
    for c in (u, v):
        with np.errstate(invalid="ignore", divide="ignore"):
            mixed = (w0 * np.nan_to_num(c[:, :, i0]) + w1 * np.nan_to_num(c[:, :, i0 + 1])) / (w0 + w1)
        out.append(np.where(land, np.nan, mixed).astype(np.float32))
    return target, out[0], out[1]


def _utc(text: str | None) -> datetime | None:
    return None if text is None else datetime.strptime(text, "%Y-%m-%dT%H:%M:%SZ")


def native_grid(data: bytes, spec: dict[str, Any]) -> tuple[int, int, float]:
    """(rows, columns, peak speed m/s) of the nodes the import keeps from a stored field's NetCDF
    (``netcdf.from_dataset``: the spec's time or window and depth, the box plus one node beyond each side)."""
    import netCDF4
    import xarray as xr

    lon_min, lat_min, lon_max, lat_max = (float(c) for c in spec["bbox"])
    time, time_end, depth = _utc(spec.get("time")), _utc(spec.get("time_end")), spec.get("depth")
    with xr.open_dataset(xr.backends.NetCDF4DataStore(netCDF4.Dataset("stored.nc", mode="r", memory=data))) as ds:
        uname, vname = _variable(ds, U_NAMES, U_STANDARD), _variable(ds, V_NAMES, V_STANDARD)
        lon_name = _coord(ds, ("longitude", "lon", "nav_lon"), "longitude", ("degrees_east", "degree_east"))
        lat_name = _coord(ds, ("latitude", "lat", "nav_lat"), "latitude", ("degrees_north", "degree_north"))
        tname = _coord(ds, ("time", "t"), "time", ())
        assert lon_name is not None and lat_name is not None
        both = xr.Dataset({"u": ds[uname], "v": ds[vname]})
        both = both.assign_coords({lon_name: [((float(x) + 180.0) % 360.0) - 180.0 for x in ds[lon_name].values]})
        both = both.drop_duplicates(lon_name).sortby([lon_name, lat_name])
        lon = np.asarray(both[lon_name].values, dtype=np.float64)
        lat = np.asarray(both[lat_name].values, dtype=np.float64)
        cut = {lon_name: _cut(lon, lon_min, lon_max), lat_name: _cut(lat, lat_min, lat_max)}
        lon, lat = lon[cut[lon_name]], lat[cut[lat_name]]
        values = []
        for name in ("u", "v"):
            da = _depth(_time(both[name], tname, time, time_end), ds, depth)
            window = time_end is not None and tname is not None and tname in da.dims
            extra = [d for d in da.dims if d not in (lon_name, lat_name) and not (window and d == tname)]
            da = da.isel(cut).isel({d: 0 for d in extra})
            da = da.transpose(*((tname, lat_name, lon_name) if window else (lat_name, lon_name)))
            with np.errstate(invalid="ignore", over="ignore"):
                out = np.asarray(da.values).astype(np.float32)
                np.putmask(out, ~(np.abs(out) <= MAX_ABS_SPEED), np.nan)
            values.append(out if out.ndim == 3 else out[None])
    lon, u, v = _even_columns(lon, values[0], values[1])
    return int(lat.size), int(lon.size), float(np.nanmax(np.hypot(u, v)))


def upgrade() -> None:
    connection = op.get_bind()
    jobs = sa.Table("jobs", sa.MetaData(), autoload_with=connection)  # as revision 0003 left it
    for field in connection.execute(sa.select(fields).where(fields.c.geo.is_not(None))).mappings().all():
        if not field["geo"]:
            continue
        old_lon0, old_lat0 = float(field["geo"]["lon0"]), float(field["geo"]["lat0"])
        lon_min, lat_min, lon_max, lat_max = (float(c) for c in field["spec"]["bbox"])
        lon0, lat0 = (lon_min + lon_max) / 2.0, (lat_min + lat_max) / 2.0
        data = connection.scalar(sa.select(blobs.c.data).where(blobs.c.id == field["data_blob_id"]))
        assert data is not None, field["id"]
        ny, nx, peak = native_grid(data, field["spec"])
        corners = conformal_xy([[lon_min, lat_min], [lon_max, lat_max]], lon0, lat0)

        def move(xy: Any, old: tuple[float, float] = (old_lon0, old_lat0), new: tuple[float, float] = (lon0, lat0)) -> list[list[float]]:
            return [[float(c) for c in p] for p in conformal_xy(old_to_lonlat(xy, *old), *new)]

        spec = dict(field["spec"])
        if spec.get("starts"):
            spec["starts"] = move(spec["starts"])
        bounds = {"x_min": float(corners[0, 0]), "x_max": float(corners[1, 0]), "y_min": float(corners[0, 1]), "y_max": float(corners[1, 1])}
        connection.execute(
            fields.update().where(fields.c.id == field["id"]).values(
                spec=spec, bounds=bounds, grid_shape=[ny, nx], v_fm=peak, geo={"lon0": lon0, "lat0": lat0},
            )
        )  # fmt: skip
        for job in connection.execute(sa.select(jobs).where(jobs.c.field_id == field["id"])).mappings().all():
            moved: dict[str, Any] = {"goal": move([job["goal"]])[0], "obstacles": [move(p) for p in job["obstacles"]]}
            learned = [job[key] for key in ("policy_blob_id", "curve_blob_id") if job[key] is not None]
            here = jobs.c.id == job["id"]
            if job["status"] == "running":  # running -> queued: it trains anew in the new frame
                connection.execute(jobs.update().where(here, jobs.c.status == "running").values(**moved, **RETRAIN))
            elif learned and job["status"] == "succeeded":  # finished for good: a queued copy retrains in its place
                copy = uuid.uuid4().hex
                connection.execute(jobs.insert().values({**dict(job), **moved, **RETRAIN, "id": copy}))
                note = f"its policy was learned in the frame before revision 0004 and was dropped; retrained as job {copy}"
                connection.execute(jobs.update().where(here).values(**moved, batch_id=None, policy_blob_id=None, curve_blob_id=None, error=note))
            else:
                connection.execute(jobs.update().where(here).values(**moved))
                continue
            connection.execute(blobs.delete().where(blobs.c.id.in_([*learned, uuid.uuid5(CHECKPOINT_NAMESPACE, job["id"]).hex])))


def downgrade() -> None:
    """Not reversible: the old frame misplaced points on large boxes, and the policies are gone."""
    raise NotImplementedError("0004 re-expressed geographic fields in the conformal frame; restore a backup to go back")
