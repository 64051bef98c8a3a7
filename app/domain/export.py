"""Routes out of FlowRoute: JSON, GeoJSON (RFC 7946), GPX 1.1 and RTZ 1.2, for GIS tools, chart plotters and ECDIS.

One entry point, :func:`render_routes`, serves the CLI (``--format``) and the API (``?format=``
or ``Accept``): it takes the routes as ``Route`` values (``app.domain.routes``, built once by
the rollout or the planner) and returns the document and its media type; no writer recomputes
or parses back what the value holds. Coordinates are lon/lat for routes on a geographic field
and meters of the local frame otherwise; each GeoJSON feature states which in its ``crs`` and
``units`` properties. GPX and RTZ have no metric mode, so they are refused for meter routes: a
chart plotter would put them off the coast of Africa.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from datetime import UTC, datetime
from typing import Any

import numpy as np

from app.domain.errors import Choice, InvalidInput
from app.domain.fields.base import FloatArray
from app.domain.routes import Route
from app.domain.routes.route import UNITS

GPX_NS = "http://www.topografix.com/GPX/1/1"
RTZ_NS = "http://www.cirm.org/RTZ/1/2"
"""RTZ 1.2 (IEC 61174:2015 ed. 4 amendment), the route exchange format of ECDIS."""
FLOWROUTE_NS = "urn:flowroute:rtz:1"
"""The namespace of the elements inside FlowRoute's RTZ extension."""

GEOGRAPHIC_CRS = {"crs": "OGC:CRS84", "units": "degree"}
"""Lon/lat on WGS 84, longitude first: the only CRS RFC 7946 allows."""

METRIC_CRS = {"crs": "local-xy", "units": "m"}
"""The scenario's local metric frame (x east, y north), for synthetic fields (SPEC 1)."""


class RouteFormat(Choice):
    """The route document formats; :data:`MEDIA_TYPES` gives each one's media type."""

    JSON = "json"
    GEOJSON = "geojson"
    GPX = "gpx"
    RTZ = "rtz"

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
    RouteFormat.RTZ: "application/vnd.cirm.rtz+xml",
}


