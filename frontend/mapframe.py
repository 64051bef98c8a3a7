"""The map frame: the API's metric map (m, x east, y north) <-> scene units, the ``/grid`` samples, the camera poses.

Scene coordinates are map metres divided by a per-field scale (``MapFrame``), so a 120 x 100 m
synthetic field and a 1,000 km CMEMS region look the same to the camera (its near/far planes and
zoom limits). No viser and no HTTP here: numpy in, numpy out, checked in unit tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Pose = tuple[tuple[float, float, float], tuple[float, float, float], float]

SCENE_SPAN = 120.0
"""Scene units spanned by a field's longer side."""


@dataclass(frozen=True)
class MapFrame:
    """Map (m) <-> scene units: ``scene = (map - (x_min, y_min)) / scale``."""

    x_min: float
    y_min: float
    width: float
    height: float

    @classmethod
    def from_bounds(cls, bounds: Mapping[str, float]) -> MapFrame:
        return cls(
            float(bounds["x_min"]),
            float(bounds["y_min"]),
            float(bounds["x_max"]) - float(bounds["x_min"]),
            float(bounds["y_max"]) - float(bounds["y_min"]),
        )

    @property
    def scale(self) -> float:
        """Meters per scene unit."""
        return max(self.width, self.height) / SCENE_SPAN

    @property
    def scene_size(self) -> tuple[float, float]:
        """(width, height) of the workspace in scene units."""
        return self.width / self.scale, self.height / self.scale

    def to_scene(self, xy: Any) -> FloatArray:
        """(n, 2) m -> (n, 2) scene units."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return (p - np.array([self.x_min, self.y_min])) / self.scale

    def to_map(self, scene_xy: Any) -> FloatArray:
        """(n, 2) scene units -> (n, 2) m."""
        p = np.atleast_2d(np.asarray(scene_xy, dtype=np.float64))
        return p * self.scale + np.array([self.x_min, self.y_min])


@dataclass(frozen=True)
class FieldGrid:
    """The API's ``/grid`` answer: u, v (ny, nx) m/s on the lattice ``x`` (nx,), ``y`` (ny,) m, NaN on land,
    the field's ``V_fm`` (m/s), and on geographic fields the lattice's ``lon`` (nx,) and ``lat`` (ny,) degrees.

    The viewer draws from these samples alone (nearest node), so it needs none of the service's field code.
    """

    x: FloatArray
    y: FloatArray
    u: FloatArray
    v: FloatArray
    v_fm: float
    bounds: Mapping[str, float]
    lon: FloatArray | None = None
    lat: FloatArray | None = None

    @classmethod
    def from_json(cls, body: Mapping[str, Any]) -> FieldGrid:
        """Land cells may carry null or 0 for u/v; the land mask decides, not the numbers."""
        land = np.asarray(body["land"], dtype=bool)
        u = np.array([[np.nan if c is None else c for c in row] for row in body["u"]], dtype=np.float64)
        v = np.array([[np.nan if c is None else c for c in row] for row in body["v"]], dtype=np.float64)
        u[land] = np.nan
        v[land] = np.nan
        lon, lat = body.get("lon"), body.get("lat")
        return cls(
            x=np.asarray(body["x"], dtype=np.float64),
            y=np.asarray(body["y"], dtype=np.float64),
            u=u,
            v=v,
            v_fm=float(body["v_fm"]),
            bounds=dict(body["bounds"]),
            lon=None if lon is None else np.asarray(lon, dtype=np.float64),
            lat=None if lat is None else np.asarray(lat, dtype=np.float64),
        )

    @property
    def land_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) True on land."""
        return np.isnan(self.u)

    @property
    def speed(self) -> FloatArray:
        """(ny, nx) m/s, NaN on land."""
        return np.hypot(self.u, self.v)

    def _nearest(self, points: Any) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        i = np.clip(np.searchsorted(self.x, p[:, 0]), 1, self.x.size - 1)
        j = np.clip(np.searchsorted(self.y, p[:, 1]), 1, self.y.size - 1)
        i -= p[:, 0] - self.x[i - 1] < self.x[i] - p[:, 0]
        j -= p[:, 1] - self.y[j - 1] < self.y[j] - p[:, 1]
        return j, i

    def sample(self, points: Any) -> tuple[FloatArray, NDArray[np.bool_]]:
        """(n, 2) u, v m/s at the nearest lattice node of each point (n, 2) m, and whether that node is land."""
        j, i = self._nearest(points)
        return np.column_stack([self.u[j, i], self.v[j, i]]), self.land_mask[j, i]

    @property
    def geographic(self) -> bool:
        return self.lon is not None and self.lat is not None

    def to_lonlat(self, points: Any) -> FloatArray:
        """(n, 2) m -> (n, 2) degrees, interpolated along each axis between the grid's own (x, lon) and (y, lat) pairs
        (the API's conformal frame is aligned: longitude follows x alone and latitude y alone)."""
        assert self.lon is not None and self.lat is not None, "not a geographic field"
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return np.column_stack([_linear(p[:, 0], self.x, self.lon), _linear(p[:, 1], self.y, self.lat)])

    def lon_to_x(self, lon: float) -> float:
        assert self.lon is not None
        return float(_linear(np.array([lon]), self.lon, self.x)[0])

    def lat_to_y(self, lat: float) -> float:
        assert self.lat is not None
        return float(_linear(np.array([lat]), self.lat, self.y)[0])


