"""Obstacles: polygons (m) and land, rasterised conservatively for fast collision checks."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray

Polygon = FloatArray  # (k, 2) m, implicitly closed


class LandSampler(Protocol):
    """Anything that says whether points (n, 2) m are land (a gridded field does)."""

    def is_land(self, points: FloatArray) -> NDArray[np.bool_]: ...


def _segments_cross(p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray) -> bool:
    """Proper or touching intersection of segments p1p2 and q1q2."""

    def orient(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def validate_polygon(field: str, vertices: object) -> Polygon:
    """A simple polygon (k >= 3, finite, not self-intersecting) as a float array (k, 2)."""
    try:
        poly = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(field, "must be a list of [x, y] vertices") from exc
    if poly.ndim != 2 or poly.shape[1] != 2:
        raise InvalidInput(field, "must be a list of [x, y] vertices")
    if poly.shape[0] >= 2 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    if poly.shape[0] < 3:
        raise InvalidInput(field, "a polygon needs at least 3 distinct vertices")
    if not np.all(np.isfinite(poly)):
        raise InvalidInput(field, "vertices must be finite numbers")
    k = poly.shape[0]
    for i in range(k):
        for j in range(i + 2, k):
            if i == 0 and j == k - 1:
                continue  # adjacent through the closing edge
            if _segments_cross(poly[i], poly[(i + 1) % k], poly[j], poly[(j + 1) % k]):
                raise InvalidInput(field, f"polygon is self-intersecting (edges {i} and {j} cross)")
    area = 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)))
    if area <= 0:
        raise InvalidInput(field, "polygon has zero area")
    return poly


def points_in_polygon(points: FloatArray, poly: Polygon) -> NDArray[np.bool_]:
    """Even-odd rule for points (n, 2) against one polygon (k, 2)."""
    x, y = points[:, 0], points[:, 1]
    inside = np.zeros(points.shape[0], dtype=bool)
    xj, yj = poly[-1]
    for xi, yi in poly:
        crosses = (yi > y) != (yj > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = (xj - xi) * (y - yi) / (yj - yi) + xi
        inside ^= crosses & (x < x_at)
        xj, yj = xi, yi
    return inside


@dataclass(frozen=True)
class ObstacleMap:
    """A boolean raster over the workspace: True = blocked (obstacle or land).

    Cell (j, i) covers ``[x0 + i*cell, x0 + (i+1)*cell) x [y0 + j*cell, ...)``. The raster is
    conservative: every cell that a polygon touches is blocked.
    """

    x0: float
    y0: float
    cell: float
    blocked: NDArray[np.bool_]
    polygons: tuple[Polygon, ...] = ()

    @classmethod
    def build(
        cls,
        bounds: Bounds,
        cell: float,
        polygons: tuple[Polygon, ...] = (),
        land: LandSampler | None = None,
    ) -> ObstacleMap:
        """Rasterise ``polygons`` (and ``land``) at ``cell`` m over ``bounds``."""
        nx = max(1, math.ceil(bounds.width / cell))
        ny = max(1, math.ceil(bounds.height / cell))
        xs = bounds.x_min + (np.arange(nx) + 0.5) * cell
        ys = bounds.y_min + (np.arange(ny) + 0.5) * cell
        gx, gy = np.meshgrid(xs, ys)
        centres = np.column_stack([gx.ravel(), gy.ravel()])
        flat = np.zeros(ny * nx, dtype=bool)
        if land is not None:
            flat |= land.is_land(centres)
        blocked = flat.reshape(ny, nx)
        for poly in polygons:
            blocked |= points_in_polygon(centres, poly).reshape(ny, nx)
            # Cells the boundary passes through (a cell partly covered has its centre outside).
            closed = np.vstack([poly, poly[:1]])
            for a, b in itertools.pairwise(closed):
                n = max(2, math.ceil(np.hypot(*(b - a)) / (cell / 8)) + 1)
                t = np.linspace(0.0, 1.0, n)[:, None]
                pts = a + t * (b - a)
                i = np.clip(((pts[:, 0] - bounds.x_min) / cell).astype(np.int64), 0, nx - 1)
                j = np.clip(((pts[:, 1] - bounds.y_min) / cell).astype(np.int64), 0, ny - 1)
                blocked[j, i] = True
        return cls(bounds.x_min, bounds.y_min, cell, blocked, tuple(polygons))

    def is_blocked(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether each point (n, 2) m falls in a blocked cell (outside the raster counts as free)."""
        p = np.atleast_2d(points)
        ny, nx = self.blocked.shape
        i = np.clip(((p[:, 0] - self.x0) / self.cell).astype(np.int64), 0, nx - 1)
        j = np.clip(((p[:, 1] - self.y0) / self.cell).astype(np.int64), 0, ny - 1)
        return self.blocked[j, i]

    @property
    def geometry(self) -> FloatArray:
        """[x0, y0, cell] for the compiled kernels."""
        return np.array([self.x0, self.y0, self.cell], dtype=np.float64)
