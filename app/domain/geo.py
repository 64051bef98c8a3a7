"""Geography at the edges of the metric core: lon/lat boxes, points, obstacles (metre polygons or
GeoJSON), path lon/lat. The one adapter for all of them: the service and the CLI both use it.

The navigation core works in a local metric frame (SPEC 1). A geographic region is a lon/lat
box mapped to that frame about its centre with :class:`GeoFrame` (conformal: ellipsoidal Mercator); this
module turns what users write in degrees (boxes, goals, starts, GeoJSON obstacles) into
metres, and metres back into lon/lat (``xy_to_lonlat``, which route values use). Every error is an ``InvalidInput`` naming the field.
"""

from __future__ import annotations

import math
import re
from typing import Any, NamedTuple

import numpy as np

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray, FlowField
from app.domain.fields.gridded import GriddedField
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.obstacles import Polygon, validate_polygon


class BBox(NamedTuple):
    """A lon/lat box in degrees, longitudes in [-180, 180], ``lon_min < lon_max``, ``lat_min < lat_max``."""

    lon_min: float
    lat_min: float
    lon_max: float
    lat_max: float

    @property
    def centre(self) -> tuple[float, float]:
        return (self.lon_min + self.lon_max) / 2.0, (self.lat_min + self.lat_max) / 2.0

    @property
    def frame(self) -> GeoFrame:
        """The local metric frame of this region (SPEC 1: about the box centre)."""
        return GeoFrame(*self.centre)

    def to_list(self) -> list[float]:
        return [self.lon_min, self.lat_min, self.lon_max, self.lat_max]


