"""Current snapshots from the NetCDF files users actually have, as metric ``GriddedField``s.

Read: ``copernicusmarine`` ``subset()``/``open_dataset()`` output (float32, ``_FillValue``
9.97e36 or NaN, several depth levels, time in hours since 1950), older MOTU files (int16 with
``scale_factor``, ``_FillValue`` -32767, NETCDF3_CLASSIC), ``lat``/``lon`` or
``latitude``/``longitude`` names, 0-360 longitudes, descending latitudes, a missing or scalar
depth or time. The pipeline: pick the nearest time (or every time step in a window
``time``..``time_end``) and the surface (or nearest) depth, cut to
the box (one native node beyond each side), then place the native nodes in the local metric frame
(conformal Mercator about the box's centre, ``GeoFrame``), whose workspace is exactly the box
(SPEC 1): no resampling, so the kernels sample the data as given. Land (NaN) stays NaN.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray
from app.domain.fields.gridded import GriddedField, is_even
from app.domain.fields.hdf5 import hdf5_access
from app.domain.fields.projection import MAX_ABS_LATITUDE
from app.domain.geo import BBox, parse_bbox, wrap_lon

DEFAULT_MAX_CELLS = 250_000
FIELD_CAP_HINT = "use a smaller box, or raise the cap: FLOWROUTE_MAX_FIELD_CELLS (service), field.max_cells (scenario), --max-cells (CLI)"
"""Largest grid (native nodes in the box) accepted: ~500 x 500 nodes, 40 x 40 degrees at 1/12 deg."""

MAX_AXIS_NODES = 100_000
"""Largest declared length of any axis of the velocity variables (1/100 degree round the globe is
36,000), checked from the header before any coordinate or data is read."""

WINDOW_NODE_STEPS_PER_CELL = 16
"""A window may hold at most this many times ``max_cells`` grid values (native nodes x time steps),
checked before any value is read: 16 snapshots of the largest box, 540 hourly steps (22 days) of
a 10 x 5 degree box at 1/12 degree. Nodes alone are capped by ``max_cells``; their product with
the steps was not, and a 3 MB compressed upload decoded to gigabytes."""

BLOCK_VALUES = 1_000_000
"""Values (time steps x nodes) read, decoded and regridded at a time: the import's transient
buffers stay a few tens of MB whatever the window's length."""

MAX_ABS_SPEED = 100.0
"""Components beyond this (m/s) are undeclared fill values (e.g. netCDF's 9.97e36), i.e. land."""

U_NAMES = ("uo", "u", "water_u", "ugos", "eastward_velocity")
V_NAMES = ("vo", "v", "water_v", "vgos", "northward_velocity")
U_STANDARD = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity", "sea_water_x_velocity")
V_STANDARD = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity", "sea_water_y_velocity")
DEPTH_NAMES = ("depth", "deptht", "depthu", "depthv", "lev", "z", "elevation")
KEPT_ATTRIBUTES = (
    "title",
    "source",
    "institution",
    "producer",
    "credit",
    "references",
    "Conventions",
    "copernicusmarine_version",
    "licence",
)


