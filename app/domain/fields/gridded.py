"""Gridded fields: u/v on a regular x/y grid, bilinear sampling, NaN cells are land."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray
from app.domain.fields.projection import GeoFrame


def _regular_axis(name: str, axis: FloatArray) -> float:
    """The spacing of a strictly increasing, evenly spaced axis (raises otherwise)."""
    if axis.ndim != 1 or axis.size < 2:
        raise InvalidInput(name, "needs at least two coordinates")
    if not np.all(np.isfinite(axis)):
        raise InvalidInput(name, "coordinates must be finite")
    steps = np.diff(axis)
    if np.any(steps <= 0):
        raise InvalidInput(name, "coordinates must be strictly increasing")
    spacing = float(steps.mean())
    if np.max(np.abs(steps - spacing)) > 1e-6 * max(spacing, 1.0) + 1e-3 * spacing:
        raise InvalidInput(name, "coordinates must be evenly spaced")
    return spacing


@dataclass(frozen=True)
class GriddedField:
    """u/v (ny, nx) m/s on nodes ``x`` (nx,) m and ``y`` (ny,) m; NaN = land.

    Between nodes the velocity is bilinear, with land nodes counting as still water (a
    no-flow coast); a position is land when its nearest node is NaN. ``geo`` is set for
    geographic fields so outputs can carry lon/lat.
    """

    x: FloatArray
    y: FloatArray
    u: FloatArray
    v: FloatArray
    geo: GeoFrame | None = None
    bounds: Bounds = field(init=False)

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=np.float64)
        y = np.asarray(self.y, dtype=np.float64)
        u = np.asarray(self.u, dtype=np.float64)
        v = np.asarray(self.v, dtype=np.float64)
        _regular_axis("x", x)
        _regular_axis("y", y)
        if u.shape != (y.size, x.size) or v.shape != u.shape:
            raise InvalidInput("u", f"u and v must have shape (ny, nx) = ({y.size}, {x.size})")
        if np.isinf(u).any() or np.isinf(v).any():
            raise InvalidInput("u", "velocities must be finite or NaN (land)")
        land = np.isnan(u) | np.isnan(v)
        if land.all():
            raise InvalidInput("field", "the region is all land")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "u", np.where(land, np.nan, u))
        object.__setattr__(self, "v", np.where(land, np.nan, v))
        object.__setattr__(self, "bounds", Bounds(float(x[0]), float(x[-1]), float(y[0]), float(y[-1])))

    @property
    def spacing(self) -> tuple[float, float]:
        """(dx, dy) m between nodes."""
        return float(self.x[1] - self.x[0]), float(self.y[1] - self.y[0])

    @property
    def land_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) True where a node has no data."""
        return np.isnan(self.u)

    @property
    def water_uv(self) -> FloatArray:
        """(2, ny, nx) u/v with land set to zero, what bilinear sampling uses."""
        return np.nan_to_num(np.stack([self.u, self.v]), nan=0.0)

    def velocity(self, points: FloatArray) -> FloatArray:
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        dx, dy = self.spacing
        uv = self.water_uv
        fx = np.clip((p[:, 0] - self.x[0]) / dx, 0.0, self.x.size - 1.0)
        fy = np.clip((p[:, 1] - self.y[0]) / dy, 0.0, self.y.size - 1.0)
        i0 = np.minimum(fx.astype(np.int64), self.x.size - 2)
        j0 = np.minimum(fy.astype(np.int64), self.y.size - 2)
        tx = fx - i0
        ty = fy - j0
        out = np.empty_like(p)
        for c in range(2):
            g = uv[c]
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
        dx, dy = self.spacing
        i = np.clip(np.rint((p[:, 0] - self.x[0]) / dx).astype(np.int64), 0, self.x.size - 1)
        j = np.clip(np.rint((p[:, 1] - self.y[0]) / dy).astype(np.int64), 0, self.y.size - 1)
        return self.land_mask[j, i]