def _finite(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InvalidInput(field, "must be a finite number")
    return float(value)


def wrap_lon(lon: float) -> float:
    """A longitude in [-180, 180): 0-360 files and boxes use the same numbers as CMEMS."""
    return ((lon + 180.0) % 360.0) - 180.0


def parse_bbox(value: Any, field: str = "bbox") -> BBox:
    """``[lon_min, lat_min, lon_max, lat_max]`` (a list or ``"a,b,c,d"``) validated into a :class:`BBox`.

    Boxes given in 0-360 longitudes are moved to [-180, 180]; a box that crosses the
    antimeridian is refused, because the metric frame and the grids here need one
    increasing longitude axis.
    """
    if isinstance(value, str):
        try:
            value = [float(p) for p in value.split(",")]
        except ValueError:
            raise InvalidInput(field, f"expected LON_MIN,LAT_MIN,LON_MAX,LAT_MAX, got {value!r}") from None
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        raise InvalidInput(field, "must be [lon_min, lat_min, lon_max, lat_max]")
    lon_min, lat_min, lon_max, lat_max = (_finite(v, f"{field}[{i}]") for i, v in enumerate(value))
    if not (-90.0 <= lat_min < lat_max <= 90.0):
        raise InvalidInput(field, f"latitudes must satisfy -90 <= lat_min < lat_max <= 90 (got {lat_min:g}, {lat_max:g})")
    if not (-180.0 <= lon_min <= 360.0 and -180.0 <= lon_max <= 360.0):
        raise InvalidInput(field, f"longitudes must lie in [-180, 360] (got {lon_min:g}, {lon_max:g})")
    if lon_min >= lon_max:
        raise InvalidInput(field, f"lon_min must be below lon_max (no boxes across the antimeridian; got {lon_min:g}, {lon_max:g})")
    if lon_max > 180.0:
        if lon_min < 180.0:
            raise InvalidInput(field, "the box crosses the antimeridian (180 degrees), which is not supported")
        lon_min, lon_max = lon_min - 360.0, lon_max - 360.0
    return BBox(lon_min, lat_min, lon_max, lat_max)


def lonlat_to_xy(frame: GeoFrame, lonlat: Any, field: str, many: bool = False) -> FloatArray:
    """Validate one ``[lon, lat]`` pair (or, with ``many``, a list of them) and map to (n, 2) m."""
    if isinstance(lonlat, np.ndarray):
        lonlat = lonlat.tolist()
    if many and not isinstance(lonlat, (list, tuple)):
        raise InvalidInput(field, "must be a list of [lon, lat] pairs")
    pairs = lonlat if many else [lonlat]
    out = np.empty((len(pairs), 2))
    for i, pair in enumerate(pairs):
        name = f"{field}[{i}]" if many else field
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise InvalidInput(name, "must be a [lon, lat] pair")
        lon, lat = _finite(pair[0], name), _finite(pair[1], name)
        if not -90.0 <= lat <= 90.0:
            raise InvalidInput(name, f"latitude {lat:g} is outside [-90, 90]")
        if not -360.0 <= lon <= 360.0:
            raise InvalidInput(name, f"longitude {lon:g} is outside [-360, 360] (-180..180 or 0..360)")
        # The wrapped longitude nearest the frame's centre, so 0-360 input lands in the box.
        out[i] = (frame.lon0 + wrap_lon(lon - frame.lon0), lat)
    return frame.to_xy(out)


def xy_to_lonlat(frame: GeoFrame, xy: FloatArray) -> FloatArray:
    """(n, 2) m -> (n, 2) degrees, longitudes in [-180, 180)."""
    lonlat = frame.to_lonlat(xy)
    lonlat[:, 0] = (lonlat[:, 0] + 180.0) % 360.0 - 180.0
    return lonlat


def lonlat_text(frame: GeoFrame, point: Any) -> str:
    """``(12.3456°E, 45.6789°N)``: a point (m) as a user of a geographic field wrote it."""
    lon, lat = xy_to_lonlat(frame, np.asarray(point, dtype=np.float64).reshape(1, 2))[0]
    return f"({abs(lon):.4f}°{'E' if lon >= 0 else 'W'}, {abs(lat):.4f}°{'N' if lat >= 0 else 'S'})"


_POINT = re.compile(r"^\([^()]*\)")


def in_lonlat(exc: InvalidInput, frame: GeoFrame | None, point: Any) -> InvalidInput:
    """The error about ``point`` with its metres replaced by lon/lat on a geographic field."""
    if frame is None or not _POINT.match(exc.reason):
        return exc
    return InvalidInput(exc.field, _POINT.sub(lonlat_text(frame, point), exc.reason, count=1))


Named = tuple[str, Polygon]
"""A polygon (k, 2) m and the request field it came from (errors name it)."""


def _ring(frame: GeoFrame | None, ring: Any, field: str) -> Polygon:
    if not isinstance(ring, (list, tuple)) or len(ring) < 4:
        raise InvalidInput(field, "a linear ring needs at least 4 positions (closed: first == last)")
    positions = []
    for i, pos in enumerate(ring):
        if not isinstance(pos, (list, tuple)) or not 2 <= len(pos) <= 3:
            raise InvalidInput(f"{field}[{i}]", "a position is [lon, lat] or [lon, lat, altitude] ([x, y] m on a metric field)")
        positions.append((_finite(pos[0], f"{field}[{i}]"), _finite(pos[1], f"{field}[{i}]")))
        if len(pos) == 3:
            _finite(pos[2], f"{field}[{i}]")  # an altitude is ignored, but it must be one (RFC 7946: a number)
    if positions[0] != positions[-1]:
        raise InvalidInput(field, "a linear ring must be closed (its first and last positions equal)")
    xy = np.asarray(positions, dtype=np.float64) if frame is None else lonlat_to_xy(frame, positions, field, many=True)
    return validate_polygon(field, xy)


def _polygon(frame: GeoFrame | None, coordinates: Any, field: str) -> Named:
    if not isinstance(coordinates, (list, tuple)) or not coordinates:
        raise InvalidInput(field, "a Polygon's coordinates are a list of linear rings")
    if len(coordinates) > 1:
        raise InvalidInput(f"{field}[1]", "polygons with holes are not supported; give the water inside as a separate region")
    return f"{field}[0]", _ring(frame, coordinates[0], f"{field}[0]")


def _geometry(frame: GeoFrame | None, geometry: Any, field: str) -> list[Named]:
    if not isinstance(geometry, dict):
        raise InvalidInput(field, "must be a GeoJSON object")
    kind = geometry.get("type")
    if kind == "Polygon":
        return [_polygon(frame, geometry.get("coordinates"), f"{field}.coordinates")]
    if kind == "MultiPolygon":
        coords = geometry.get("coordinates")
        if not isinstance(coords, (list, tuple)):
            raise InvalidInput(f"{field}.coordinates", "a MultiPolygon's coordinates are a list of polygons")
        return [_polygon(frame, c, f"{field}.coordinates[{i}]") for i, c in enumerate(coords)]
    if kind == "GeometryCollection":
        members = geometry.get("geometries")
        if not isinstance(members, list):
            raise InvalidInput(f"{field}.geometries", "must be a list of geometries")
        return [p for i, g in enumerate(members) for p in _geometry(frame, g, f"{field}.geometries[{i}]")]
    if kind == "Feature":
        if geometry.get("geometry") is None:
            return []  # a Feature without geometry (RFC 7946 allows null) blocks nothing
        return _geometry(frame, geometry["geometry"], f"{field}.geometry")
    if kind == "FeatureCollection":
        features = geometry.get("features")
        if not isinstance(features, list):
            raise InvalidInput(f"{field}.features", "must be a list of Features")
        out = []
        for i, feature in enumerate(features):
            if not isinstance(feature, dict) or feature.get("type") != "Feature":
                raise InvalidInput(f"{field}.features[{i}]", "must be a GeoJSON Feature")
            out += _geometry(frame, feature, f"{field}.features[{i}]")
        return out
    raise InvalidInput(f"{field}.type", f"unsupported GeoJSON type {kind!r}; use Polygon, MultiPolygon, Feature or FeatureCollection")


def geojson_obstacles(geojson: Any, frame: GeoFrame | None, field: str = "obstacles") -> tuple[Polygon, ...]:
    """GeoJSON obstacles -> simple polygons (k, 2) m: lon/lat (RFC 7946 order, 0-360 wrapped) in
    ``frame``, or metres when ``frame`` is None (a synthetic field)."""
    return tuple(p for _, p in _geometry(frame, geojson, field))


def _metre_polygon(ring: Any, field: str) -> Polygon:
    if not isinstance(ring, (list, tuple)):
        raise InvalidInput(field, "must be a list of [x, y] vertices")
    vertices = []
    for i, pos in enumerate(ring):
        if not isinstance(pos, (list, tuple)) or len(pos) != 2:
            raise InvalidInput(f"{field}[{i}]", "must be a vertex [x, y] (m)")
        vertices.append((_finite(pos[0], f"{field}[{i}]"), _finite(pos[1], f"{field}[{i}]")))
    return validate_polygon(field, vertices)


def clip_to_box(poly: Polygon, box: FloatArray) -> Polygon:
    """Sutherland-Hodgman clip of ``poly`` to the rectangle ``[x_min, x_max, y_min, y_max]``: what
    lies beyond the workspace blocks nothing, and a vertex at 1e9 m would make rasterising its
    edges allocate without bound."""
    out = np.asarray(poly, dtype=np.float64)
    for axis, limit, keep_below in ((0, box[0], False), (0, box[1], True), (1, box[2], False), (1, box[3], True)):
        if len(out) == 0:
            break
        inside = out[:, axis] <= limit if keep_below else out[:, axis] >= limit
        points: list[FloatArray] = []
        for i in range(len(out)):
            a, b = out[i - 1], out[i]
            a_in, b_in = inside[i - 1], inside[i]
            if a_in != b_in:
                t = (limit - a[axis]) / (b[axis] - a[axis])
                points.append(a + t * (b - a))
            if b_in:
                points.append(b)
        out = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return out


def parse_obstacles(obstacles: Any, frame: GeoFrame | None, bounds: Bounds | None = None, field: str = "obstacles") -> list[Polygon]:
    """The one obstacle adapter: a list of metre polygons, or GeoJSON (lon/lat on a geographic
    field, metres on a synthetic one), as validated simple polygons (k, 2) m.

    With ``bounds``, each polygon is clipped to the workspace (plus a margin of 1 % of its size),
    and one that does not reach the workspace is refused: it would block nothing, or the edge
    cells where it was clamped.
    """
    if isinstance(obstacles, dict):
        named = _geometry(frame, obstacles, field)
    elif isinstance(obstacles, (list, tuple)):
        named = [(f"{field}[{i}]", _metre_polygon(p, f"{field}[{i}]")) for i, p in enumerate(obstacles)]
    else:
        raise InvalidInput(field, "must be a list of polygons or a GeoJSON object")
    if bounds is None:
        return [p for _, p in named]
    margin = 0.01 * max(bounds.width, bounds.height)
    box = np.array([bounds.x_min - margin, bounds.x_max + margin, bounds.y_min - margin, bounds.y_max + margin])
    out = []
    for name, poly in named:
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        if hi[0] < bounds.x_min or lo[0] > bounds.x_max or hi[1] < bounds.y_min or lo[1] > bounds.y_max:
            where = "lon/lat" if frame is not None else "metres"
            raise InvalidInput(name, f"the polygon lies entirely outside the field's workspace (check its {where} and axis order)")
        inside = bool(np.all((poly >= box[[0, 2]]) & (poly <= box[[1, 3]])))
        out.append(poly if inside else validate_polygon(name, clip_to_box(poly, box)))
    return out


def field_frame(flow: FlowField) -> GeoFrame | None:
    """The geographic frame of a field, or None for a synthetic (metre) field."""
    return flow.geo if isinstance(flow, GriddedField) else None


def resolve_geographic_keys(data: Any) -> Any:
    """Rewrite a scenario's ``goal_lonlat``, ``starts_lonlat`` and ``obstacles_geojson`` into metres.

    The frame is the one the field uses: the centre of ``field.bbox``. The metre keys and the
    lon/lat keys are exclusive (``goal`` or ``goal_lonlat``, ``starts`` or ``starts_lonlat``),
    so a scenario has one source of truth; GeoJSON obstacles are appended to ``obstacles``.
    Documents without these keys are returned unchanged.
    """
    keys = ("goal_lonlat", "starts_lonlat", "obstacles_geojson")
    if not isinstance(data, dict) or not any(k in data for k in keys):
        return data
    spec = data.get("field")
    if not isinstance(spec, dict) or "bbox" not in spec:
        raise InvalidInput("scenario.field.bbox", "lon/lat goals, starts and obstacles need a geographic field with a bbox")
    frame = parse_bbox(spec["bbox"], "scenario.field.bbox").frame
    out = dict(data)
    for geo_key, xy_key in (("goal_lonlat", "goal"), ("starts_lonlat", "starts")):
        if geo_key not in out:
            continue
        if xy_key in out:
            raise InvalidInput(f"scenario.{geo_key}", f"give either {xy_key} (m) or {geo_key} (degrees), not both")
        many = geo_key == "starts_lonlat"
        xy = lonlat_to_xy(frame, out.pop(geo_key), f"scenario.{geo_key}", many=many)
        out[xy_key] = xy.tolist() if many else xy[0].tolist()
    if "obstacles_geojson" in out:
        polygons = geojson_obstacles(out.pop("obstacles_geojson"), frame, "scenario.obstacles_geojson")
        existing = out.get("obstacles", [])
        if not isinstance(existing, list):
            raise InvalidInput("scenario.obstacles", "must be a list of polygons")
        out["obstacles"] = [*existing, *(p.tolist() for p in polygons)]
    return out
