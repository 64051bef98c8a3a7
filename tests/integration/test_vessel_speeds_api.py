"""Vessel speeds, the through-water limit and arrive_by over real HTTP (the long-lived ``service`` of conftest)
and through the real CLI: the same contracts as the domain tests of tests/unit/test_vessel_speeds.py."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from app.domain.navigation.paths import PathResult
from app.schemas.paths import PathsOut
from tests.unit.test_vessel_speeds import STRONG, leg_needs, scenario

FIELD = {"source": "lamb", "bounds": {"x_min": 0, "x_max": 60, "y_min": 0, "y_max": 60}, "vortices": STRONG}


def _needs(route: dict, speed: float) -> list[float]:
    """The independent per-leg need of an answer's route (the unit tests' Lamb re-integration)."""
    path = PathResult(
        tuple(route["start"]), route["reached"], route["steps"], route["effort"], route["time"], route["distance"], route["points"]
    )
    path.leg_speeds = route.get("leg_speed")
    return leg_needs(path, speed)


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_plan_keeps_within_max_through_water_and_meets_arrive_by(client: httpx.Client) -> None:
    field = client.post("/v1/fields", json=FIELD).json()
    body = {"goal": [55, 50], "starts": [[5, 8]], "vessel": {"speed": 0.5, "step_length": 4}}
    free = client.post(f"/v1/fields/{field['id']}/plan", json=body)
    assert free.status_code == 200, free.text
    assert free.json()["paths"][0]["max_through_water_speed"] > 0.55
    capped = client.post(f"/v1/fields/{field['id']}/plan", json={**body, "vessel": {**body["vessel"], "max_through_water": 0.5}})
    assert capped.status_code == 200, capped.text
    PathsOut.model_validate(capped.json())
    route = capped.json()["paths"][0]
    assert route["reached"] and route["max_through_water_speed"] <= 0.5
    assert max(_needs(route, 0.5)) <= 0.5 + 1e-6
    assert len(route["point_time"]) == len(route["points"]) and len(route["step_effort"]) == len(route["points"]) - 1
    none = client.post(f"/v1/fields/{field['id']}/plan", json={**body, "vessel": {**body["vessel"], "max_through_water": 0.2}}).json()[
        "paths"
    ][0]
    assert not none["reached"] and none["reason"] == "no route within max_through_water 0.2 m/s"
    # Speeds and a deadline: the least-effort route goes slowly; by the deadline it must go fast.
    fast = {**body, "vessel": {"speeds": [0.25, 0.5], "step_length": 4, "max_through_water": 0.5}}
    slow = client.post(f"/v1/fields/{field['id']}/plan", json=fast).json()["paths"][0]
    deadline = 0.9 * slow["time"]
    bound = client.post(f"/v1/fields/{field['id']}/plan", json={**fast, "arrive_by": deadline})
    assert bound.status_code == 200, bound.text
    route = bound.json()["paths"][0]
    assert route["reached"] and route["arrival"] <= deadline + 1e-6 and route["effort"] >= slow["effort"] - 1e-9
    assert route["arrive_by"] == pytest.approx(deadline) and max(_needs(route, 0.5)) <= 0.5 + 1e-6
    straight = math.hypot(50, 42)
    late = client.post(f"/v1/fields/{field['id']}/plan", json={**fast, "arrive_by": 0.5 * straight / 0.5}).json()["paths"][0]
    assert not late["reached"] and late["reason"].startswith("arrive_by cannot be met: the earliest feasible arrival is ")
    earliest = float(late["reason"].rsplit(" ", 2)[1])
    assert straight / 0.5 <= earliest  # no route beats the straight line at the top speed
    bad = client.post(f"/v1/fields/{field['id']}/plan", json={**fast, "arrive_by": deadline, "strategy": "static"})
    assert bad.status_code == 422 and "arrive_by" in bad.text
    bad = client.post(f"/v1/fields/{field['id']}/plan", json={**body, "vessel": {"speeds": [0.5, 0.5]}})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "vessel", "speeds"]


def test_cli_plan_arrive_by_and_the_limit(tmp_path: Path) -> None:
    path = tmp_path / "speeds.json"
    path.write_text(json.dumps({**scenario({"speeds": [0.25, 0.5], "step_length": 4, "max_through_water": 0.5}), "starts": [[5, 8]]}))

    def plan(*extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "app.cli", "plan", str(path), "--json", *extra], capture_output=True, text=True, timeout=300
        )

    slow = plan()
    assert slow.returncode == 0, slow.stderr
    free = json.loads(slow.stdout)["paths"][0]
    assert free["max_through_water_speed"] <= 0.5
    run = plan("--arrive-by", str(0.9 * free["time"]))
    assert run.returncode == 0, run.stderr
    route = json.loads(run.stdout)["paths"][0]
    assert route["reached"] and route["arrival"] <= 0.9 * free["time"] + 1e-6 and route["arrive_by"] == pytest.approx(0.9 * free["time"])
    bad = plan("--arrive-by", "soon")
    assert bad.returncode == 2 and "arrive_by" in bad.stderr


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_a_job_trains_over_headings_and_speeds_and_its_paths_take_arrive_by(client: httpx.Client) -> None:
    from app.domain.algorithms.policy import TabularPolicy, policy_from_bytes
    from tests.integration.conftest import wait_for_job

    field = client.post("/v1/fields", json=FIELD).json()
    problem = {"goal": [55, 50], "vessel": {"speeds": [0.25, 0.5], "step_length": 4, "max_through_water": 0.5}}
    body = {
        **problem,
        "field_id": field["id"],
        "algorithm": "qlearning",
        "episodes": 400,
        "seed": 0,
        "hyperparameters": {"grid_x": 8, "grid_y": 8},
    }
    submitted = client.post("/v1/jobs", json=body)
    assert submitted.status_code == 202, submitted.text
    job = wait_for_job(client, submitted.json()["id"], {"succeeded"}, timeout=300)
    assert job["vessel"]["speeds"] == [0.25, 0.5] and job["vessel"]["max_through_water"] == 0.5 and job["vessel"]["speed"] == 0.5
    policy = policy_from_bytes(client.get(f"/v1/jobs/{job['id']}/policy").content)
    assert isinstance(policy, TabularPolicy) and policy.q.shape == (8, 8, 32)
    start = [[5, 8]]
    plan = client.post(f"/v1/fields/{field['id']}/plan", json={**problem, "starts": start}).json()["paths"][0]
    deadline = 0.9 * plan["time"]
    bound = client.post(f"/v1/fields/{field['id']}/plan", json={**problem, "starts": start, "arrive_by": deadline}).json()["paths"][0]
    assert bound["reached"] and bound["effort"] > plan["effort"]
    for arrive_by, reference in ((None, plan), (deadline, bound)):
        r = client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": start, **({} if arrive_by is None else {"arrive_by": arrive_by})})
        assert r.status_code == 200, r.text
        (route,) = r.json()["paths"]
        assert route.get("arrive_by") == (None if arrive_by is None else pytest.approx(arrive_by))
        assert len(route["leg_speed"]) == route["steps"] and set(route["leg_speed"]) <= {0.25, 0.5}
        if route["reached"]:
            assert route["effort_ratio"] == pytest.approx(route["effort"] / reference["effort"], rel=1e-6)
