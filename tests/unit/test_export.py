"""Route export: GeoJSON valid by an RFC 7946 schema, GPX 1.1 parsed back, coordinates round-trip."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from app.cli import main
from app.domain.algorithms.planner import Planner
from app.domain.errors import InvalidInput
from app.domain.export import GPX_NS, MEDIA_TYPES, RouteFormat, render_routes, to_geojson
from app.domain.fields.gridded import GriddedField
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.paths import PathResult
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import Legs, World
from app.domain.routes import Route, build_routes

POSITION = {"type": "array", "minItems": 2, "maxItems": 3, "items": {"type": "number"}}
LONLAT = {"type": "array", "minItems": 2, "prefixItems": [{"minimum": -180, "maximum": 180}, {"minimum": -90, "maximum": 90}]}

# The parts of RFC 7946 our documents use: FeatureCollection > Feature > LineString.
RFC7946_LINESTRINGS = {
    "type": "object",
    "required": ["type", "features"],
    "properties": {
        "type": {"const": "FeatureCollection"},
        "features": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["type", "geometry", "properties"],
                "properties": {
                    "type": {"const": "Feature"},
                    "id": {"type": ["string", "number"]},
                    "properties": {"type": ["object", "null"]},
                    "geometry": {
                        "type": "object",
                        "required": ["type", "coordinates"],
                        "properties": {
                            "type": {"const": "LineString"},
                            "coordinates": {"type": "array", "minItems": 2, "items": POSITION},
                        },
                    },
                },
            },
        },
    },
}

ROUTE_PROPERTIES = {
    "algorithm", "start", "reached", "steps", "effort", "time", "distance", "effort_ratio", "departure", "arrival", "duration",
    "reason", "crs", "units", "point_time",
}  # fmt: skip


def _path(points: list[list[float]], lonlat: list[list[float]] | None = None, ratio: float | None = 1.25) -> Route:
    """A route value as ``build_route`` makes them: 7.5 m^2/s and 3 s a step, departing at 2024-03-01T10:00Z on a geographic field."""
    pts = np.array(points, dtype=np.float64)
    steps = len(points) - 1
    departure = 1_709_287_200.0 if lonlat is not None else 0.0
    legs = Legs(np.full(steps, 7.5), np.arange(steps + 1, dtype=np.float64) * 3.0, np.zeros(steps))
    path = PathResult((pts[0, 0], pts[0, 1]), True, steps, 7.5 * steps, 3.0 * steps, 3.0 * steps, pts, ratio, departure=departure, legs=legs)
    ll = None if lonlat is None else np.array(lonlat, dtype=np.float64)
    return Route(path, 0.0, None, ll, None if ll is None else ll[0])


METRIC = [_path([[10, 20], [12.5, 21.7], [15, 23]]), _path([[80, 10], [82, 12]], ratio=None)]
GEOGRAPHIC = [
    _path([[0, 0], [16e3, 0], [16e3, 16e3]], [[-44.512345, -24.1], [-44.354321, -24.1], [-44.354321, -23.956789]]),
    _path([[5e3, 5e3], [9e3, 9e3]], [[-179.5, 10.25], [-179.45, 10.3]]),
]


def test_metric_geojson_validates_and_keeps_meters() -> None:
    content, media_type = render_routes(METRIC, "geojson", algorithm="qlearning")
    doc = json.loads(content)
    jsonschema.validate(doc, RFC7946_LINESTRINGS)
    assert media_type == "application/geo+json"
    for feature, path in zip(doc["features"], METRIC, strict=True):
        props = feature["properties"]
        assert set(props) == ROUTE_PROPERTIES
        assert (props["crs"], props["units"], props["algorithm"]) == ("local-xy", "m", "qlearning")
        np.testing.assert_allclose(feature["geometry"]["coordinates"], path.points)
        assert props["start"] == list(path.path.start)
        assert (props["effort"], props["steps"], props["reached"]) == (path.path.effort, path.path.steps, path.path.reached)
        assert props["point_time"] == (3.0 * np.arange(len(path.points))).tolist()
    assert doc["features"][1]["properties"]["effort_ratio"] is None


def test_geographic_geojson_is_lonlat() -> None:
    doc = to_geojson(GEOGRAPHIC, "planner")
    jsonschema.validate(doc, RFC7946_LINESTRINGS)
    for feature, path in zip(doc["features"], GEOGRAPHIC, strict=True):
        jsonschema.validate(feature["geometry"]["coordinates"], {"type": "array", "items": LONLAT})
        assert feature["geometry"]["coordinates"] == path.public["lonlat"]  # exact round trip
        assert (feature["properties"]["crs"], feature["properties"]["units"]) == ("OGC:CRS84", "degree")
        assert feature["properties"]["start"] == path.public["lonlat"][0]


def test_geojson_of_a_route_that_never_moved_is_still_a_linestring() -> None:
    doc = to_geojson([_path([[3, 4]])])
    jsonschema.validate(doc, RFC7946_LINESTRINGS)
    assert doc["features"][0]["geometry"]["coordinates"] == [[3.0, 4.0], [3.0, 4.0]]


def test_gpx_parses_back_with_the_same_coordinates() -> None:
    content, media_type = render_routes(GEOGRAPHIC, RouteFormat.GPX, algorithm="dueling_dqn")
    assert media_type == "application/gpx+xml"
    root = ET.fromstring(content.encode())
    ns = {"g": GPX_NS}
    assert root.tag == f"{{{GPX_NS}}}gpx" and root.get("version") == "1.1"
    routes = root.findall("g:rte", ns)
    assert len(routes) == len(GEOGRAPHIC)
    for rte, path in zip(routes, GEOGRAPHIC, strict=True):
        points = [[float(p.get("lon", "nan")), float(p.get("lat", "nan"))] for p in rte.findall("g:rtept", ns)]
        assert points == path.public["lonlat"]
        assert rte.findtext("g:type", namespaces=ns) == "dueling_dqn"
        assert f"effort {path.path.effort:.3f}" in (rte.findtext("g:desc", namespaces=ns) or "")
        # GPX 1.1's sequence: metadata children first, every rtept last.
        tags = [child.tag.split("}")[1] for child in rte]
        assert tags[: tags.index("rtept")] == ["name", "desc", "src", "number", "type"]
        assert set(tags[tags.index("rtept") :]) == {"rtept"}


def test_gpx_and_forced_lonlat_need_geographic_routes() -> None:
    with pytest.raises(InvalidInput) as exc:
        render_routes(METRIC, "gpx")
    assert exc.value.field == "format"
    with pytest.raises(InvalidInput):
        render_routes(METRIC, "geojson", geographic=True)
    with pytest.raises(InvalidInput):
        render_routes(GEOGRAPHIC, "gpx", geographic=False)
    with pytest.raises(InvalidInput) as exc:
        render_routes(METRIC, "kml")
    assert exc.value.field == "format"
    # Forcing meters on geographic routes gives the local frame.
    doc = json.loads(render_routes(GEOGRAPHIC, "geojson", geographic=False)[0])
    np.testing.assert_allclose(doc["features"][0]["geometry"]["coordinates"], GEOGRAPHIC[0].points)


def test_json_is_the_route_answer() -> None:
    about = {"field_id": "f", "flowroute_version": "x"}
    content, media_type = render_routes(METRIC, "json", provenance=about, echo={"strategy": "timed"})
    assert media_type == MEDIA_TYPES[RouteFormat.JSON] == "application/json"
    answer = json.loads(content)
    assert list(answer) == ["units", "strategy", "paths", "provenance"]
    assert answer["paths"] == [json.loads(json.dumps(p.public)) for p in METRIC]
    assert answer["strategy"] == "timed" and answer["provenance"] == about
    assert {"effort", "step_effort", "point_time", "time", "points"} <= set(answer["units"])


SCENARIO = {
    "name": "export-tiny",
    "bounds": {"x_min": 0, "x_max": 40, "y_min": 0, "y_max": 30},
    "vortices": [{"x": 20, "y": 15, "delta": 5, "gamma": 10}],
    "vessel": {"step_length": 3},
    "goal": [35, 25],
    "starts": [[5, 5], [5, 25]],
}


def test_cli_plan_formats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "s.json"
    scenario.write_text(json.dumps(SCENARIO))
    assert main(["plan", str(scenario), "--json"]) == 0
    as_json = json.loads(capsys.readouterr().out)["paths"]
    assert main(["plan", str(scenario), "--format", "geojson"]) == 0
    doc = json.loads(capsys.readouterr().out)
    jsonschema.validate(doc, RFC7946_LINESTRINGS)
    assert len(doc["features"]) == len(as_json) == 2
    for feature, path in zip(doc["features"], as_json, strict=True):
        np.testing.assert_allclose(feature["geometry"]["coordinates"], path["points"], atol=1e-4)
    assert {f["properties"]["algorithm"] for f in doc["features"]} == {"planner"}
    assert main(["plan", str(scenario), "--format", "gpx"]) == 2
    assert "format: GPX needs lon/lat" in capsys.readouterr().err


def test_planner_routes_on_a_geographic_field_round_trip_through_gpx_and_geojson() -> None:
    frame = GeoFrame(-44.0, -24.0)
    x = np.linspace(-40e3, 40e3, 17)
    y = np.linspace(-30e3, 30e3, 13)
    u = np.full((y.size, x.size), 0.3)  # a uniform eastward current
    flow = GriddedField(x, y, u, np.zeros_like(u), geo=frame)
    world = World(flow, (30e3, 20e3), Vessel(step_length=3e3))
    paths = build_routes(Planner(world).routes(np.array([[-30e3, -20e3], [-30e3, 20e3]])), world, planned=True)
    expected = [frame.to_lonlat(p.points) for p in paths]
    doc = json.loads(render_routes(paths, "geojson", "planner")[0])
    jsonschema.validate(doc, RFC7946_LINESTRINGS)
    root = ET.fromstring(render_routes(paths, "gpx", "planner")[0])
    gpx = [[[float(p.get("lon", "nan")), float(p.get("lat", "nan"))] for p in rte.iter(f"{{{GPX_NS}}}rtept")] for rte in root]
    gpx = [route for route in gpx if route]  # <metadata> has no points
    for lonlat, feature, route in zip(expected, doc["features"], gpx, strict=True):
        assert feature["properties"]["crs"] == "OGC:CRS84"
        np.testing.assert_allclose(feature["geometry"]["coordinates"], lonlat, atol=1e-6)
        np.testing.assert_allclose(route, lonlat, atol=1e-6)
        assert np.all((lonlat > [-44.5, -24.5]) & (lonlat < [-43.5, -23.5]))  # near the frame's centre