def iso_utc(seconds: float) -> str:
    """A UNIX time as ISO-8601 UTC to the millisecond (``xsd:dateTime``, RFC 3339): ``2024-03-01T10:00:00.000Z``."""
    return datetime.fromtimestamp(round(float(seconds), 3), tz=UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def is_geographic(routes: list[Route]) -> bool:
    """True when every route is on a geographic field (an empty list is not geographic)."""
    return bool(routes) and all(r.geographic for r in routes)


def _coordinates(route: Route, geographic: bool) -> FloatArray:
    if not geographic:
        return route.points
    if route.lonlat is None:
        raise InvalidInput("format", f"the route from {route.path.start} has no lon/lat; it is not on a geographic field")
    return np.round(route.lonlat, 6)  # as the JSON answer's lonlat (~0.1 m)


def _resolve(routes: list[Route], geographic: bool | None) -> bool:
    return is_geographic(routes) if geographic is None else geographic


TOTALS = ("reached", "steps", "effort", "time", "distance", "effort_ratio", "departure", "arrival", "duration", "reason")
"""The route answer's keys each GeoJSON feature carries as properties."""


def to_geojson(
    routes: list[Route], algorithm: str | None = None, geographic: bool | None = None, provenance: dict[str, Any] | None = None
) -> dict[str, Any]:
    """A FeatureCollection with one LineString per route; its totals, clock and CRS in the properties.

    Each feature carries ``point_time`` (s after departure, one per coordinate) and, on a geographic
    field, ``datetimes`` (ISO-8601 UTC, one per coordinate: the moving-features convention); the
    collection carries the answer's ``provenance``.
    ``geographic=None`` decides from the routes (lon/lat when they all carry it). A route that
    never moved (a single point) repeats it, since a LineString needs two positions.
    """
    geo = _resolve(routes, geographic)
    features = []
    for i, route in enumerate(routes):
        coords = _coordinates(route, geo)
        offsets = route.point_time
        times = route.times
        if len(coords) == 1:
            coords, offsets, times = np.vstack([coords, coords]), np.repeat(offsets, 2), np.repeat(times, 2)
        public = route.public
        properties = {
            "algorithm": algorithm,
            "start": [float(v) for v in coords[0]],
            **{key: public[key] for key in TOTALS},
            **(GEOGRAPHIC_CRS if geo else METRIC_CRS),
            "point_time": np.round(offsets, 3).tolist(),
        }
        if route.geographic:
            properties["datetimes"] = [iso_utc(t) for t in times]
        features.append(
            {
                "type": "Feature",
                "id": i + 1,
                "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                "properties": properties,
            }
        )
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if provenance is not None:  # a foreign member (RFC 7946 section 6.1)
        doc["provenance"] = provenance
    return doc


def to_gpx(routes: list[Route], algorithm: str | None = None, provenance: dict[str, Any] | None = None) -> str:
    """GPX 1.1 with one ``<rte>`` per route, as OpenCPN and chart plotters import it; each ``<rtept>``
    carries its ``<time>`` (the ETA on the route's clock); the metadata's extensions carry the ``provenance`` (JSON).

    Raises ``InvalidInput("format", ...)`` unless every route carries lon/lat.
    """
    if not is_geographic(routes):
        raise InvalidInput("format", "GPX needs lon/lat: only routes on a geographic (CMEMS) field can be exported as gpx; use geojson")
    ET.register_namespace("", GPX_NS)
    root = ET.Element(f"{{{GPX_NS}}}gpx", {"version": "1.1", "creator": "FlowRoute"})
    metadata = ET.SubElement(root, f"{{{GPX_NS}}}metadata")
    ET.SubElement(metadata, f"{{{GPX_NS}}}name").text = f"FlowRoute {algorithm or 'routes'}"
    if provenance is not None:
        ET.register_namespace("flowroute", FLOWROUTE_NS)
        extensions = ET.SubElement(metadata, f"{{{GPX_NS}}}extensions")
        ET.SubElement(extensions, f"{{{FLOWROUTE_NS}}}provenance").text = json.dumps(provenance, sort_keys=True)
    label = algorithm or "route"
    for i, route in enumerate(routes):
        path = route.path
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
        for (lon, lat), t in zip(_coordinates(route, True), route.times, strict=True):
            point = ET.SubElement(rte, f"{{{GPX_NS}}}rtept", {"lat": repr(float(lat)), "lon": repr(float(lon))})
            ET.SubElement(point, f"{{{GPX_NS}}}time").text = iso_utc(t)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def to_rtz(routes: list[Route], algorithm: str | None = None, provenance: dict[str, Any] | None = None) -> str:
    """RTZ 1.2 of one route: waypoints where it turns (``Route.thinned``), unique ids 1..n, rhumb-line legs
    (straight in the conformal frame), and a ``calculated`` schedule with each waypoint's ETA on the route's
    clock. The route extension states the thinning's effort error and the bound it was held to, and a
    second one the ``provenance`` (JSON).

    Raises ``InvalidInput("format", ...)`` unless there is exactly one route and it carries lon/lat.
    """
    if not is_geographic(routes):
        raise InvalidInput("format", "RTZ needs lon/lat: only routes on a geographic (CMEMS) field can be exported as rtz; use geojson")
    if len(routes) != 1:
        raise InvalidInput("format", f"an RTZ file holds one route; ask for one start (got {len(routes)})")
    (route,) = routes
    thin = route.thinned
    lonlat = np.round(_coordinates(route, True), 7)[thin.keep]
    times = route.times[thin.keep]
    path = route.path
    ET.register_namespace("", RTZ_NS)
    ET.register_namespace("flowroute", FLOWROUTE_NS)
    root = ET.Element(f"{{{RTZ_NS}}}route", {"version": "1.2"})
    status = "calculated by FlowRoute" + ("" if path.reached else f"; does not reach the goal: {route.reason}")
    ET.SubElement(
        root,
        f"{{{RTZ_NS}}}routeInfo",
        {"routeName": f"FlowRoute {algorithm or 'route'}", "routeAuthor": "FlowRoute", "routeStatus": status},
    )
    waypoints = ET.SubElement(root, f"{{{RTZ_NS}}}waypoints")
    for n, (lon, lat) in enumerate(lonlat, start=1):
        waypoint = ET.SubElement(waypoints, f"{{{RTZ_NS}}}waypoint", {"id": str(n), "revision": "0", "name": f"WP{n:03d}"})
        ET.SubElement(waypoint, f"{{{RTZ_NS}}}position", {"lat": f"{lat:.7f}", "lon": f"{lon:.7f}"})
        if n > 1:  # a waypoint's leg is the one that arrives at it
            ET.SubElement(waypoint, f"{{{RTZ_NS}}}leg", {"geometryType": "Loxodrome"})
    schedule = ET.SubElement(ET.SubElement(root, f"{{{RTZ_NS}}}schedules"), f"{{{RTZ_NS}}}schedule", {"id": "1", "name": "FlowRoute ETA"})
    calculated = ET.SubElement(schedule, f"{{{RTZ_NS}}}calculated")
    for n, t in enumerate(times, start=1):
        ET.SubElement(calculated, f"{{{RTZ_NS}}}scheduleElement", {"waypointId": str(n), ("etd" if n == 1 else "eta"): iso_utc(t)})
    extensions = ET.SubElement(root, f"{{{RTZ_NS}}}extensions")
    extension = ET.SubElement(
        extensions,
        f"{{{RTZ_NS}}}extension",
        {"manufacturer": "FlowRoute", "name": "effort", "version": "1.0"},
    )
    ET.SubElement(
        extension,
        f"{{{FLOWROUTE_NS}}}effort",
        {
            "unit": "m^2/s (time integral of the squared through-water speed)",
            "route": f"{thin.full_effort:.6f}",
            "waypoints": f"{thin.effort:.6f}",
            "relativeError": f"{thin.error:.6g}",
            "bound": f"{thin.bound:g}",
        },
    )
    ET.SubElement(
        extension,
        f"{{{FLOWROUTE_NS}}}thinning",
        {
            "points": str(len(route.points)),
            "waypoints": str(len(thin.keep)),
            "toleranceM": f"{thin.tolerance_m:.3f}",
            "method": "Douglas-Peucker in the frame, no leg across land",
        },
    )
    if provenance is not None:
        about = ET.SubElement(extensions, f"{{{RTZ_NS}}}extension", {"manufacturer": "FlowRoute", "name": "provenance", "version": "1.0"})
        ET.SubElement(about, f"{{{FLOWROUTE_NS}}}provenance").text = json.dumps(provenance, sort_keys=True)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def render_routes(
    routes: list[Route],
    fmt: RouteFormat | str,
    algorithm: str | None = None,
    geographic: bool | None = None,
    provenance: dict[str, Any] | None = None,
    echo: dict[str, Any] | None = None,
) -> tuple[str, str]:
    """The routes as a ``fmt`` document: ``(content, media_type)``, for the CLI and the API.

    ``json`` is the route answer: ``units``, the request's ``echo`` keys (its ``strategy``), ``paths`` (the
    routes' JSON objects) and ``provenance``; ``geojson``, ``gpx`` and ``rtz`` as above, with ``provenance``
    when given. ``geographic`` forces lon/lat (True) or meters (False); None decides from the routes.
    No document carries a bare ``Infinity`` or ``NaN`` (``ValueError``).
    """
    kind = fmt if isinstance(fmt, RouteFormat) else RouteFormat.parse(fmt)
    if kind is RouteFormat.JSON:
        answer = {"units": UNITS, **(echo or {}), "paths": [r.public for r in routes]}
        content = json.dumps(answer if provenance is None else {**answer, "provenance": provenance}, allow_nan=False)
    elif kind is RouteFormat.GEOJSON:
        content = json.dumps(to_geojson(routes, algorithm, geographic, provenance))
    else:
        if geographic is False:
            raise InvalidInput("format", f"{kind.value.upper()} needs lon/lat; it cannot carry metric coordinates")
        content = to_gpx(routes, algorithm, provenance) if kind is RouteFormat.GPX else to_rtz(routes, algorithm, provenance)
    return content, MEDIA_TYPES[kind]
