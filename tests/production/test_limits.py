"""Limits and safety against a real server: API keys on writes, size caps answered 422 naming
the field, loopback-only binding, cache paths that cannot leave the cache directory."""

from __future__ import annotations

import math
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import httpx
import pytest

from app.domain.cmems import CmemsRequest
from app.domain.errors import InvalidInput
from app.domain.geo import parse_bbox
from tests.integration.conftest import FAST, Server

pytestmark = [pytest.mark.production, pytest.mark.timeout(120)]

KEY = "s3cret-key"
BOX = parse_bbox([-50, -30, -40, -25])
FIELD = {
    "source": "lamb",
    "bounds": {"x_min": 0, "x_max": 50, "y_min": 0, "y_max": 40},
    "vortices": [{"x": 20, "y": 20, "delta": 5, "gamma": 30}],
}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp: Path = tmp_path_factory.mktemp("limits")
    env = {
        **FAST,
        "DATABASE_URL": f"sqlite:///{tmp / 'limits.db'}",
        "FLOWROUTE_EMBEDDED_WORKER": "false",
        "FLOWROUTE_VIEWER": "false",
        "FLOWROUTE_API_KEYS": f"other-key, {KEY}",
        "FLOWROUTE_MAX_EPISODES": "5000",
        "FLOWROUTE_MAX_BODY_BYTES": "65536",
        "FLOWROUTE_MAX_UPLOAD_BYTES": "131072",
        "FLOWROUTE_MAX_POLYGON_VERTICES": "32",
        "FLOWROUTE_MAX_OBSTACLE_VERTICES": "64",
        "FLOWROUTE_MAX_GRID_CELLS": "2500",
    }
    running = Server(env, tmp / "server.log")
    yield running.url
    running.terminate()


@pytest.fixture(scope="module")
def client(server: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server, timeout=30, headers={"X-API-Key": KEY}) as c:
        yield c


@pytest.fixture(scope="module")
def field_id(client: httpx.Client) -> str:
    response = client.post("/v1/fields", json=FIELD)
    assert response.status_code in (200, 201), response.text
    return str(response.json()["id"])


def refusal(response: httpx.Response) -> tuple[list[str | int], str]:
    assert response.status_code == 422, response.text
    [problem] = response.json()["detail"]
    return problem["loc"], problem["msg"]


def test_writes_need_a_configured_key_reads_do_not(server: str, field_id: str) -> None:
    with httpx.Client(base_url=server, timeout=30) as anonymous:
        missing = anonymous.post("/v1/fields", json=FIELD)
        assert missing.status_code == 401 and "X-API-Key" in missing.json()["detail"]
        assert anonymous.post("/v1/fields", json=FIELD, headers={"X-API-Key": "nope"}).status_code == 403
        assert anonymous.delete("/v1/jobs/unknown").status_code == 401
        assert anonymous.get(f"/v1/fields/{field_id}").status_code == 200
        assert anonymous.get("/v1/jobs").status_code == 200
        assert anonymous.post("/v1/fields", json=FIELD, headers={"X-API-Key": "other-key"}).status_code == 200
    schemes = httpx.get(f"{server}/openapi.json").json()["components"]["securitySchemes"]
    assert any(s["type"] == "apiKey" and s["name"] == "X-API-Key" for s in schemes.values())


def test_body_and_upload_caps(client: httpx.Client) -> None:
    loc, msg = refusal(client.post("/v1/fields", json={**FIELD, "name": "x" * 70_000}))
    assert loc == ["body"] and "FLOWROUTE_MAX_BODY_BYTES" in msg

    def chunks() -> Iterator[bytes]:  # no Content-Length: the cap counts the streamed bytes
        yield b'{"source": "lamb", "name": "'
        for _ in range(100):
            yield b"y" * 1024
        yield b'"}'

    loc, msg = refusal(client.post("/v1/fields", content=chunks(), headers={"Content-Type": "application/json"}))
    assert loc == ["body"] and "FLOWROUTE_MAX_BODY_BYTES" in msg
    loc, msg = refusal(client.post("/v1/fields", files={"file": ("big.nc", b"\0" * 140_000)}, data={"source": "netcdf", "bbox": "0,0,1,1"}))
    assert loc == ["body", "file"] and "FLOWROUTE_MAX_UPLOAD_BYTES" in msg


