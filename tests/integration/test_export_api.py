"""Route export over HTTP (issue 7): ``?format=`` or ``Accept`` on /paths and /plan.

GeoJSON is validated by the RFC 7946 schema of the unit tests, GPX is parsed back; both must
carry exactly the lon/lat of the JSON answer. The subprocess SQLite ``service`` trains the job.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import jsonschema
import numpy as np
import pytest

from app.domain.export import GPX_NS
from tests.integration.conftest import wait_for_job
from tests.integration.real_fields import currents_file, upload
from tests.unit.test_export import RFC7946_LINESTRINGS, ROUTE_PROPERTIES

STARTS_LONLAT = [[-45.4, -27.4], [-44.6, -27.45]]
GOAL_LONLAT = [-44.7, -27.1]
METRIC_FIELD = {"source": "lamb", "bounds": {"x_min": 0, "x_max": 100, "y_min": 0, "y_max": 80}, "vortices": [{"x": 50, "y": 40, "delta": 8, "gamma": 30}]}


def gpx_routes(text: str) -> list[tuple[str, list[list[float]]]]:
    """(type, [[lon, lat], ...]) of every ``<rte>``, parsed back from the document."""
    root = ET.fromstring(text)
    assert root.tag == f"{{{GPX_NS}}}gpx" and root.get("version") == "1.1"
    return [
        (rte.findtext(f"{{{GPX_NS}}}type") or "", [[float(p.get("lon", "nan")), float(p.get("lat", "nan"))] for p in rte.iter(f"{{{GPX_NS}}}rtept")])
        for rte in root.iter(f"{{{GPX_NS}}}rte")
    ]


def gpx_times(text: str) -> list[list[datetime]]:
    """The ``<time>`` of every ``<rtept>`` of every ``<rte>``."""
    root = ET.fromstring(text)
    return [
        [datetime.fromisoformat(p.findtext(f"{{{GPX_NS}}}time") or "") for p in rte.iter(f"{{{GPX_NS}}}rtept")]
        for rte in root.iter(f"{{{GPX_NS}}}rte")
    ]


def check_geojson(response: httpx.Response, paths: list[dict[str, Any]], algorithm: str, geographic: bool) -> None:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("application/geo+json")
    doc = json.loads(response.text)
    jsonschema.validate(doc, RFC7946_LINESTRINGS)
    assert len(doc["features"]) == len(paths)
    for feature, path in zip(doc["features"], paths, strict=True):
        props = feature["properties"]
        assert set(props) == ROUTE_PROPERTIES | ({"datetimes"} if geographic else set()) and props["algorithm"] == algorithm
        assert props["point_time"] == path["point_time"]
        if geographic:  # the moving-features clock: one ISO time per coordinate, the departure plus point_time
            depart = datetime.fromisoformat(path["departure"])
            got = [(datetime.fromisoformat(t) - depart).total_seconds() for t in props["datetimes"]]
            np.testing.assert_allclose(got[: len(path["point_time"])], path["point_time"], atol=1e-3)
        assert (props["crs"], props["units"]) == (("OGC:CRS84", "degree") if geographic else ("local-xy", "m"))
        assert props["effort"] == path["effort"] and props["reached"] == path["reached"]
        expected = path["lonlat"] if geographic else path["points"]
        coords = feature["geometry"]["coordinates"]
        np.testing.assert_allclose(coords[: len(expected)], expected, atol=1e-9)


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_job_paths_and_plan_export_on_a_geographic_field(client: httpx.Client, tmp_path: Path) -> None:
    field = upload(client, currents_file(tmp_path / "export.nc").read_bytes()).json()
    job = client.post("/v1/jobs", json={"field_id": field["id"], "goal_lonlat": GOAL_LONLAT, "algorithm": "qlearning", "episodes": 300})
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    wait_for_job(client, job_id, {"succeeded"})
    body = {"starts_lonlat": STARTS_LONLAT}
    paths = client.post(f"/v1/jobs/{job_id}/paths", json=body).json()["paths"]

    check_geojson(client.post(f"/v1/jobs/{job_id}/paths?format=geojson", json=body), paths, "qlearning", geographic=True)
    check_geojson(client.post(f"/v1/jobs/{job_id}/paths", json=body, headers={"accept": "application/geo+json"}), paths, "qlearning", True)
    for gpx in (
        client.post(f"/v1/jobs/{job_id}/paths?format=gpx", json=body),
        client.post(f"/v1/jobs/{job_id}/paths", json=body, headers={"accept": "text/html;q=0.9, application/gpx+xml"}),
    ):
        assert gpx.status_code == 200 and gpx.headers["content-type"].startswith("application/gpx+xml"), gpx.text
        routes = gpx_routes(gpx.text)
        assert [kind for kind, _ in routes] == ["qlearning", "qlearning"]
        for (_, points), path in zip(routes, paths, strict=True):
            np.testing.assert_allclose(points, path["lonlat"], atol=1e-9)
        for times, path in zip(gpx_times(gpx.text), paths, strict=True):  # each point's ETA, on the answer's clock
            depart = datetime.fromisoformat(path["departure"])
            want = [(depart + timedelta(seconds=t)).replace(microsecond=0) for t in path["point_time"]]
            assert [abs((got - w).total_seconds()) <= 1 for got, w in zip(times, want, strict=True)] == [True] * len(want)
            assert times[0] == depart and abs((times[-1] - datetime.fromisoformat(path["arrival"])).total_seconds()) <= 1
    # ?format= wins over Accept; */* and unknown types are the JSON answer.
    assert client.post(f"/v1/jobs/{job_id}/paths?format=json", json=body, headers={"accept": "application/gpx+xml"}).json()["paths"] == paths
    assert client.post(f"/v1/jobs/{job_id}/paths", json=body, headers={"accept": "*/*"}).json()["paths"] == paths
    bad = client.post(f"/v1/jobs/{job_id}/paths?format=kml", json=body)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "format"]

    plan = {"goal_lonlat": GOAL_LONLAT, "starts_lonlat": STARTS_LONLAT}
    planned = client.post(f"/v1/fields/{field['id']}/plan", json=plan).json()["paths"]
    check_geojson(client.post(f"/v1/fields/{field['id']}/plan?format=geojson", json=plan), planned, "planner", geographic=True)
    routes = gpx_routes(client.post(f"/v1/fields/{field['id']}/plan?format=gpx", json=plan).text)
    assert len(routes) == len(planned)
    for (_, points), path in zip(routes, planned, strict=True):
        np.testing.assert_allclose(points, path["lonlat"], atol=1e-9)


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_plan_export_on_a_metric_field(client: httpx.Client) -> None:
    field = client.post("/v1/fields", json=METRIC_FIELD).json()
    plan = {"goal": [90, 70], "starts": [[10, 10], [20, 60]]}
    url = f"/v1/fields/{field['id']}/plan"
    planned = client.post(url, json=plan).json()["paths"]
    assert all("lonlat" not in p for p in planned)
    check_geojson(client.post(f"{url}?format=geojson", json=plan), planned, "planner", geographic=False)
    for refused in (client.post(f"{url}?format=gpx", json=plan), client.post(url, json=plan, headers={"accept": "application/gpx+xml"})):
        assert refused.status_code == 422, refused.text
        assert refused.json()["detail"][0]["loc"] == ["query", "format"] and "lon/lat" in refused.json()["detail"][0]["msg"]