@dataclass(frozen=True)
class FieldMetadata:
    """What was imported: where from, which time and depth, and the grid the vessel sees."""

    source: str
    """File name, or ``cmems:<dataset_id>`` for a fetched snapshot."""
    dataset_id: str | None
    """From the file's attributes or a ``cmems_...`` file name; None when unknown."""
    attributes: dict[str, str]
    """The dataset's descriptive global attributes (title, source, institution, credit...)."""
    variables: tuple[str, str]
    """Names of the eastward and northward components read."""
    time: datetime | None
    """The (first) time step used (UTC), None when the file has no time."""
    depth: float | None
    """The depth level used (m, positive down), None when the file has none."""
    bbox: BBox
    """The workspace in lon/lat: the requested box."""
    data_extent: BBox
    """lon/lat extent of the native nodes read (one node beyond the box where available)."""
    native_shape: tuple[int, int]
    """(ny, nx) native nodes read."""
    shape: tuple[int, int]
    """(ny, nx) nodes of the metric grid."""
    spacing_m: tuple[float, float]
    """(dx, dy) m between metric grid nodes: dy is the closest two rows' gap (the native latitude rows, uneven in the frame)."""
    land_fraction: float
    """Share of metric grid nodes that are land."""
    max_speed: float
    """Largest current speed over water nodes (m/s), over every time step."""
    times: tuple[datetime, ...] = ()
    """Every time step kept (UTC), in order; empty when the file has no time."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "dataset_id": self.dataset_id,
            "attributes": dict(self.attributes),
            "variables": list(self.variables),
            "time": None if self.time is None else self.time.strftime("%Y-%m-%dT%H:%M:%SZ"),
            "times": [_iso(t) for t in self.times],
            "depth": self.depth,
            "bbox": self.bbox.to_list(),
            "data_extent": self.data_extent.to_list(),
            "native_shape": list(self.native_shape),
            "shape": list(self.shape),
            "spacing_m": [round(self.spacing_m[0], 3), round(self.spacing_m[1], 3)],
            "land_fraction": round(self.land_fraction, 6),
            "max_speed": round(self.max_speed, 6),
        }


class ImportedField(NamedTuple):
    """A field ready for a ``World`` and its metadata (unpacks as ``field, meta``)."""

    field: GriddedField
    metadata: FieldMetadata


def parse_time(value: Any, field: str = "time") -> datetime:
    """An ISO-8601 string or datetime -> naive UTC; naive input is taken as UTC (never local time)."""
    if isinstance(value, str):
        text = value.strip()
        if text.endswith(("Z", "z")):
            text = text[:-1] + "+00:00"
        try:
            value = datetime.fromisoformat(text)
        except ValueError:
            raise InvalidInput(field, f"expected an ISO-8601 time such as 2016-09-15T12:00:00Z, got {value!r}") from None
    if not isinstance(value, datetime):
        raise InvalidInput(field, "must be an ISO-8601 time")
    return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo else value


def _iso(t: datetime) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%SZ")


def _open(source: str | Path | bytes) -> tuple[xr.Dataset, str]:
    """Open lazily with the netCDF4 engine (it reads NETCDF3_CLASSIC and NETCDF4 alike)."""
    if isinstance(source, bytes):
        import netCDF4

        try:
            nc = netCDF4.Dataset("upload.nc", mode="r", memory=source)
        except OSError:
            raise InvalidInput("file", "is not a NetCDF file (netCDF-3 or netCDF-4/HDF5)") from None
        try:
            return xr.open_dataset(xr.backends.NetCDF4DataStore(nc)), "upload"
        except UNREADABLE as exc:
            nc.close()
            raise InvalidInput("file", f"is not a readable NetCDF file ({_reason(exc)})") from None
    path = Path(source)
    if not path.is_file():
        raise InvalidInput("file", f"{path} does not exist")
    try:
        return xr.open_dataset(path, engine="netcdf4"), path.name
    except UNREADABLE as exc:
        raise InvalidInput("file", f"{path.name} is not a readable NetCDF file ({_reason(exc)})") from None


UNREADABLE = (OSError, ValueError, RuntimeError, IndexError, KeyError, TypeError, OverflowError, MemoryError)
"""What netCDF4, HDF5 and xarray raise on a damaged file (truncated data, bad time units, odd
attributes): answered as an unreadable ``file``, never a 500."""


def _reason(exc: BaseException) -> str:
    """A short reason without server paths (the first line, 200 characters at most)."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return re.sub(r"(/[^\s'\"]+)+", "<path>", text)[:200]


def _check_sizes(ds: xr.Dataset, names: tuple[str, ...]) -> None:
    """Refuse huge declared axes from the header alone, before any coordinate or value is read."""
    for name in names:
        for dim, size in ds[name].sizes.items():
            if size > MAX_AXIS_NODES:
                raise InvalidInput("file", f"{name} declares {size} {dim} nodes; at most {MAX_AXIS_NODES} per axis are read")


def _find_variable(ds: xr.Dataset, names: tuple[str, ...], standard: tuple[str, ...], what: str) -> str:
    for name, var in ds.data_vars.items():
        if var.attrs.get("standard_name") in standard:
            return str(name)
    for name in names:
        if name in ds.data_vars:
            return name
    raise InvalidInput("file", f"no {what} current variable (looked for standard_name {standard[0]} or names {', '.join(names)})")


def _find_coord(ds: xr.Dataset, names: tuple[str, ...], standard: str, units: tuple[str, ...]) -> str | None:
    for name, var in ds.variables.items():
        if var.attrs.get("standard_name") == standard or var.attrs.get("units") in units:
            return str(name)
    return next((n for n in names if n in ds.variables), None)


def _dataset_id(ds: xr.Dataset, label: str) -> str | None:
    for key in ("flowroute_dataset_id", "subset:datasetId", "dataset_id"):
        if key in ds.attrs:
            return str(ds.attrs[key])
    match = re.match(r"(cmems_.+?)(_\d{10,})?\.nc$", label)
    return match.group(1) if match else None


def unix_seconds(t: datetime) -> float:
    """Naive-UTC (or aware) datetime -> UNIX seconds: the time axis of geographic fields."""
    return (t.replace(tzinfo=UTC) if t.tzinfo is None else t).timestamp()


def _select_time(
    da: xr.DataArray, tname: str | None, time: datetime | None, tolerance: timedelta | None, time_end: datetime | None = None
) -> tuple[xr.DataArray, list[datetime]]:
    """The nearest time step, or with ``time_end`` every step in [time, time_end] (the time
    axis kept first); refuse a time outside the file's steps by more than ``tolerance``.

    Vectorised over the time axis (a file may declare up to ``MAX_AXIS_NODES`` steps), and lazy:
    only the time coordinate is read here; a window is a slice of the variable where the
    file's times are in order, so the later read fetches those steps alone."""
    if tname is None or tname not in da.coords:
        return da, []
    times = np.atleast_1d(da[tname].values)
    if not np.issubdtype(times.dtype, np.datetime64):
        raise InvalidInput("file", f"its time coordinate {tname!r} could not be decoded as dates")
    times = times.astype("datetime64[s]")
    if np.isnat(times).any() or times.min() < np.datetime64("0001-01-01") or times.max() > np.datetime64("9999-12-31"):
        raise InvalidInput("file", f"its time coordinate {tname!r} has missing or out-of-range dates")
    first, last = _iso(times.min().item()), _iso(times.max().item())
    if time_end is not None:
        if time is None:
            raise InvalidInput("time", "a window needs its start time")
        if time_end < time:
            raise InvalidInput("time_end", f"{_iso(time_end)} is before the window's start {_iso(time)}")
        inside = np.flatnonzero((times >= np.datetime64(time, "s")) & (times <= np.datetime64(time_end, "s")))
        if inside.size == 0:
            raise InvalidInput("time", f"no time step in {_iso(time)} .. {_iso(time_end)}; the data's times are {first} .. {last}")
        inside = inside[np.argsort(times[inside], kind="stable")]
        if tname in da.dims:
            contiguous = bool(np.all(np.diff(inside) == 1))
            da = da.isel({tname: slice(int(inside[0]), int(inside[-1]) + 1) if contiguous else inside}).transpose(tname, ...)
        return da, list(times[inside].tolist())
    if time is None:
        if times.size > 1:
            raise InvalidInput("time", f"the file has {times.size} time steps ({first} .. {last}); choose one")
        index = 0
    else:
        offsets = np.abs((times - np.datetime64(time, "s")).astype(np.int64))
        index = int(np.argmin(offsets))
        if tolerance is None:
            steps = np.diff(np.sort(times)).astype(np.int64)
            tolerance = timedelta(seconds=float(np.median(steps))) if steps.size else timedelta(days=1)
        if offsets[index] > tolerance.total_seconds():
            raise InvalidInput("time", f"{_iso(time)} is outside the data's times {first} .. {last}")
    if tname in da.dims:
        da = da.isel({tname: index})
    return da, [times[index].item()]


def _select_depth(da: xr.DataArray, ds: xr.Dataset, depth: float | None) -> tuple[xr.DataArray, float | None]:
    """The level nearest ``depth`` (default: the surface); ``elevation`` axes are negated."""
    if depth is not None and (not math.isfinite(depth) or depth < 0):
        raise InvalidInput("depth", "must be a finite depth in metres (positive down)")
    dname = next((n for n in DEPTH_NAMES if n in da.dims or n in da.coords), None)
    if dname is None:
        dname = next((str(n) for n, c in da.coords.items() if c.attrs.get("positive") in ("up", "down") and str(n) in da.dims), None)
    if dname is None:
        return da, None
    levels = np.atleast_1d(np.asarray(ds[dname].values, dtype=np.float64))
    up = dname == "elevation" or ds[dname].attrs.get("positive") == "up"
    depths = -levels if up else levels
    index = int(np.argmin(np.abs(depths - (depth or 0.0))))
    if dname in da.dims:
        da = da.isel({dname: index})
    return da, float(depths[index])


def _axis_cut(axis: FloatArray, lo: float, hi: float, name: str, bbox: BBox) -> slice:
    """Indices of the nodes covering [lo, hi] plus one beyond each side (for interpolation)."""
    if axis.size < 2:
        raise InvalidInput("bbox", f"{bbox.to_list()}: the data has {axis.size} {name} node(s) there; at least two are needed")
    half = 0.5 * float(np.median(np.diff(axis)))
    if axis[0] > lo + half + 1e-9 or axis[-1] < hi - half - 1e-9:
        raise InvalidInput("bbox", f"{bbox.to_list()} is outside the data, whose {name} covers {axis[0]:g} .. {axis[-1]:g}")
    i0 = max(0, int(np.searchsorted(axis, lo, side="right")) - 1)
    i1 = min(axis.size - 1, int(np.searchsorted(axis, hi, side="left")))
    return slice(i0, max(i1, i0 + 1) + 1)


def _check_window_size(steps: list[datetime], nodes: int, max_cells: int) -> None:
    """Refuse a window whose values (native nodes x time steps) exceed the cap, from the coordinates alone."""
    limit = WINDOW_NODE_STEPS_PER_CELL * max_cells
    if len(steps) > 1 and nodes * len(steps) > limit:
        raise InvalidInput(
            "time_end",
            f"the window {_iso(steps[0])} .. {_iso(steps[-1])} holds {len(steps)} time steps, {nodes * len(steps):,} values over this box, "
            f"over the limit of {limit:,} ({WINDOW_NODE_STEPS_PER_CELL} x the cap on grid nodes); shorten time_start .. time_end, or {FIELD_CAP_HINT}",
        )


def _read(da: xr.DataArray, tname: str | None) -> np.ndarray:
    """The (already cut) variable's values as float32, in blocks of time steps (a packed or float64 file
    never decodes the whole window to float64); undeclared fill values become NaN."""
    out = np.empty(da.shape, dtype=np.float32)
    with np.errstate(invalid="ignore", over="ignore"):  # float64 beyond float32's range -> inf -> NaN below
        if tname is None or da.ndim != 3:
            out[...] = da.values
        else:
            block = max(1, BLOCK_VALUES // max(1, out[0].size))
            for a in range(0, out.shape[0], block):
                out[a : a + block] = da.isel({tname: slice(a, a + block)}).values
        np.putmask(out, ~(np.abs(out) <= MAX_ABS_SPEED), np.nan)
    return out


def _even_columns(lon: FloatArray, u: np.ndarray, v: np.ndarray, max_cells: int) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """Uneven longitudes (rare) resampled onto even columns at their median spacing, linear over water
    (a column is land where its nearest native one is); even ones are returned as they are."""
    if is_even(lon):
        return lon, u, v
    nx = max(2, round((lon[-1] - lon[0]) / float(np.median(np.diff(lon)))) + 1)
    if nx * u.shape[1] > max_cells:  # a few wide gaps and many tiny ones make the median spacing tiny
        raise InvalidInput("file", f"its longitudes are uneven: {nx} columns at their median spacing, over the limit of {max_cells} nodes")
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


def regrid(
    lon: FloatArray, lat: FloatArray, u: FloatArray, v: FloatArray, bbox: BBox, times: FloatArray | None = None, max_cells: int = DEFAULT_MAX_CELLS
) -> GriddedField:
    """u/v (ny, nx), or (T, ny, nx) at ``times`` (UNIX s), on increasing lon/lat axes covering ``bbox`` -> the metric field.

    The frame is conformal Mercator about the box centre (``GeoFrame``); ``uo``/``vo`` need no
    rotation (it is conformal and north-up). The field keeps the data's own nodes: x is linear in
    longitude, so the native meridians are even columns, and the native latitude rows keep their
    northings (uneven, spreading poleward), which the kernels bisect. Sampling is then bilinear on
    the native grid (SPEC: effort on the data as given): a copy resampled onto even rows lowered
    the current's peaks by ~5 % and a 0.5 m/s glider's effort came out ~4 % high. The workspace
    is the box; the nodes reach one beyond it where the data has them.
    """
    if max(abs(bbox.lat_min), abs(bbox.lat_max)) > MAX_ABS_LATITUDE:
        raise InvalidInput("bbox", f"{bbox.to_list()} reaches past {MAX_ABS_LATITUDE:g} degrees of latitude, where the metric frame breaks down")
    frame = bbox.frame
    u = u if u.ndim == 3 else u[None]
    v = v if v.ndim == 3 else v[None]
    inside = np.ix_(_within(lat, bbox.lat_min, bbox.lat_max), _within(lon, bbox.lon_min, bbox.lon_max))
    if np.asarray((np.isnan(u) | np.isnan(v)).any(axis=0))[inside].all():
        raise InvalidInput("bbox", f"the region {bbox.to_list()} is all land (no water nodes)")
    lon, u, v = _even_columns(lon, u, v, max_cells)
    xs = frame.to_xy(np.column_stack([lon, np.full(lon.size, frame.lat0)]))[:, 0]
    x = np.linspace(xs[0], xs[-1], lon.size)
    y = frame.to_xy(np.column_stack([np.full(lat.size, frame.lon0), lat]))[:, 1]
    dlon, dlat = float(np.median(np.diff(lon))), float(np.median(np.diff(lat)))
    centre = frame.to_xy(np.array([[frame.lon0 + dlon, frame.lat0 - dlat / 2], [frame.lon0 + dlon, frame.lat0 + dlat / 2]]))
    resolution = (float(centre[0, 0]), float(centre[1, 1] - centre[0, 1]))
    corners = frame.to_xy(np.array([[bbox.lon_min, bbox.lat_min], [bbox.lon_max, bbox.lat_max]]))
    workspace = Bounds(float(corners[0, 0]), float(corners[1, 0]), float(corners[0, 1]), float(corners[1, 1]))
    return GriddedField(x, y, u, v, geo=frame, times=times, resolution=resolution, workspace=workspace)


def _within(axis: FloatArray, lo: float, hi: float) -> np.ndarray:
    """Indices of the nodes in [lo, hi], or the one nearest its centre when none is (a box narrower than a cell)."""
    index = np.flatnonzero((axis >= lo) & (axis <= hi))
    return index if index.size else np.array([int(np.argmin(np.abs(axis - 0.5 * (lo + hi))))])


def from_dataset(
    ds: xr.Dataset,
    bbox: BBox | Any,
    time: datetime | str | None = None,
    depth: float | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
    label: str = "dataset",
    time_tolerance: timedelta | None = None,
    time_end: datetime | str | None = None,
) -> ImportedField:
    """The pipeline on an opened dataset (see the module docstring); ``label`` names the source."""
    box = bbox if isinstance(bbox, BBox) else parse_bbox(bbox)
    when = None if time is None else parse_time(time)
    until = None if time_end is None else parse_time(time_end, "time_end")
    uname = _find_variable(ds, U_NAMES, U_STANDARD, "eastward")
    vname = _find_variable(ds, V_NAMES, V_STANDARD, "northward")
    lon_name = _find_coord(ds, ("longitude", "lon", "nav_lon"), "longitude", ("degrees_east", "degree_east"))
    lat_name = _find_coord(ds, ("latitude", "lat", "nav_lat"), "latitude", ("degrees_north", "degree_north"))
    if lon_name is None or lat_name is None:
        raise InvalidInput("file", "no longitude/latitude coordinates")
    if ds[lon_name].ndim != 1 or ds[lat_name].ndim != 1:
        raise InvalidInput("file", "curvilinear grids (2-D longitude/latitude) are not supported; use a regular lon/lat grid")
    tname = _find_coord(ds, ("time", "t"), "time", ())
    _check_sizes(ds, (uname, vname, lon_name, lat_name))
    data = xr.Dataset({"u": ds[uname], "v": ds[vname]})
    # 0-360 longitudes -> [-180, 180); both axes increasing, duplicates (0 and 360) dropped.
    data = data.assign_coords({lon_name: [wrap_lon(float(x)) for x in ds[lon_name].values]})
    data = data.drop_duplicates(lon_name).sortby([lon_name, lat_name])
    u_da, t_used = _select_time(data["u"], tname, when, time_tolerance, until)
    u_da, d_used = _select_depth(u_da, ds, depth)
    v_da, _ = _select_time(data["v"], tname, when, time_tolerance, until)
    v_da, _ = _select_depth(v_da, ds, depth)
    lon = np.asarray(data[lon_name].values, dtype=np.float64)
    lat = np.asarray(data[lat_name].values, dtype=np.float64)
    cut = {
        lon_name: _axis_cut(lon, box.lon_min, box.lon_max, "longitude", box),
        lat_name: _axis_cut(lat, box.lat_min, box.lat_max, "latitude", box),
    }
    lon, lat = lon[cut[lon_name]], lat[cut[lat_name]]
    if lon.size * lat.size > max_cells:
        raise InvalidInput("bbox", f"the region has {lat.size} x {lon.size} grid nodes, over the limit of {max_cells}; {FIELD_CAP_HINT}")
    window = until is not None and tname is not None and tname in u_da.dims
    _check_window_size(t_used if window else [], lon.size * lat.size, max_cells)
    slices = []
    for da in (u_da, v_da):
        extra = [d for d in da.dims if d not in (lon_name, lat_name) and not (window and d == tname)]
        if any(da.sizes[d] != 1 for d in extra):
            raise InvalidInput("file", f"{da.name} has unexpected dimensions {extra}; expected (time, depth, latitude, longitude)")
        da = da.isel(cut).isel({d: 0 for d in extra})
        slices.append(_read(da.transpose(*((tname, lat_name, lon_name) if window else (lat_name, lon_name))), tname if window else None))
    u, v = slices
    times = np.array(t_used, dtype="datetime64[s]").astype(np.int64).astype(np.float64) if t_used else None  # naive UTC -> UNIX s, one call
    flow = regrid(lon, lat, u, v, box, times, max_cells)
    speeds = np.hypot(flow.u, flow.v)
    meta = FieldMetadata(
        source=label,
        dataset_id=_dataset_id(ds, label),
        attributes={k: str(ds.attrs[k]) for k in KEPT_ATTRIBUTES if k in ds.attrs},
        variables=(uname, vname),
        time=t_used[0] if t_used else None,
        depth=d_used,
        bbox=box,
        data_extent=BBox(float(lon[0]), float(lat[0]), float(lon[-1]), float(lat[-1])),
        native_shape=(lat.size, lon.size),
        shape=flow.land_mask.shape,
        spacing_m=flow.spacing,
        land_fraction=float(flow.land_mask.mean()),
        max_speed=float(np.nanmax(speeds)),
        times=tuple(t_used),
    )
    return ImportedField(flow, meta)


def open_current_file(
    source: str | Path | bytes,
    bbox: BBox | Any,
    time: datetime | str | None = None,
    depth: float | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
    time_tolerance: timedelta | None = None,
    time_end: datetime | str | None = None,
) -> ImportedField:
    """Import a NetCDF file (a path, or the bytes of an upload) cut to ``bbox`` at ``time``/``depth``.

    ``time`` may be omitted when the file has one step; it must lie within one time step
    (or ``time_tolerance``) of the file's steps. With ``time_end`` every step in
    [time, time_end] is kept (a time-varying field). ``depth`` defaults to the surface.
    Raises ``InvalidInput`` naming ``file``, ``bbox``, ``time``, ``time_end`` or ``depth``.
    """
    with hdf5_access():
        ds, label = _open(source)
        with ds:
            try:
                return from_dataset(ds, bbox, time, depth, max_cells, label, time_tolerance, time_end)
            except InvalidInput:
                raise
            except UNREADABLE as exc:
                raise InvalidInput("file", f"{label} could not be read ({_reason(exc)})") from None


def scenario_field(spec: dict[str, Any], base_dir: Path) -> GriddedField:
    """Scenario loader for ``"field": {"netcdf": FILE, "bbox": [...], "time": ..., "depth": ...}``.

    ``time`` is an ISO string (one snapshot) or a two-element list [START, END] (every time
    step in that window). ``FILE`` is relative to the scenario file; errors name
    ``scenario.field.<key>``.
    """
    names = {"file": "netcdf", "time_end": "time"}
    raw_path = spec.get("netcdf")
    if not isinstance(raw_path, str) or not raw_path:
        raise InvalidInput("scenario.field.netcdf", "must be the path of a NetCDF file (relative to the scenario)")
    if "bbox" not in spec:
        raise InvalidInput("scenario.field.bbox", "missing: [lon_min, lat_min, lon_max, lat_max]")
    unknown = sorted(set(spec) - {"netcdf", "bbox", "time", "depth", "max_cells"})
    if unknown:
        raise InvalidInput(f"scenario.field.{unknown[0]}", "unknown key; known: netcdf, bbox, time, depth, max_cells")
    try:
        depth = spec.get("depth")
        if depth is not None and (isinstance(depth, bool) or not isinstance(depth, (int, float))):
            raise InvalidInput("depth", "must be a number (m)")
        max_cells = spec.get("max_cells", DEFAULT_MAX_CELLS)
        if isinstance(max_cells, bool) or not isinstance(max_cells, int) or max_cells < 4:
            raise InvalidInput("max_cells", "must be an integer of at least 4")
        time, time_end = spec.get("time"), None
        if isinstance(time, list):
            if len(time) != 2:
                raise InvalidInput("time", "a window is a two-element list [START, END]")
            time, time_end = time
        imported = open_current_file((Path(base_dir) / raw_path).resolve(), spec["bbox"], time, depth, max_cells, None, time_end)
    except InvalidInput as exc:
        raise InvalidInput(f"scenario.field.{names.get(exc.field, exc.field)}", exc.reason) from None
    return imported.field
