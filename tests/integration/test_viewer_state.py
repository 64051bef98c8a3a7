"""The viewer's state logic against the real API, without a browser: ``ViewerState`` over ``FlowRouteClient``.

Also the route answer's contract as a user meets it: the JSON the route service encodes without
re-validation is held to ``PathsOut``/``PathPublic`` here, units, per-step effort and reasons included.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.schemas.paths import PathsOut
from frontend import colors
from frontend import timeline as tl
from frontend.client import FlowRouteClient
from frontend.state import ViewerState, default_starts, field_label
from tests.integration.conftest import wait_for_job
from tests.integration.sandbox import JET_LATS, JET_TIMES, JET_UPLOAD, jet_currents

pytestmark = pytest.mark.parametrize("service", ["sqlite"], indirect=True)

ISLAND = [[50, 45], [60, 45], [60, 55], [50, 55]]


def lamb_field(tag: float, scale: float = 1.0) -> dict[str, Any]:
    return {
        "source": "lamb",
        "name": f"state-{tag}",
        "bounds": {"x_min": 0, "x_max": 120 * scale, "y_min": 0, "y_max": 100 * scale},
        "vortices": [{"x": 30 * scale, "y": 30 * scale, "delta": 10 * scale, "gamma": -50 * scale + tag}],
        "starts": [[10 * scale, 20 * scale], [80 * scale, 10 * scale]],
    }


@pytest.fixture
def api(service: str) -> Iterator[FlowRouteClient]:
    client = FlowRouteClient(service)
    yield client
    client.close()


def create(client: httpx.Client, body: dict[str, Any]) -> dict[str, Any]:
    response = client.post("/v1/fields", json=body)
    assert response.status_code in (200, 201), response.text
    return dict(response.json())


def test_a_new_field_is_offered_and_a_stale_job_list_is_ignored(api: FlowRouteClient, client: httpx.Client) -> None:
    state = ViewerState(api)
    a = create(client, lamb_field(0.25))
    job = client.post("/v1/jobs", json={"field_id": a["id"], "goal": [110, 90], "algorithm": "qlearning", "episodes": 5})
    assert job.status_code == 202, job.text
    state.set_fields(api.fields())
    state.select_field(next(f for f in state.fields if f["id"] == a["id"]))
    assert state.starts == [(10.0, 20.0), (80.0, 10.0)]  # the field's own starts, not the paper's fractions

    b = create(client, lamb_field(0.5, scale=10.0))
    assert state.set_fields(api.fields()) is None  # the shown field stays ...
    assert field_label(b) in state.field_labels  # ... and the new one is offered

    stale = state.fetch_jobs()  # the poller's read of A's jobs, answered after the user chose B
    assert stale is not None and stale[1]
    state.select_field(next(f for f in state.fields if f["id"] == b["id"]))
    assert state.apply_jobs(*stale) is None
    assert state.jobs == [] and state.starts == default_starts(b) == [(100.0, 200.0), (800.0, 100.0)]


def test_routes_rows_and_chart_of_a_trained_job(api: FlowRouteClient, client: httpx.Client) -> None:
    field = create(client, lamb_field(0.75))
    body = {"field_id": field["id"], "goal": [110, 90], "obstacles": [ISLAND], "algorithm": "qlearning", "episodes": 60, "max_steps": 60}
    job = wait_for_job(client, client.post("/v1/jobs", json=body).json()["id"], {"succeeded"}, timeout=180)
    state = ViewerState(api)
    state.set_fields(api.fields())
    state.select_field(next(f for f in state.fields if f["id"] == field["id"]))
    fetched = state.fetch_jobs()
    assert fetched is not None
    update = state.apply_jobs(*fetched, force=True)
    assert update is not None and update.selection and [j["id"] for j in state.selected_jobs()] == [job["id"]]

    assert state.query_routes() is None
    assert len(state.routes[job["id"]]) == 2 and len(state.planner_routes) == 2
    rows = state.route_rows()
    assert [r.start for r in rows] == ["10 m, 20 m", "80 m, 10 m"] * 2  # metres with sensible digits
    assert "refused" in state.add_start(55.0, 50.0) and len(state.starts) == 2  # inside the island
    assert state.add_start(60.0, 15.0) == "Added a start at (60 m, 15 m)." and len(state.routes[job["id"]]) == 3

    chart = state.chart()
    assert chart is not None and chart.episodes[0] == 1 and chart.episodes[-1] == 60
    assert all(np.isfinite(s.values).all() for s in chart.series)  # a NaN blanks uPlot's y range


def test_the_route_answer_states_units_reasons_and_per_step_effort(client: httpx.Client) -> None:
    field = create(client, lamb_field(1.0))
    body = {"goal": [110, 90], "starts": [[10, 20], [80, 10]], "max_steps": 200}
    planned = client.post(f"/v1/fields/{field['id']}/plan", json=body)
    assert planned.status_code == 200, planned.text
    answer = PathsOut.model_validate(planned.json())  # the fast JSON path keeps the documented shape
    assert answer.units["effort"].startswith("m^2/s") and "squared through-water speed" in answer.units["effort"]
    for path in answer.paths:
        assert path.reached and path.reason is None and path.effort_ratio == pytest.approx(1.0)
        assert math.fsum(path.step_effort) == pytest.approx(path.effort, rel=1e-5)
        assert len(path.step_effort) == len(path.points) - 1
        assert path.duration.startswith("PT") and path.distance_to_goal <= 12.0
        assert len(path.point_time) == len(path.points) and path.point_time[0] == 0.0
        assert path.point_time[-1] == pytest.approx(path.time, abs=1e-2) and min(np.diff(path.point_time)) > 0

    job = client.post("/v1/jobs", json={"field_id": field["id"], "goal": [110, 90], "algorithm": "qlearning", "episodes": 3, "max_steps": 15})
    wait_for_job(client, job.json()["id"], {"succeeded"}, timeout=120)
    routes = client.post(f"/v1/jobs/{job.json()['id']}/paths", json={"starts": [[10, 20]]})
    (path,) = PathsOut.model_validate(routes.json()).paths
    assert not path.reached and path.effort_ratio is None  # a route that never arrived has no ratio ...
    assert path.reason == f"max_steps (15) reached at {path.distance_to_goal:.4g} m from the goal"  # ... but a reason
    assert math.fsum(path.step_effort) == pytest.approx(path.effort, rel=1e-5)
    assert np.diff(path.point_time) == pytest.approx(np.full(path.steps, path.time / path.steps), abs=1e-3)  # one dt a step, blocked or not

    evaluation = client.post(f"/v1/jobs/{job.json()['id']}/evaluations", json={"move_vortex": 1, "percent": 10, "starts_lonlat": [[0, 0]]})
    assert evaluation.status_code == 422 and "not geographic" in evaluation.text  # starts_lonlat is accepted, and judged


def test_a_field_with_several_times_is_drawn_and_routed_at_the_chosen_time(
    api: FlowRouteClient, client: httpx.Client, tmp_path: Path
) -> None:
    data = jet_currents(tmp_path / "jet.nc").read_bytes()
    created = client.post("/v1/fields", files={"file": ("jet.nc", data, "application/x-netcdf")}, data=JET_UPLOAD)
    assert created.status_code in (200, 201), created.text
    field = created.json()
    assert field["times"] == list(JET_TIMES)
    body = {"field_id": field["id"], "goal": [60_000, 20_000], "algorithm": "qlearning", "episodes": 5, "max_steps": 40}
    job = wait_for_job(client, client.post("/v1/jobs", json=body).json()["id"], {"succeeded"}, timeout=180)

    state = ViewerState(api)
    state.set_fields(api.fields())
    state.select_field(next(f for f in state.fields if f["id"] == field["id"]))
    axis = state.axis
    assert axis is not None and axis.unit == "h" and axis.span == 48 and axis.marks()[1] == (24.0, "03-02 00h")
    assert state.time == axis.first and "Shown: **2024-03-01 00:00 UTC**" in state.time_markdown()

    def jet_lat() -> float:
        """The latitude of the fastest row of the drawn grid."""
        assert state.grid is not None and state.grid.lat is not None
        return float(state.grid.lat[int(np.nanargmax(state.grid.speed.mean(axis=1)))])

    first = state.grid
    assert jet_lat() == pytest.approx(JET_LATS[0], abs=0.1)
    assert state.set_time(axis.from_slider(24)) and not state.set_time(axis.from_slider(24))
    assert jet_lat() == pytest.approx(JET_LATS[1], abs=0.1)  # the drawn field is the one at the chosen time
    day1 = state.grid
    assert state.set_time(axis.from_slider(12))  # halfway: linear in time, like the kernels
    assert first is not None and day1 is not None and state.grid is not None
    assert np.allclose(state.grid.u, (first.u + day1.u) / 2, atol=2e-6)

    update = state.apply_jobs(*(state.fetch_jobs() or ("", [])), force=True)
    assert update is not None and [j["id"] for j in state.selected_jobs()] == [job["id"]]
    assert state.query_routes() is None and state.routes[job["id"]] and state.planner_routes
    rows = state.route_rows()
    assert {r.departure for r in rows} == {"2024-03-01 00:00"} and all(r.arrival > "2024-03-01 00:00" for r in rows)

    # Vessels: on each route at the shown time, interpolated between its points by their times.
    path = state.routes[job["id"]][0]
    dt = path["time"] / path["steps"]
    assert state.set_time(axis.first + 2.5 * dt)
    (x, y), rgb = state.vessels()[0]
    assert (x, y) == pytest.approx(np.mean(path["points"][2:4], axis=0)) and rgb == colors.route_color("qlearning", "energy")
    assert len(state.vessels()) == len(state.routes[job["id"]]) + len(state.planner_routes)

    # Leave at the shown time: the learned and the planned routes are asked again with that departure.
    assert state.set_time(axis.from_slider(24))
    assert state.depart_at_shown_time() == "Routes leave at 2024-03-02 00:00."
    assert {p["departure"] for p in state.routes[job["id"]] + state.planner_routes} == {JET_TIMES[1]}
    assert {r.departure for r in state.route_rows()} == {"2024-03-02 00:00"}
    assert np.allclose([xy for xy, _ in state.vessels()], [p["points"][0] for p in state.routes[job["id"]] + state.planner_routes])
    state.extend_axis()
    latest = max(tl.to_seconds(p["arrival"]) for p in state.routes[job["id"]] + state.planner_routes)
    assert state.axis is not None and state.axis.last == max(latest, axis.last)  # the slider reaches every arrival
    assert state.set_time(state.axis.last)
    assert np.allclose([xy for xy, _ in state.vessels()], [p["points"][-1] for p in state.routes[job["id"]] + state.planner_routes])
    if state.axis.last > state.axis.snapshots[-1]:  # past the data the API refuses a departure: the viewer says so, keeps its routes
        assert "within the data only" in state.depart_at_shown_time() and state.departure == tl.to_seconds(JET_TIMES[1])


def test_the_grid_at_a_time_and_its_refusals(api: FlowRouteClient, client: httpx.Client) -> None:
    metric = create(client, lamb_field(1.25))
    state = ViewerState(api)
    state.set_fields(api.fields())
    state.select_field(next(f for f in state.fields if f["id"] == metric["id"]))
    assert state.axis is None and state.time is None and state.vessels() == [] and not state.set_time(5.0)  # one time: no slider
    assert client.get(f"/v1/fields/{metric['id']}/grid", params={"nx": 3, "ny": 3, "time": "5"}).status_code == 200
    for bad in ("soon", "nan", "inf"):
        answer = client.get(f"/v1/fields/{metric['id']}/grid", params={"nx": 3, "ny": 3, "time": bad})
        assert answer.status_code == 422 and answer.json()["detail"][0]["loc"] == ["query", "time"], answer.text
    listed = client.get("/v1/fields").json()["items"]
    geographic = next((f for f in listed if f["geo"] is not None), None)
    if geographic is not None:  # the uploaded field of the test above: ISO-8601 only
        answer = client.get(f"/v1/fields/{geographic['id']}/grid", params={"nx": 3, "ny": 3, "time": "12"})
        assert answer.status_code == 422 and "ISO-8601" in answer.text and answer.json()["detail"][0]["loc"] == ["query", "time"]


def test_a_drifting_analytic_field_gets_a_time_axis_and_its_flow_moves_with_it(api: FlowRouteClient, client: httpx.Client) -> None:
    # One vortex drifting east at 0.2 m/s: listed with one time (t = 0), yet its flow changes in time.
    body = {**lamb_field(2.5), "name": "state-drift"}
    body["vortices"] = [{**body["vortices"][0], "drift": [0.2, 0.0]}]
    drifting = create(client, body)
    assert drifting["times"] == [0.0] and drifting["time_varying"] is True  # the API says it moves
    state = ViewerState(api)
    state.set_fields(api.fields())
    state.select_field(next(f for f in state.fields if f["id"] == drifting["id"]))
    axis = state.axis
    assert state.changes_in_time and axis is not None and axis.analytic and axis.data_end is None
    assert (axis.first, axis.window) == (0.0, (0.0, 240.0))  # two crossings of the 120 m side at 1 m/s
    assert "past the data" not in state.time_markdown()

    def centre_x() -> float:
        """The x of the drawn grid's slowest node (a Lamb vortex is still at its centre)."""
        assert state.grid is not None
        j, i = np.unravel_index(int(np.nanargmin(state.grid.speed)), state.grid.speed.shape)
        assert abs(float(state.grid.y[j]) - 30.0) < 1.0
        return float(state.grid.x[i])

    assert centre_x() == pytest.approx(30.0, abs=1.0)
    assert state.set_time(120.0) and state.time == 120.0
    assert centre_x() == pytest.approx(30.0 + 0.2 * 120.0, abs=1.0)  # the closed form's centre, x + u t
    # The same field without drift does not change in time: no axis, no slider.
    static = create(client, lamb_field(2.5))
    assert static["time_varying"] is False
    state.select_field(static)
    assert not state.changes_in_time and state.axis is None and not state.set_time(120.0)
