"""The HTTP contract against a running server, on SQLite and on PostgreSQL."""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest

from app.domain.algorithms.policy import TabularPolicy, policy_from_bytes
from tests.integration.conftest import server_log_tail, unique_field, wait_for_job

GOAL = [110, 90]
ISLAND = [[50, 45], [60, 45], [60, 55], [50, 55]]
STARTS = [[10, 20], [12, 80], [20, 85], [80, 10]]


def test_health_readiness_and_demo_field(client: httpx.Client) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    deadline = time.monotonic() + 30
    while (ready := client.get("/readyz")).status_code != 200 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ready.status_code == 200 and ready.json()["workers"] >= 1
    names = [f["name"] for f in client.get("/v1/fields").json()["items"]]
    assert "paper-exp1" in names
    assert client.get("/openapi.json").json()["paths"]["/v1/jobs"]


def test_fields_are_idempotent_and_sampled_without_nan(client: httpx.Client) -> None:
    body = {
        "source": "lamb",
        "bounds": {"x_min": 0, "x_max": 50, "y_min": 0, "y_max": 40},
        "vortices": [{"x": 20, "y": 20, "delta": 5, "gamma": 30}],
    }
    first = client.post("/v1/fields", json=body)
    again = client.post("/v1/fields", json={**body, "name": "same physics"})
    assert first.status_code == 201 and again.status_code == 200
    field = first.json()
    assert again.json()["id"] == field["id"]
    assert field["grid_shape"] == [48, 60] and field["geo"] is None and field["v_fm"] > 0
    assert client.get(f"/v1/fields/{field['id']}").json() == field
    grid = client.get(f"/v1/fields/{field['id']}/grid", params={"nx": 30, "ny": 20})
    assert grid.status_code == 200
    data = json.loads(grid.text, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert len(data["x"]) == 30 and len(data["y"]) == 20 and np.asarray(data["u"]).shape == (20, 30)
    assert not any(any(row) for row in data["land"])
    assert client.get(f"/v1/fields/{field['id']}/grid", params={"nx": 401}).status_code == 422


def test_submit_poll_succeed_then_route(client: httpx.Client) -> None:
    field_id = unique_field(client, 0.1)
    body = {
        "field_id": field_id,
        "goal": GOAL,
        "obstacles": [ISLAND],
        "algorithm": "qlearning",
        "reward": "energy",
        "episodes": 3000,
        "seed": 1,
    }
    submitted = client.post("/v1/jobs", json=body)
    assert submitted.status_code == 202, submitted.text
    job = submitted.json()
    assert job["status"] == "queued" and job["vessel"] == {"speed": 1.0, "step_length": 3.0}
    job = wait_for_job(client, job["id"], {"succeeded"})
    assert job["progress"]["episodes_done"] == 3000 and job["attempts"] == 1
    assert job["wall_seconds"] > 0 and job["final_return"] is not None and job["finished_at"] >= job["started_at"]

    paths = client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": STARTS})
    assert paths.status_code == 200, paths.text
    routes = paths.json()["paths"]
    assert [r["start"] for r in routes] == STARTS
    for r in routes:
        assert {"reached", "steps", "effort", "time", "distance", "points", "effort_ratio"} <= set(r)
        assert r["points"][0] == r["start"] and "lonlat" not in r
    assert any(r["reached"] and r["effort_ratio"] >= 0.99 for r in routes)

    plan = client.post(f"/v1/fields/{field_id}/plan", json={"goal": GOAL, "obstacles": [ISLAND], "starts": STARTS}).json()["paths"]
    assert all(p["reached"] and p["effort_ratio"] == 1.0 for p in plan)
    for r, p in zip(routes, plan, strict=True):
        if r["reached"]:
            assert r["effort_ratio"] == pytest.approx(r["effort"] / p["effort"], rel=1e-4)

    evaluation = client.post(f"/v1/jobs/{job['id']}/evaluations", json={"move_vortex": 4, "percent": 20})
    assert evaluation.status_code == 200, evaluation.text
    moved = evaluation.json()["field"]["vortices"][3]
    assert moved["x"] > 70 and moved["y"] < 30 and len(evaluation.json()["paths"]) == 4
    about = evaluation.json()["provenance"]  # the job's field by its analytic parameters, the request (which vortex, how far) hashed
    assert about["field_id"] == field_id and about["source"]["source"] == "lamb" and about["data_span"] is None
    assert [v["gamma"] for v in about["source"]["vortices"]] == [-50, 50, 50, pytest.approx(50.1)]  # unique_field(client, 0.1)

    curve = client.get(f"/v1/jobs/{job['id']}/curve").json()
    assert len(curve["episodes"]) == len(curve["returns"]) == len(curve["smoothed"]) == 2000
    assert curve["episodes"][0] == 1 and curve["episodes"][-1] == 3000

    policy = client.get(f"/v1/jobs/{job['id']}/policy")
    assert policy.headers["content-type"] == "application/octet-stream"
    loaded = policy_from_bytes(policy.content)
    assert isinstance(loaded, TabularPolicy) and loaded.q.shape == (35, 35, 16)

    listed = client.get("/v1/jobs", params={"field_id": field_id, "status": "succeeded"}).json()
    assert listed["count"] == 1 and listed["items"][0]["id"] == job["id"]


def test_inline_field_and_geojson_obstacles(client: httpx.Client) -> None:
    field = {
        "source": "lamb",
        "bounds": {"x_min": 0, "x_max": 60, "y_min": 0, "y_max": 60},
        "vortices": [{"x": 30, "y": 30, "delta": 8, "gamma": 20}],
    }
    geojson = {
        "type": "FeatureCollection",
        "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [[[20, 20], [25, 20], [25, 25], [20, 20]]]}}],
    }
    response = client.post("/v1/jobs", json={"field": field, "goal": [50, 50], "obstacles": geojson, "algorithm": "sarsa", "episodes": 300})
    assert response.status_code == 202, response.text
    job = response.json()
    assert job["obstacles"] == [[[20.0, 20.0], [25.0, 20.0], [25.0, 25.0]]]
    again = client.post("/v1/fields", json=field)
    assert again.status_code == 200 and again.json()["id"] == job["field_id"]
    wait_for_job(client, job["id"], {"succeeded"})


def test_batch_reports_seed_statistics(client: httpx.Client) -> None:
    field_id = unique_field(client, 0.2)
    body = {"field_id": field_id, "goal": GOAL, "algorithms": ["qlearning", "sarsa"], "rewards": ["energy"], "seeds": 3, "episodes": 400}
    created = client.post("/v1/batches", json=body)
    assert created.status_code == 202, created.text
    batch = created.json()
    assert batch["status"] == "queued" and len(batch["job_ids"]) == 6
    for job_id in batch["job_ids"]:
        wait_for_job(client, job_id, {"succeeded"})
    report = client.get(f"/v1/batches/{batch['id']}").json()
    assert report["status"] == "succeeded" and report["counts"] == {"succeeded": 6}
    assert sorted(j["seed"] for j in report["jobs"]) == [0, 0, 1, 1, 2, 2]
    stats = {(s["algorithm"], s["reward"]): s for s in report["statistics"]}
    assert set(stats) == {("qlearning", "energy"), ("sarsa", "energy")}
    for s in stats.values():
        assert s["n_seeds"] == 3 and len(s["per_seed"]) == 3 and s["ci95"][0] <= s["mean"] <= s["ci95"][1]
    assert client.get("/v1/jobs", params={"batch_id": batch["id"]}).json()["count"] == 6


@pytest.mark.alone
def test_cancel_running_job_stops_training(client: httpx.Client) -> None:
    field_id = unique_field(client, 0.3)
    job = client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 400000}).json()
    assert client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": STARTS}).status_code == 409
    running = wait_for_job(client, job["id"], {"running"}, check=lambda j: j["progress"]["episodes_done"] > 0)["progress"]
    # The measured speed and the time left ride with the progress (issue 20).
    assert running["episodes_per_second"] > 0 and running["eta_seconds"] > 0
    started = time.monotonic()
    cancelled = client.delete(f"/v1/jobs/{job['id']}")
    assert cancelled.status_code == 200
    assert cancelled.json()["status"] == "cancelled", cancelled.json()
    assert time.monotonic() - started < 3.0
    assert cancelled.json()["progress"]["episodes_done"] < 400000
    assert cancelled.json()["progress"]["eta_seconds"] is None  # nothing is left to wait for
    assert client.get(f"/v1/jobs/{job['id']}/policy").status_code == 409
    assert client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": STARTS}).status_code == 409


def test_fifty_concurrent_submissions_all_complete(client: httpx.Client, service: str) -> None:
    field_id = unique_field(client, 0.4)

    def submit(seed: int) -> httpx.Response:
        with httpx.Client(base_url=service, timeout=60) as c:
            return c.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 200, "seed": seed})

    with ThreadPoolExecutor(50) as pool:
        responses = list(pool.map(submit, range(50)))
    refused = [r.text for r in responses if r.status_code != 202]
    assert not refused, f"{len(refused)} of 50 refused: {refused[:3]}\nserver log:\n{server_log_tail(service)}"
    ids = {r.json()["id"] for r in responses}
    assert len(ids) == 50
    listed = client.get("/v1/jobs", params={"field_id": field_id, "limit": 500}).json()
    assert listed["count"] == 50 and {j["id"] for j in listed["items"]} == ids
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        done = client.get("/v1/jobs", params={"field_id": field_id, "status": "succeeded", "limit": 1}).json()["count"]
        if done == 50:
            break
        time.sleep(0.5)
    assert done == 50
    assert client.get("/v1/jobs", params={"field_id": field_id, "limit": 1}).json()["count"] == 50
