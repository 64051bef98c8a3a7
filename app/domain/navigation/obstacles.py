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


MAX_COORDINATE = 1e9
"""m: a million kilometres, beyond any ocean. Past it a polygon's cross products lose every digit,
and at 1e300 they overflowed: a polygon around the field answered "no route" instead of a 422."""


def _orient(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
    """Twice the signed area of (p, q, r), broadcast over leading axes: > 0 left turn, 0 collinear."""
    return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])


def _within(p: FloatArray, q: FloatArray, r: FloatArray) -> NDArray[np.bool_]:
    """Whether r lies in the box spanned by p and q (on segment pq when the three are collinear)."""
    return np.all((np.minimum(p, q) <= r) & (r <= np.maximum(p, q)), axis=-1)


def _self_contact(poly: Polygon) -> str | None:
    """Why a ring is not simple: two edges that are not neighbours cross or touch (a vertex on
    another edge, a repeated vertex, a collinear overlap), or an edge doubles back on the one before."""
    a, b = poly, np.roll(poly, -1, axis=0)  # edge i runs from a[i] to b[i]
    ai, bi, aj, bj = a[:, None], b[:, None], a[None, :], b[None, :]
    d1, d2, d3, d4 = _orient(aj, bj, ai), _orient(aj, bj, bi), _orient(ai, bi, aj), _orient(ai, bi, bj)
    cross = (d1 * d2 < 0) & (d3 * d4 < 0)
    touch = (
        ((d1 == 0) & _within(aj, bj, ai)) | ((d2 == 0) & _within(aj, bj, bi)) | ((d3 == 0) & _within(ai, bi, aj)) | ((d4 == 0) & _within(ai, bi, bj))
    )
    k = len(poly)
    i, j = np.triu_indices(k, 2)
    apart = ~((i == 0) & (j == k - 1))  # neighbours through the closing edge
    i, j = i[apart], j[apart]
    if (hit := np.flatnonzero(cross[i, j] | touch[i, j])).size:
        first = hit[0]
        how = "cross" if cross[i[first], j[first]] else "touch"
        return f"polygon is self-intersecting (edges {i[first]} and {j[first]} {how})"
    nxt = np.roll(b, -1, axis=0)
    back = (_orient(a, b, nxt) == 0) & (np.einsum("ij,ij->i", b - a, nxt - b) < 0)
    if back.any():
        vertex = (int(np.flatnonzero(back)[0]) + 1) % k
        return f"polygon is self-intersecting (it doubles back on itself at vertex {vertex})"
    return None


def validate_polygon(field: str, vertices: object) -> Polygon:
    """A simple polygon (k >= 3, finite, within ``MAX_COORDINATE``, no edge crossing or touching
    another) as a float array (k, 2)."""
    try:
        poly = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(field, "must be a list of [x, y] vertices") from exc
    if poly.ndim != 2 or poly.shape[1] != 2:
        raise InvalidInput(field, "must be a list of [x, y] vertices")
    if poly.shape[0] >= 2 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    if poly.shape[0] >= 2:
        poly = poly[np.any(poly != np.roll(poly, 1, axis=0), axis=1)]  # a vertex given twice in a row is one vertex
    if poly.shape[0] < 3:
        raise InvalidInput(field, "a polygon needs at least 3 distinct vertices")
    if not np.all(np.isfinite(poly)):
        raise InvalidInput(field, "vertices must be finite numbers")
    if np.abs(poly).max() > MAX_COORDINATE:
        raise InvalidInput(field, f"vertices must lie within {MAX_COORDINATE:g} m of the frame's origin; got {np.abs(poly).max():g}")
    if np.all(_orient(poly[0], poly[1], poly[2:]) == 0):
        raise InvalidInput(field, "polygon has zero area (its vertices lie on one line)")
    if (reason := _self_contact(poly)) is not None:
        raise InvalidInput(field, reason)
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
