"""The plan answer reports the planner's lattice (cell vs step, coarsening), over real HTTP, on metric and geographic fields;
and on a geographic field its routes' distances are their WGS84 geodesics'."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from app.schemas.paths import LatticeOut, PathsOut
from tests.integration.real_fields import currents_file, upload

pyproj = pytest.importorskip("pyproj")
METRIC_FIELD = {
    "source": "lamb",
    "bounds": {"x_min": 0, "x_max": 100, "y_min": 0, "y_max": 80},
    "vortices": [{"x": 50, "y": 40, "delta": 8, "gamma": 30}],
}


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_plan_reports_its_lattice_on_a_metric_field(client: httpx.Client) -> None:
    field = client.post("/v1/fields", json=METRIC_FIELD).json()
    answer = client.post(f"/v1/fields/{field['id']}/plan", json={"goal": [90, 70], "starts": [[10, 10], [20, 60]]})
    assert answer.status_code == 200, answer.text
    PathsOut.model_validate(answer.json())
    paths = answer.json()["paths"]
    # Default step 3 % of 80 m = 2.4 m; a sixth of a step on a box this small: 0.4 m, 251 x 201 nodes.
    for path in paths:
        assert path["lattice"] == {"cell_m": 0.4, "cell_per_step": 0.1667, "nodes": 251 * 201, "headings": 32, "coarsened": False}


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_plan_on_a_geographic_field_reports_ground_lattice_and_geodesic_distances(client: httpx.Client, tmp_path: Path) -> None:
    created = upload(client, currents_file(tmp_path / "currents.nc", land=[]).read_bytes())
    assert created.status_code == 201, created.text
    body = {"goal_lonlat": [-44.6, -27.1], "starts_lonlat": [[-45.4, -27.4], [-45.3, -27.05]]}
    answer = client.post(f"/v1/fields/{created.json()['id']}/plan", json=body)
    assert answer.status_code == 200, answer.text
    geod = pyproj.Geod(ellps="WGS84")
    for path in answer.json()["paths"]:
        lattice = LatticeOut.model_validate(path["lattice"])
        assert not lattice.coarsened and lattice.cell_per_step <= 0.25 and lattice.headings == 32
        lon, lat = zip(*path["lonlat"], strict=True)
        _, _, legs = geod.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
        assert path["reached"] and path["distance"] == pytest.approx(sum(legs), rel=0.005)


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_timed_routes_report_the_static_lattice(client: httpx.Client) -> None:
    """Issue 19: the time-dependent planner searches the static planner's lattice, and its routes say so."""
    drifting = {**METRIC_FIELD, "vortices": [{"x": 50, "y": 40, "delta": 8, "gamma": 30, "drift": [0.05, 0.0]}]}
    field = client.post("/v1/fields", json=drifting).json()
    answer = client.post(f"/v1/fields/{field['id']}/plan", json={"goal": [90, 70], "starts": [[60, 50]], "strategy": "timed"})
    assert answer.status_code == 200, answer.text
    (path,) = answer.json()["paths"]
    assert path["strategy"] == "timed" and path["reached"]
    assert path["lattice"] == {"cell_m": 0.4, "cell_per_step": 0.1667, "nodes": 251 * 201, "headings": 32, "coarsened": False}