def _linear(values: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``b`` as a function of increasing ``a``, linear between the samples and extrapolated from the end ones: the
    API samples the frame's lon (linear in x) and lat (not quite linear in y: the frame is conformal) per axis."""
    v = np.asarray(values, dtype=np.float64)
    out = np.asarray(np.interp(v, a, b), dtype=np.float64)
    lo, hi = v < a[0], v > a[-1]
    out[lo] = b[0] + (v[lo] - a[0]) * (b[1] - b[0]) / (a[1] - a[0])
    out[hi] = b[-1] + (v[hi] - a[-1]) * (b[-1] - b[-2]) / (a[-1] - a[-2])
    return out


def grid_request_shape(bounds: Mapping[str, float], longer_side_cells: int = 240) -> tuple[int, int]:
    """(nx, ny) to ask ``/grid`` for: square cells, ``longer_side_cells`` along the longer side."""
    frame = MapFrame.from_bounds(bounds)
    cell = max(frame.width, frame.height) / longer_side_cells
    return max(2, round(frame.width / cell)), max(2, round(frame.height / cell))


def visible_span(camera_height: float, fov_rad: float, aspect: float = 1.0) -> float:
    """Width of the ground a camera at ``camera_height`` above it sees (same units as the height)."""
    return 2.0 * camera_height * math.tan(fov_rad / 2.0) * max(aspect, 1.0)


def top_down_pose(frame: MapFrame, fov_deg: float = 30.0, margin: float = 1.15, below: float = 0.0) -> Pose:
    """(position, look_at, fov rad) of a near-orthographic north-up map view; it also frames ``below`` scene
    units south of the map (where the departure chart lies).

    viser has no orthographic camera: a narrow field of view from high above is close, and a
    tiny southward offset keeps screen-up pointing north (an exact nadir has no "up").
    """
    w, h = frame.scene_size
    fov = math.radians(fov_deg)
    total, cy = h + below, (h - below) / 2
    height = max(total / 2, w / 2 / (16 / 9)) / math.tan(fov / 2) * margin
    return (w / 2, cy - 0.01 * height, height), (w / 2, cy, 0.0), fov


def perspective_pose(frame: MapFrame) -> Pose:
    """(position, look_at, fov rad): a 3-D view from the south-west, above the map."""
    w, h = frame.scene_size
    return (w * 0.5, -h * 0.9, max(w, h) * 0.8), (w / 2, h / 2, 0.0), math.radians(50.0)
