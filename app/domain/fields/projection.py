"""The geographic frame: lon/lat <-> the local metric frame of SPEC 1, right on the WGS84 ellipsoid.

One frame for every box: conformal (ellipsoidal Mercator) about the box's centre, so headings on
the frame are true headings at every size, and lengths are exact once divided by the scale
factor ``k(y)``, which the kernels take as a per-row table (``GeoFrame.scale_table``). The
equirectangular frame this replaced was off by up to ~30 % east-west on a 70 x 35 degree box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.domain.fields.base import FloatArray

WGS84_A = 6_378_137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E = math.sqrt(WGS84_F * (2.0 - WGS84_F))
MAX_ABS_LATITUDE = 85.0
"""Geographic boxes stay within +-85 degrees: Mercator's scale factor is 11.5 there and infinite at a pole."""
SCALE_TABLE_SPACING = 2_000.0
"""m between rows of the kernels' ``k(y)`` table: linear interpolation is then exact to ~1e-7."""


def _isometric_latitude(lat_rad: FloatArray) -> FloatArray:
    """psi(phi) of the WGS84 ellipsoid: Mercator's northing over the equatorial radius."""
    e = WGS84_E
    s = np.sin(lat_rad)
    return np.asarray(np.arctanh(s) - e * np.arctanh(e * s))


def _prime_vertical_radius(lat_rad: FloatArray) -> FloatArray:
    """N(phi): the radius of curvature across the meridian (a parallel's radius is N cos phi)."""
    return np.asarray(WGS84_A / np.sqrt(1.0 - (WGS84_E * np.sin(lat_rad)) ** 2))


@dataclass(frozen=True)
class GeoFrame:
    """A conformal (ellipsoidal Mercator) metric frame about ``(lon0, lat0)``: x east, y north, m.

    At the centre latitude one frame metre is one metre on the ground; elsewhere the frame is
    stretched by ``k(y) = cos(phi0) N(phi0) / (cos(phi) N(phi))`` in every direction alike
    (conformal), so headings on the frame are true headings and a ground length is a frame
    length divided by ``k``. A vessel step of ``L`` ground metres is ``L * k(y)`` frame metres
    long, and ``ground_length`` integrates ``1 / k`` along a segment. Over a 70 x 35 degree box
    this stays within 0.5 % of WGS84 geodesics for steps up to a few tens of kilometres
    (tests/unit/test_projection.py checks against pyproj.Geod), where an equirectangular frame
    is off by up to ~30 % east-west at the box's edges. Boxes must stay within
    ``MAX_ABS_LATITUDE`` (the frame stretches without bound towards the poles).
    """

    lon0: float
    lat0: float

    @property
    def _r0(self) -> float:
        """Radius of the centre parallel: frame metres per radian of longitude."""
        lat0 = np.deg2rad(self.lat0)
        return float(np.cos(lat0) * _prime_vertical_radius(np.asarray(lat0)))

    def to_xy(self, lonlat: FloatArray) -> FloatArray:
        """(n, 2) degrees -> (n, 2) frame m."""
        p = np.atleast_2d(np.asarray(lonlat, dtype=np.float64))
        r0 = self._r0
        psi0 = _isometric_latitude(np.asarray(np.deg2rad(self.lat0)))
        x = r0 * np.deg2rad(p[:, 0] - self.lon0)
        y = r0 * (_isometric_latitude(np.deg2rad(p[:, 1])) - psi0)
        return np.column_stack([x, y])

    def to_lonlat(self, xy: FloatArray) -> FloatArray:
        """(n, 2) frame m -> (n, 2) degrees (isometric latitude inverted by fixed-point iteration)."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        r0 = self._r0
        psi = p[:, 1] / r0 + _isometric_latitude(np.asarray(np.deg2rad(self.lat0)))
        lat = np.arctan(np.sinh(psi))  # the sphere's inverse: the first guess
        for _ in range(8):
            lat = np.arctan(np.sinh(psi + WGS84_E * np.arctanh(WGS84_E * np.sin(lat))))
        return np.column_stack([np.rad2deg(p[:, 0] / r0) + self.lon0, np.rad2deg(lat)])

    def scale(self, y: FloatArray) -> FloatArray:
        """``k(y)``: frame metres per ground metre at northing ``y`` (1 at the centre latitude)."""
        lat = np.deg2rad(self.to_lonlat(np.column_stack([np.zeros_like(np.asarray(y, dtype=np.float64)), y]))[:, 1])
        return np.asarray(self._r0 / (np.cos(lat) * _prime_vertical_radius(lat)))

    def ground_length(self, a: FloatArray, b: FloatArray, samples: int = 8) -> FloatArray:
        """Ground metres of the frame segments a -> b ((n, 2) each): midpoint rule over ``1 / k``."""
        a = np.atleast_2d(np.asarray(a, dtype=np.float64))
        b = np.atleast_2d(np.asarray(b, dtype=np.float64))
        t = (np.arange(samples) + 0.5) / samples
        ys = a[:, 1:2] + t[None, :] * (b[:, 1:2] - a[:, 1:2])
        inv_k = 1.0 / self.scale(ys.ravel()).reshape(ys.shape)
        return np.asarray(np.hypot(*(b - a).T) * inv_k.mean(axis=1))

    def step(self, xy: FloatArray, heading: FloatArray, length: float) -> FloatArray:
        """Frame positions after ``length`` ground metres along ``heading`` (rad from east) from ``xy`` (n, 2).

        The frame length is ``length * k`` at the step's midpoint (one predictor pass): what the
        kernels' ``env_step`` does in this frame.
        """
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        h = np.asarray(heading, dtype=np.float64)
        d = np.column_stack([np.cos(h), np.sin(h)])
        half = p + 0.5 * length * self.scale(p[:, 1])[:, None] * d
        return np.asarray(p + length * self.scale(half[:, 1])[:, None] * d)

    def scale_table(self, y_min: float, y_max: float) -> tuple[FloatArray, FloatArray]:
        """``k(y)`` every ~``SCALE_TABLE_SPACING`` m over [y_min, y_max] and its geometry [y0, dy]: the
        kernels interpolate it linearly (``kernels.scale_at``) instead of inverting the projection."""
        n = max(2, math.ceil((y_max - y_min) / SCALE_TABLE_SPACING) + 1)
        ys = np.linspace(y_min, y_max, n)
        return np.asarray(self.scale(ys)), np.array([y_min, ys[1] - ys[0]])