def ring(n: int, cx: float = 25, cy: float = 20, r: float = 4) -> list[list[float]]:
    return [[cx + r * math.cos(2 * math.pi * i / n), cy + r * math.sin(2 * math.pi * i / n)] for i in range(n)]


def test_obstacle_grid_episode_and_start_caps(client: httpx.Client, field_id: str) -> None:
    job = {"field_id": field_id, "goal": [45, 35], "algorithm": "qlearning", "episodes": 100}
    loc, msg = refusal(client.post("/v1/jobs", json={**job, "obstacles": [ring(8, 10, 10), ring(33)]}))
    assert loc == ["body", "obstacles", 1] and "at most 32 vertices" in msg
    geojson = {"type": "MultiPolygon", "coordinates": [[ring(30, 10, 10)], [ring(30, 40, 10)], [ring(30, 25, 20)]]}
    loc, msg = refusal(client.post("/v1/jobs", json={**job, "obstacles": geojson}))
    assert loc == ["body", "obstacles"] and "at most 64 vertices in all" in msg
    loc, msg = refusal(client.post(f"/v1/fields/{field_id}/plan", json={"goal": [45, 35], "starts": [[5, 5]], "obstacles": [ring(40)]}))
    assert loc == ["body", "obstacles", 0]
    loc, msg = refusal(client.post("/v1/jobs", json={**job, "hyperparameters": {"grid_x": 60, "grid_y": 50}}))
    assert loc == ["body", "hyperparameters", "grid_x"] and "2500" in msg
    loc, _ = refusal(client.post("/v1/jobs", json={**job, "episodes": 5001}))
    assert loc == ["body", "episodes"]
    loc, msg = refusal(client.post(f"/v1/fields/{field_id}/plan", json={"goal": [45, 35], "starts": [[5, 5]] * 1001}))
    assert loc == ["body", "starts"] and "at most 1000" in msg
    accepted = client.post("/v1/jobs", json={**job, "obstacles": [ring(32)], "hyperparameters": {"grid_x": 50, "grid_y": 50}})
    assert accepted.status_code == 202, accepted.text
    loc, msg = refusal(client.post("/v1/jobs", json={**job, "hyperparameters": {"grid_x": 20, "grid_y": 20, "time_bins": 8}}))
    assert loc == ["body", "hyperparameters", "time_bins"] and "3200 states" in msg  # time bins multiply the Q-table (issue 18)
    defaulted = client.post("/v1/jobs", json={**job, "episodes": None, "hyperparameters": {"grid_x": 10, "grid_y": 10, "time_bins": 8}})
    assert defaulted.status_code == 202 and defaulted.json()["episodes"] == 5000, defaulted.text  # the default (160,000) within the cap


def test_api_listens_on_loopback_only(server: str) -> None:
    port = int(server.rsplit(":", 1)[1])
    listening = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:  # 0A = LISTEN
                listening.add(address)
    assert listening == {"0100007F"}, listening  # 127.0.0.1, nothing on 0.0.0.0 or ::


@pytest.mark.parametrize("dataset_id", ["../../etc", "a/../../b", "/abs/path", "..", "x\\..\\y", "ok\0.nc"])
def test_cache_paths_cannot_leave_the_cache_directory(dataset_id: str) -> None:
    with pytest.raises(InvalidInput) as refused:
        CmemsRequest(bbox=BOX, time=datetime(2024, 1, 1), dataset_id=dataset_id)
    assert refused.value.field == "dataset_id"


def test_a_valid_cache_path_stays_inside(tmp_path: Path) -> None:
    request = CmemsRequest(bbox=BOX, time=datetime(2024, 1, 1), dataset_version="202406")
    path = request.cache_path(tmp_path).resolve()
    assert path.is_relative_to(tmp_path.resolve()) and path.suffix == ".nc"
