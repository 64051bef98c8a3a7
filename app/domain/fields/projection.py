"""Geographic <-> local metric frame: equirectangular about the region's centre (SPEC 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.domain.fields.base import FloatArray

EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True)
class GeoFrame:
    """Maps lon/lat (degrees) to x/y (m) about ``(lon0, lat0)``, x east, y north."""

    lon0: float
    lat0: float

    @property
    def _mx(self) -> float:
        return float(np.deg2rad(1.0) * EARTH_RADIUS_M * np.cos(np.deg2rad(self.lat0)))

    @property
    def _my(self) -> float:
        return float(np.deg2rad(1.0) * EARTH_RADIUS_M)

    def to_xy(self, lonlat: FloatArray) -> FloatArray:
        """(n, 2) degrees -> (n, 2) m."""
        p = np.atleast_2d(np.asarray(lonlat, dtype=np.float64))
        return np.column_stack([(p[:, 0] - self.lon0) * self._mx, (p[:, 1] - self.lat0) * self._my])

    def to_lonlat(self, xy: FloatArray) -> FloatArray:
        """(n, 2) m -> (n, 2) degrees."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return np.column_stack([p[:, 0] / self._mx + self.lon0, p[:, 1] / self._my + self.lat0])
