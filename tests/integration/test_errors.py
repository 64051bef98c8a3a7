"""Every bad input is answered 4xx naming the field and the reason."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from tests.integration.conftest import unique_field, wait_for_job

GOAL = [110, 90]
BOWTIE = [[10, 10], [30, 30], [30, 10], [10, 30]]
SQUARE = [[100, 80], [118, 80], [118, 98], [100, 98]]


def job(field_id: str, **changes: Any) -> dict[str, Any]:
    return {"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 100, **changes}


CASES = [
    ("goal inside an obstacle", lambda f: job(f, obstacles=[SQUARE]), ["body", "goal"], "obstacle"),
    ("goal outside the workspace", lambda f: job(f, goal=[500, 90]), ["body", "goal"], "outside"),
    ("self-intersecting polygon", lambda f: job(f, obstacles=[BOWTIE]), ["body", "obstacles", 0], "self-intersecting"),
    ("unknown algorithm", lambda f: job(f, algorithm="ppo"), ["body", "algorithm"], "sarsa"),
    ("unknown reward", lambda f: job(f, reward="speed"), ["body", "reward"], "energy"),
    ("episodes over the cap", lambda f: job(f, episodes=10_000_000), ["body", "episodes"], "at most"),
    (
        "unknown hyperparameter",
        lambda f: job(f, hyperparameters={"learning_rate": 0.1}),
        ["body", "hyperparameters", "learning_rate"],
        "known",
    ),
    ("bad hyperparameter value", lambda f: job(f, hyperparameters={"alpha": 5}), ["body", "hyperparameters", "alpha"], "(0, 1]"),
    ("malformed GeoJSON", lambda f: job(f, obstacles={"type": "Circle", "coordinates": []}), ["body", "obstacles", "type"], "unsupported"),
    (
        "GeoJSON with holes",
        lambda f: job(f, obstacles={"type": "Polygon", "coordinates": [BOWTIE, BOWTIE]}),
        ["body", "obstacles", "coordinates"],
        "holes",
    ),
    ("neither field_id nor field", lambda f: {k: v for k, v in job(f).items() if k != "field_id"}, ["body", "field_id"], "exactly one"),
    ("negative vessel speed", lambda f: job(f, vessel={"speed": -1}), ["body", "vessel", "speed"], "greater than or equal to 0.001"),
    ("unknown key", lambda f: job(f, goall=[1, 2]), ["body", "goall"], "Extra"),
    (
        "inline field with bad bounds",
        lambda f: {
            **job(f),
            "field_id": None,
            "field": {"source": "lamb", "bounds": {"x_min": 5, "x_max": 1, "y_min": 0, "y_max": 1}, "vortices": []},
        },
        ["body", "field", "bounds"],
        "x_max",
    ),
]


@pytest.mark.parametrize(("case", "make", "loc", "reason"), CASES, ids=[c[0] for c in CASES])
def test_bad_job_submission_names_the_field(client: httpx.Client, case: str, make: Any, loc: list[Any], reason: str) -> None:
    field_id = unique_field(client, 0.5)
    response = client.post("/v1/jobs", json={k: v for k, v in make(field_id).items() if v is not None})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert any(d["loc"][: len(loc)] == loc and reason.lower() in d["msg"].lower() for d in detail), detail


@pytest.mark.parametrize(
    ("raw", "loc"),
    [
        ('{"field_id": "F", "goal": [NaN, 90], "algorithm": "qlearning"}', ["body", "goal", 0]),
        ('{"field_id": "F", "goal": [110, 90], "algorithm": "qlearning", "vessel": {"speed": Infinity}}', ["body", "vessel", "speed"]),
        (
            '{"field_id": "F", "goal": [110, 90], "algorithm": "qlearning", "obstacles": [[[1, 1], [5, NaN], [5, 5]]]}',
            ["body", "obstacles"],
        ),
        (
            '{"field_id": "F", "goal": [110, 90], "algorithm": "qlearning", "hyperparameters": {"alpha": NaN}}',
            ["body", "hyperparameters", "alpha"],
        ),
    ],
    ids=["nan-goal", "inf-speed", "nan-vertex", "nan-hyperparameter"],
)
def test_nan_and_infinity_are_rejected(client: httpx.Client, raw: str, loc: list[Any]) -> None:
    field_id = unique_field(client, 0.5)
    response = client.post("/v1/jobs", content=raw.replace('"F"', f'"{field_id}"'), headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    assert any(d["loc"][: len(loc)] == loc for d in response.json()["detail"]), response.json()


def test_bad_field_specs(client: httpx.Client) -> None:
    bounds = {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10}
    cases = [
        ({"source": "lamb", "bounds": bounds, "vortices": [{"x": 1, "y": 1, "delta": 0, "gamma": 1}]}, ["body", "vortices", 0, "delta"]),
        ('{"source": "lamb", "bounds": {"x_min": 0, "x_max": NaN, "y_min": 0, "y_max": 1}, "vortices": []}', ["body", "bounds", "x_max"]),
        ({"source": "lamb", "vortices": []}, ["body", "bounds"]),
        ({"source": "martian", "bounds": bounds, "vortices": []}, ["body", "source"]),
    ]
    for body, loc in cases:
        if isinstance(body, str):
            response = client.post("/v1/fields", content=body, headers={"content-type": "application/json"})
        else:
            response = client.post("/v1/fields", json=body)
        assert response.status_code == 422, (body, response.text)
        assert any(d["loc"][: len(loc)] == loc for d in response.json()["detail"]), response.json()


def test_bad_starts_and_unknown_ids(client: httpx.Client) -> None:
    field_id = unique_field(client, 0.6)
    plan = f"/v1/fields/{field_id}/plan"
    outside = client.post(plan, json={"goal": GOAL, "starts": [[10, 20], [130, 20]]})
    assert outside.status_code == 422 and outside.json()["detail"][0]["loc"] == ["body", "starts", 1]
    assert "outside the workspace" in outside.json()["detail"][0]["msg"]
    blocked = client.post(plan, json={"goal": GOAL, "obstacles": [[[5, 15], [15, 15], [15, 25], [5, 25]]], "starts": [[10, 20]]})
    assert blocked.status_code == 422 and blocked.json()["detail"][0]["loc"] == ["body", "starts", 0]
    too_many = client.post(plan, json={"goal": GOAL, "starts": [[10, 20]] * 1001})
    assert too_many.status_code == 422 and too_many.json()["detail"][0]["loc"] == ["body", "starts"]

    trained = client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 200}).json()
    wait_for_job(client, trained["id"], {"succeeded"})
    bad = client.post(f"/v1/jobs/{trained['id']}/paths", json={"starts": [[-5, 20]]})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "starts", 0]
    bad_vortex = client.post(f"/v1/jobs/{trained['id']}/evaluations", json={"move_vortex": 9, "percent": 10})
    assert bad_vortex.status_code == 422 and bad_vortex.json()["detail"][0]["loc"] == ["body", "move_vortex"]

    assert client.get("/v1/jobs", params={"status": "sleeping"}).status_code == 422
    for method, url in [
        ("GET", "/v1/fields/nope"),
        ("GET", "/v1/fields/nope/grid"),
        ("GET", "/v1/jobs/nope"),
        ("DELETE", "/v1/jobs/nope"),
        ("GET", "/v1/jobs/nope/curve"),
        ("GET", "/v1/jobs/nope/policy"),
        ("GET", "/v1/batches/nope"),
    ]:
        assert client.request(method, url).status_code == 404, url
    assert client.post("/v1/jobs/nope/paths", json={"starts": [[1, 1]]}).status_code == 404
    assert client.post("/v1/jobs", json={"field_id": "nope", "goal": GOAL, "algorithm": "qlearning"}).status_code == 404
