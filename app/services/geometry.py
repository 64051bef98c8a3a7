"""Obstacles from requests: meter polygons or GeoJSON, validated into domain polygons.

GeoJSON coordinates are lon/lat on a geographic field (converted to the local metric frame)
and meters on a metric one. Only exterior rings are used; a polygon with holes is rejected,
since an obstacle with a navigable hole inside is not something a vessel can reach anyway.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.domain.errors import InvalidInput
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.obstacles import Polygon, validate_polygon


def _finite_ring(ring: Any, where: str) -> list[list[float]]:
    if not isinstance(ring, list):
        raise InvalidInput(where, "must be a list of [x, y] positions")
    out = []
    for i, position in enumerate(ring):
        if not isinstance(position, list | tuple) or len(position) < 2:
            raise InvalidInput(f"{where}[{i}]", "must be a position [x, y]")
        x, y = position[0], position[1]
        for value in (x, y):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidInput(f"{where}[{i}]", "coordinates must be finite numbers")
        out.append([float(x), float(y)])
    return out


def _polygon_rings(coordinates: Any, where: str) -> list[list[float]]:
    if not isinstance(coordinates, list) or not coordinates:
        raise InvalidInput(where, "a Polygon's coordinates are a list of linear rings")
    if len(coordinates) > 1:
        raise InvalidInput(where, "polygons with holes (interior rings) are not supported")
    return _finite_ring(coordinates[0], f"{where}[0]")


def _geometry(geometry: Any, where: str) -> list[tuple[str, list[list[float]]]]:
    if not isinstance(geometry, dict):
        raise InvalidInput(where, "must be a GeoJSON object")
    kind = geometry.get("type")
    if kind == "Polygon":
        return [(f"{where}.coordinates", _polygon_rings(geometry.get("coordinates"), f"{where}.coordinates"))]
    if kind == "MultiPolygon":
        parts = geometry.get("coordinates")
        if not isinstance(parts, list):
            raise InvalidInput(f"{where}.coordinates", "a MultiPolygon's coordinates are a list of polygons")
        return [(f"{where}.coordinates[{i}]", _polygon_rings(p, f"{where}.coordinates[{i}]")) for i, p in enumerate(parts)]
    if kind == "Feature":
        return _geometry(geometry.get("geometry"), f"{where}.geometry")
    if kind == "FeatureCollection":
        features = geometry.get("features")
        if not isinstance(features, list):
            raise InvalidInput(f"{where}.features", "must be a list of Features")
        return [ring for i, f in enumerate(features) for ring in _geometry(f, f"{where}.features[{i}]")]
    raise InvalidInput(f"{where}.type", f"unsupported GeoJSON type {kind!r}; use Polygon, MultiPolygon, Feature or FeatureCollection")


def parse_obstacles(obstacles: Any, geo: GeoFrame | None, where: str = "obstacles") -> list[Polygon]:
    """Validated polygons (k, 2) m from meter polygons or GeoJSON; errors name the exact element."""
    if isinstance(obstacles, dict):
        rings = _geometry(obstacles, where)
        polygons = []
        for name, ring in rings:
            points = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
            if geo is not None:
                points = geo.to_xy(points)
            polygons.append(validate_polygon(name, points))
        return polygons
    if not isinstance(obstacles, list):
        raise InvalidInput(where, "must be a list of polygons or a GeoJSON object")
    return [validate_polygon(f"{where}[{i}]", _finite_ring(p, f"{where}[{i}]")) for i, p in enumerate(obstacles)]
