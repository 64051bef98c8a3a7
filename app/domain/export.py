"""Routes out of FlowRoute: JSON, GeoJSON (RFC 7946) and GPX 1.1, for GIS tools and chart plotters.

One entry point, :func:`render_routes`, serves the CLI (``--format``) and the API (``?format=``
or ``Accept``): it takes the routes as ``PathResult`` s and returns the document and its media
type. Coordinates are lon/lat when the routes carry ``extra["lonlat"]`` (routes on a geographic
field, see ``app.domain.geo.with_lonlat``) and meters of the local frame otherwise; each
GeoJSON feature states which in its ``crs`` and ``units`` properties. GPX has no metric mode,
so it is refused for meter routes: a chart plotter would put them off the coast of Africa.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np

from app.domain.errors import Choice, InvalidInput
from app.domain.fields.base import FloatArray
from app.domain.navigation.paths import PathResult

GPX_NS = "http://www.topografix.com/GPX/1/1"

GEOGRAPHIC_CRS = {"crs": "OGC:CRS84", "units": "degree"}
"""Lon/lat on WGS 84, longitude first: the only CRS RFC 7946 allows."""

METRIC_CRS = {"crs": "local-xy", "units": "m"}
"""The scenario's local metric frame (x east, y north), for synthetic fields (SPEC 1)."""


class RouteFormat(Choice):
    """The route document formats; :data:`MEDIA_TYPES` gives each one's media type."""

    JSON = "json"
    GEOJSON = "geojson"
    GPX = "gpx"

    @classmethod
    def field_name(cls) -> str:
        return "format"

    @classmethod
    def _missing_(cls, value: object) -> RouteFormat | None:
        """Formats are case-blind (``?format=GeoJSON``)."""
        return cls.__members__.get(value.upper()) if isinstance(value, str) else None


MEDIA_TYPES = {
    RouteFormat.JSON: "application/json",
    RouteFormat.GEOJSON: "application/geo+json",
    RouteFormat.GPX: "application/gpx+xml",
}


def _lonlat(path: PathResult) -> FloatArray | None:
    raw = path.extra.get("lonlat")
    return None if raw is None else np.asarray(raw, dtype=np.float64).reshape(-1, 2)


def is_geographic(paths: list[PathResult]) -> bool:
    """True when every route carries lon/lat (an empty list is not geographic)."""
    return bool(paths) and all(_lonlat(p) is not None for p in paths)


def _coordinates(path: PathResult, geographic: bool) -> FloatArray:
    if not geographic:
        return np.asarray(path.points, dtype=np.float64).reshape(-1, 2)
    lonlat = _lonlat(path)
    if lonlat is None:
        raise InvalidInput("format", f"the route from {path.start} has no lon/lat; it is not on a geographic field")
    return lonlat


def _resolve(paths: list[PathResult], geographic: bool | None) -> bool:
    return is_geographic(paths) if geographic is None else geographic


def to_geojson(paths: list[PathResult], algorithm: str | None = None, geographic: bool | None = None) -> dict[str, Any]:
    """A FeatureCollection with one LineString per route; metrics and CRS in the properties.

    ``geographic=None`` decides from the routes (lon/lat when they all carry it). A route that
    never moved (a single point) repeats it, since a LineString needs two positions.
    """
    geo = _resolve(paths, geographic)
    features = []
    for i, path in enumerate(paths):
        coords = _coordinates(path, geo)
        if len(coords) == 1:
            coords = np.vstack([coords, coords])
        d = path.to_dict()
        properties = {
            "algorithm": algorithm,
            "start": [float(v) for v in coords[0]],
            **{key: d[key] for key in ("reached", "steps", "effort", "time", "distance", "effort_ratio")},
            **(GEOGRAPHIC_CRS if geo else METRIC_CRS),
        }
        features.append(
            {
                "type": "Feature",
                "id": i + 1,
                "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                "properties": properties,
            }
        )
    return {"type": "FeatureCollection", "features": features}


