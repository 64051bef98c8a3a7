"""Gridded fields: u/v on a regular x/y grid, bilinear sampling, NaN cells are land."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray
from app.domain.fields.projection import GeoFrame

Velocities = NDArray[np.float32] | NDArray[np.float64]
"""u or v snapshots: float32 as imported (the files' own precision), float64 otherwise."""


def _increasing_axis(name: str, axis: FloatArray) -> None:
    """Raise unless ``axis`` is finite and strictly increasing, with at least two coordinates."""
    if axis.ndim != 1 or axis.size < 2:
        raise InvalidInput(name, "needs at least two coordinates")
    if not np.all(np.isfinite(axis)):
        raise InvalidInput(name, "coordinates must be finite")
    if np.any(np.diff(axis) <= 0):
        raise InvalidInput(name, "coordinates must be strictly increasing")


def is_even(axis: FloatArray) -> bool:
    """Whether an increasing axis is evenly spaced (to 1e-3 of its spacing: float32 coordinates are)."""
    steps = np.diff(axis)
    spacing = float(steps.mean())
    return bool(np.max(np.abs(steps - spacing)) <= 1e-6 * max(spacing, 1.0) + 1e-3 * spacing)


def _regular_axis(name: str, axis: FloatArray) -> float:
    """The spacing of a strictly increasing, evenly spaced axis (raises otherwise)."""
    _increasing_axis(name, axis)
    if not is_even(axis):
        raise InvalidInput(name, "coordinates must be evenly spaced")
    return float(np.diff(axis).mean())


@dataclass(frozen=True)
class GriddedField:
    """u/v (T, ny, nx) m/s (float32 or float64) on nodes ``x`` (nx,) m and ``y`` (ny,) m at ``times`` (T,) s; NaN = land.

    Between nodes the velocity is bilinear, with land nodes counting as still water (a
    no-flow coast); a position is land when its nearest node is NaN in any snapshot. In time
    it is linear between snapshots, and the first/last snapshot before/after the data. A
    (ny, nx) u/v is one snapshot (T = 1: a static field); ``times`` defaults to [0].
    ``geo`` is set for geographic fields so outputs can carry lon/lat (times are then UNIX s);
    ``resolution`` is then the source data's (dx, dy) in ground m at the box's centre.

    ``x`` is evenly spaced; ``y`` may be uneven: a geographic field keeps the data's own latitude
    rows, whose northings in the conformal frame spread poleward, so that sampling is bilinear on
    the native grid (SPEC: effort on the data as given; linear in y between two rows is linear in
    latitude to ~1e-4 of a cell). ``workspace`` is then the box, inside the nodes (an import keeps
    one native node beyond each side); by default the workspace is the nodes' extent.
    """

    x: FloatArray
    y: FloatArray
    u: Velocities
    v: Velocities
    geo: GeoFrame | None = None
    times: FloatArray | None = None
    resolution: tuple[float, float] | None = None
    workspace: Bounds | None = None
    bounds: Bounds = field(init=False)
    even_rows: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=np.float64)
        y = np.asarray(self.y, dtype=np.float64)
        # float32 data (what imports give: the files' own precision) stays float32, half the memory of a long window.
        dtype = np.float32 if np.asarray(self.u).dtype == np.float32 and np.asarray(self.v).dtype == np.float32 else np.float64
        u = np.asarray(self.u, dtype=dtype)
        v = np.asarray(self.v, dtype=dtype)
        _regular_axis("x", x)
        _increasing_axis("y", y)
        if u.ndim == 2:
            u = u[None]
        if v.ndim == 2:
            v = v[None]
        times = np.zeros(1) if self.times is None else np.asarray(self.times, dtype=np.float64).reshape(-1)
        if u.shape != (times.size, y.size, x.size) or v.shape != u.shape:
            raise InvalidInput("u", f"u and v must have shape (T, ny, nx) = ({times.size}, {y.size}, {x.size})")
        if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise InvalidInput("times", "snapshot times must be finite and strictly increasing")
        if np.isinf(u).any() or np.isinf(v).any():
            raise InvalidInput("u", "velocities must be finite or NaN (land)")
        land = (np.isnan(u) | np.isnan(v)).any(axis=0)
        if land.all():
            raise InvalidInput("field", "the region is all land")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "u", np.where(land, np.nan, u))
        object.__setattr__(self, "v", np.where(land, np.nan, v))
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "even_rows", is_even(y))
        object.__setattr__(self, "bounds", self.workspace or Bounds(float(x[0]), float(x[-1]), float(y[0]), float(y[-1])))

    @property
    def spacing(self) -> tuple[float, float]:
        """(dx, dy) m between nodes; uneven rows give their closest gap."""
        return float(self.x[1] - self.x[0]), float(self.y[1] - self.y[0] if self.even_rows else np.diff(self.y).min())

    @property
    def kernel_geometry(self) -> FloatArray:
        """The grid as the kernels take it (``kernels._cell``): [x0, y0, dx, dy] for even rows; for uneven
        ones [x0, y0, dx, 0, b0, db, nb, rows' northings, each bucket's row], buckets no taller than the closest rows."""
        dx = float(self.x[1] - self.x[0])
        if self.even_rows:
            return np.array([self.x[0], self.y[0], dx, float(self.y[1] - self.y[0])])
        height = float(self.y[-1] - self.y[0])
        count = math.ceil(height / (0.999 * float(np.diff(self.y).min())))
        db = height / count
        starts = self.y[0] + db * np.arange(count)
        rows = np.clip(np.searchsorted(self.y, starts, side="right") - 1, 0, self.y.size - 2)
        return np.concatenate([[self.x[0], self.y[0], dx, 0.0, self.y[0], db, float(count)], self.y, rows.astype(np.float64)])

    def _row_fractions(self, ys: FloatArray) -> FloatArray:
        """Fractional row index of each northing, clamped to the grid (what the kernels compute)."""
        if self.even_rows:
            return np.asarray(np.clip((ys - self.y[0]) / float(self.y[1] - self.y[0]), 0.0, self.y.size - 1.0))
        return np.asarray(np.interp(ys, self.y, np.arange(self.y.size, dtype=np.float64)))

    @property
    def data_spacing(self) -> tuple[float, float]:
        """(dx, dy) m of the data: the source's ground spacing on a geographic field, the grid's otherwise."""
        return self.resolution or self.spacing

    @property
    def time_axis(self) -> FloatArray:
        """``times`` (T,) s, typed."""
        assert self.times is not None
        return self.times

    @property
    def is_static(self) -> bool:
        return self.time_axis.size == 1

    @property
    def end_time(self) -> float:
        """The last snapshot's time; a single snapshot is a static field, valid at every time."""
        return math.inf if self.is_static else float(self.time_axis[-1])

    @property
    def land_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) True where a node has no data."""
        return np.isnan(self.u[0])

    def max_speed(self) -> float:
        """The largest flow speed anywhere at any time: the largest at a water node of a snapshot, exactly
        (a bilinear, time-linear interpolant's speed is a convex function along every axis, so its maximum is at a node)."""
        return float(np.nanmax(np.hypot(self.u, self.v)))

    @property
    def water_uv(self) -> FloatArray:
        """(T, 2, ny, nx) u/v with land set to zero, what bilinear sampling uses."""
        return np.nan_to_num(np.stack([self.u, self.v], axis=1), nan=0.0)

    def snapshot_uv(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(ny, nx) u and v at time ``t`` s: linear between snapshots, clamped outside them."""
        times = self.time_axis
        if times.size == 1 or t <= times[0]:
            return self.u[0], self.v[0]
        if t >= times[-1]:
            return self.u[-1], self.v[-1]
        i = int(np.searchsorted(times, t, side="right")) - 1
        w = (t - times[i]) / (times[i + 1] - times[i])
        return self.u[i] + w * (self.u[i + 1] - self.u[i]), self.v[i] + w * (self.v[i + 1] - self.v[i])

    def snapshot(self, t: float) -> GriddedField:
        """The field frozen at ``t`` s (T = 1)."""
        if self.is_static:
            return self
        u, v = self.snapshot_uv(t)
        return GriddedField(self.x, self.y, u, v, geo=self.geo, times=np.array([float(t)]), resolution=self.resolution, workspace=self.workspace)

    def velocity(self, points: FloatArray, t: float | None = None) -> FloatArray:
        """Flow (n, 2) m/s at ``points`` (n, 2) m and time ``t`` s (default: the first snapshot)."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        dx = self.spacing[0]
        fx = np.clip((p[:, 0] - self.x[0]) / dx, 0.0, self.x.size - 1.0)
        fy = self._row_fractions(p[:, 1])
        i0 = np.minimum(fx.astype(np.int64), self.x.size - 2)
        j0 = np.minimum(fy.astype(np.int64), self.y.size - 2)
        tx = fx - i0
        ty = fy - j0
        out = np.empty_like(p)
        u, v = self.snapshot_uv(float(self.time_axis[0]) if t is None else t)
        for c, g in enumerate(np.nan_to_num(np.stack([u, v]), nan=0.0)):
            out[:, c] = (
                g[j0, i0] * (1 - tx) * (1 - ty)
                + g[j0, i0 + 1] * tx * (1 - ty)
                + g[j0 + 1, i0] * (1 - tx) * ty
                + g[j0 + 1, i0 + 1] * tx * ty
            )
        return out

    def is_land(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether the nearest node of each point (n, 2) m is land."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        dx = self.spacing[0]
        i = np.clip(np.rint((p[:, 0] - self.x[0]) / dx).astype(np.int64), 0, self.x.size - 1)
        j = np.rint(self._row_fractions(p[:, 1])).astype(np.int64)
        return self.land_mask[j, i]
