"""How the viewer writes numbers: points (lon/lat or metres), quantities, efforts, and the map's axis tick labels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from frontend.charts import nice_ticks
from frontend.mapframe import FieldGrid, MapFrame

EFFORT_UNIT = "m²/s"
"""Effort is the time integral of the squared through-water speed (SPEC 1 with kappa = 1, beta = 2)."""


def _hemisphere(value: float, pos: str, neg: str) -> str:
    return f"{abs(value):g}°{pos if value >= 0 else neg}"


def axis_labels(bounds: Mapping[str, float], grid: FieldGrid | None = None, target: int = 5) -> list[tuple[tuple[float, float], str]]:
    """Tick labels along the south and west edges: ((x, y) m, text), in lon/lat when ``grid`` is geographic."""
    frame = MapFrame.from_bounds(bounds)
    x0, x1, y0, y1 = frame.x_min, frame.x_min + frame.width, frame.y_min, frame.y_min + frame.height
    labels: list[tuple[tuple[float, float], str]] = []
    if grid is None or not grid.geographic:
        labels += [((x, y0), format_metres(x)) for x in nice_ticks(x0, x1, target)]
        labels += [((x0, y), format_metres(y)) for y in nice_ticks(y0, y1, target) if y != y0]  # the corner has its x label
        return labels
    (lon_lo, lat_lo), (lon_hi, lat_hi) = grid.to_lonlat([[x0, y0], [x1, y1]])
    labels += [((grid.lon_to_x(lon), y0), _hemisphere(lon, "E", "W")) for lon in nice_ticks(float(lon_lo), float(lon_hi), target)]
    labels += [((x0, grid.lat_to_y(lat)), _hemisphere(lat, "N", "S")) for lat in nice_ticks(float(lat_lo), float(lat_hi), target)]
    return labels


def format_metres(value: float) -> str:
    """A coordinate in metres with sensible digits: ``50 m``, ``12.5 m``, ``165.7 km``."""
    if abs(value) >= 10_000:
        return f"{value / 1000:.5g} km"
    return f"{value:.4g} m" if abs(value) < 1000 else f"{value:.0f} m"


def format_lonlat(lon: float, lat: float) -> str:
    """``12.3456°E, 45.6789°N``: four decimals are about 10 m."""
    return f"{abs(lon):.4f}°{'E' if lon >= 0 else 'W'}, {abs(lat):.4f}°{'N' if lat >= 0 else 'S'}"


def format_point(point: Sequence[float], grid: FieldGrid | None = None) -> str:
    """A map point (m) as the user of its field reads it: lon/lat on geographic fields, else metres."""
    if grid is not None and grid.geographic:
        ((lon, lat),) = grid.to_lonlat([point])
        return format_lonlat(float(lon), float(lat))
    return f"{format_metres(float(point[0]))}, {format_metres(float(point[1]))}"


def format_quantity(value: float, unit: str) -> str:
    """Readable at both scales: seconds become min/h/d, meters become km."""
    if unit == "s":
        for limit, div, name in ((120, 1, "s"), (7200, 60, "min"), (172800, 3600, "h")):
            if abs(value) < limit:
                return f"{value / div:.3g} {name}"
        return f"{value / 86400:.3g} d"
    if unit == "m" and abs(value) >= 10_000:
        return f"{value / 1000:.4g} km"
    return f"{value:.4g} {unit}".rstrip()


def format_effort(value: float) -> str:
    """Four significant digits, whole numbers from 10^4 to 10^7 (geographic voyages: ``123456``, not ``1.235e+05``)."""
    return f"{value:.0f}" if 1e4 <= abs(value) < 1e7 else f"{value:.4g}"