def to_gpx(paths: list[PathResult], algorithm: str | None = None) -> str:
    """GPX 1.1 with one ``<rte>`` per route, as OpenCPN and chart plotters import it; each ``<rtept>``
    carries its ``<time>`` when the route answer gave its clock (the API's routes).

    Raises ``InvalidInput("format", ...)`` unless every route carries lon/lat.
    """
    if not is_geographic(paths):
        raise InvalidInput("format", "GPX needs lon/lat: only routes on a geographic (CMEMS) field can be exported as gpx; use geojson")
    ET.register_namespace("", GPX_NS)
    root = ET.Element(f"{{{GPX_NS}}}gpx", {"version": "1.1", "creator": "FlowRoute"})
    metadata = ET.SubElement(root, f"{{{GPX_NS}}}metadata")
    ET.SubElement(metadata, f"{{{GPX_NS}}}name").text = f"FlowRoute {algorithm or 'routes'}"
    label = algorithm or "route"
    for i, path in enumerate(paths):
        rte = ET.SubElement(root, f"{{{GPX_NS}}}rte")
        ratio = "-" if path.effort_ratio is None else f"{path.effort_ratio:.3f}"
        # GPX 1.1 fixes the child order: name, cmt, desc, src, link, number, type, extensions, rtept.
        ET.SubElement(rte, f"{{{GPX_NS}}}name").text = f"{label} {i + 1}"
        ET.SubElement(rte, f"{{{GPX_NS}}}desc").text = (
            f"effort {path.effort:.3f} m^2/s (time integral of the squared through-water speed), time {path.time:.0f} s, "
            f"distance {path.distance / 1000:.3f} km, "
            f"steps {path.steps}, reached {'yes' if path.reached else 'no'}, effort_ratio {ratio}"
        )
        ET.SubElement(rte, f"{{{GPX_NS}}}src").text = "FlowRoute"
        ET.SubElement(rte, f"{{{GPX_NS}}}number").text = str(i + 1)
        if algorithm:
            ET.SubElement(rte, f"{{{GPX_NS}}}type").text = algorithm
        times = _point_times(path)
        for j, (lon, lat) in enumerate(_coordinates(path, True)):
            point = ET.SubElement(rte, f"{{{GPX_NS}}}rtept", {"lat": repr(float(lat)), "lon": repr(float(lon))})
            if times is not None:
                ET.SubElement(point, f"{{{GPX_NS}}}time").text = times[j]
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _point_times(path: PathResult) -> list[str] | None:
    """The UTC time at each route point (``xsd:dateTime``, a chart plotter's ETA), from the route answer's ISO
    ``departure`` and per-point ``point_time`` s; None when the route does not carry them."""
    departure, offsets = path.extra.get("departure"), path.extra.get("point_time")
    if not isinstance(departure, str) or offsets is None:
        return None
    start = datetime.fromisoformat(departure).astimezone(UTC)
    return [(start + timedelta(seconds=float(s))).strftime("%Y-%m-%dT%H:%M:%SZ") for s in offsets]


def render_routes(
    paths: list[PathResult], fmt: RouteFormat | str, algorithm: str | None = None, geographic: bool | None = None
) -> tuple[str, str]:
    """The routes as a ``fmt`` document: ``(content, media_type)``, for the CLI and the API.

    ``json`` is the list of ``PathResult.to_dict()``; ``geojson`` and ``gpx`` as above.
    ``geographic`` forces lon/lat (True) or meters (False); None decides from the routes.
    """
    kind = fmt if isinstance(fmt, RouteFormat) else RouteFormat.parse(fmt)
    if kind is RouteFormat.JSON:
        content = json.dumps([p.to_dict() for p in paths])
    elif kind is RouteFormat.GEOJSON:
        content = json.dumps(to_geojson(paths, algorithm, geographic))
    else:
        if geographic is False:
            raise InvalidInput("format", "GPX needs lon/lat; it cannot carry metric coordinates")
        content = to_gpx(paths, algorithm)
    return content, MEDIA_TYPES[kind]
