"""Issue 18 (API part): an anonymous client cannot freeze the service with a slow-to-scan body,
media types compare case-insensitively, learner sizes and coordinates are bounded at submission.

One `flowroute serve` for the module (SQLite, API keys on, no embedded worker: none of these
need training; what they test happens before the database), driven over HTTP. Each test is an
attack from the issue and failed on the code before its fix.
"""

from __future__ import annotations

import json
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.integration.conftest import FAST, Database, Server, unique_field
from tests.integration.real_fields import BOX, TIME, currents_file

KEY = "hardening-key"
HOSTILE = b'{"name": "' + b'\\"' * (64 * 1024)
"""128 KB: a JSON string of escaped quotes that never closes (the old depth scan was quadratic on it: minutes)."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("hardening-api")
    db = Database("sqlite", tmp)
    env = {**FAST, "DATABASE_URL": db.url, "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_DEMO_FIELD": "false", "FLOWROUTE_API_KEYS": KEY}
    srv = Server(env, tmp / "server.log")
    try:
        yield srv
    finally:
        srv.terminate(timeout=10)
        db.drop()


@pytest.fixture
def api(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=30, headers={"X-API-Key": KEY}) as c:
        yield c


def loc(response: httpx.Response) -> list[Any]:
    assert response.status_code == 422, response.text
    return list(response.json()["detail"][0]["loc"])


# -- critical: a slow-to-scan body ---------------------------------------------------------


def test_a_hostile_body_is_refused_at_once_and_healthz_answers_meanwhile(server: Server) -> None:
    """Anonymous: 401 from the headers, the body unread. With a key: scanned in linear time off the
    event loop and refused as not JSON. /healthz answers throughout (it froze for minutes)."""
    answers: dict[str, httpx.Response | Exception] = {}

    def send(who: str, headers: dict[str, str]) -> None:
        try:
            answers[who] = httpx.post(
                f"{server.url}/v1/fields", content=HOSTILE, headers={"content-type": "application/json", **headers}, timeout=5
            )
        except httpx.HTTPError as exc:
            answers[who] = exc

    senders = [threading.Thread(target=send, args=("anonymous", {})), threading.Thread(target=send, args=("keyed", {"X-API-Key": KEY}))]
    for sender in senders:
        sender.start()
    with httpx.Client(base_url=server.url, timeout=2) as probe:
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            assert probe.get("/healthz").status_code == 200  # ReadTimeout while the loop is stuck in a scan
            time.sleep(0.05)
    for sender in senders:
        sender.join(10)
    anonymous, keyed = answers["anonymous"], answers["keyed"]
    assert isinstance(anonymous, httpx.Response) and anonymous.status_code == 401, anonymous
    assert "X-API-Key" in anonymous.json()["detail"]
    assert isinstance(keyed, httpx.Response), keyed
    assert loc(keyed) == ["body"] and "not valid JSON" in keyed.text


def test_a_wrong_key_is_refused_before_the_body_is_read(server: Server) -> None:
    """A chunked body that has not ended still gets its 403: the gate answers on the headers alone."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=3) as raw:
        head = (
            "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nX-API-Key: wrong\r\nTransfer-Encoding: chunked\r\n\r\n"
        )
        raw.sendall(head.encode() + b"1\r\n[\r\n")  # the body goes on; the answer must not wait for it
        assert raw.recv(4096).startswith(b"HTTP/1.1 403 ")  # socket.timeout if the server waits for the body


# -- media types, case-insensitive ---------------------------------------------------------


def test_media_types_compare_case_insensitively(server: Server, api: httpx.Client, tmp_path: Path) -> None:
    """JSON sent as MULTIPART/FORM-DATA created a field (a CSRF-able simple request) and, deeply nested,
    was a 500; an upload sent as Multipart/Form-Data was parsed as JSON."""
    before = api.get("/v1/fields").json()["count"]
    body = {"source": "lamb", "name": f"csrf {time.time()}", "bounds": {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10}, "vortices": []}
    disguised = api.post("/v1/fields", content=json.dumps(body), headers={"content-type": "MULTIPART/FORM-DATA; boundary=x"})
    assert loc(disguised) == ["body", "file"], disguised.text
    deep = api.post("/v1/fields", content=b"[" * 5000 + b"]" * 5000, headers={"content-type": "MULTIPART/FORM-DATA; boundary=x"})
    assert loc(deep) == ["body", "file"], deep.text
    for path in ("/v1/jobs", "/v1/fields/x/plan"):
        assert api.post(path, content=b"[" * 5000 + b"]" * 5000, headers={"content-type": "MULTIPART/FORM-DATA"}).status_code == 415
    assert api.get("/v1/fields").json()["count"] == before  # nothing was created

    shouted = api.post("/v1/fields", content=json.dumps(body), headers={"content-type": "Application/JSON"})
    assert shouted.status_code == 201, shouted.text
    nested = api.post("/v1/fields", content=b"[" * 5000 + b"]" * 5000, headers={"content-type": "APPLICATION/JSON"})
    assert loc(nested) == ["body"] and "nested 5000 deep" in nested.text

    data = currents_file(tmp_path / "case.nc", attrs={"title": f"case {time.time()}"}).read_bytes()
    form = {"source": "netcdf", "bbox": ",".join(map(str, BOX)), "time": TIME}
    request = httpx.Request("POST", f"{server.url}/v1/fields", files={"file": ("c.nc", data, "application/x-netcdf")}, data=form)
    content_type = request.headers["content-type"].replace("multipart/form-data", "Multipart/Form-Data")
    uploaded = api.post("/v1/fields", content=request.read(), headers={"content-type": content_type})
    assert uploaded.status_code == 201, uploaded.text
    assert uploaded.json()["source"] == "netcdf"


# -- learner sizes, estimated at submission ------------------------------------------------


def test_learner_sizes_are_bounded_at_submission(api: httpx.Client) -> None:
    """time_bins multiplied the Q-table past the grid cap (8 GB accepted); a 19 GB network and
    ``hidden: 1e308`` got 202 and failed on the worker."""
    field = unique_field(api, 18_000 + time.time() % 1)
    trip = {"field_id": field, "goal": [100, 50], "episodes": 10}
    refused = {
        "time_bins": ("qlearning", {"grid_x": 500, "grid_y": 500, "time_bins": 256}),
        "hidden": ("dqn", {"hidden": 1e308}),
        "buffer_size": ("dueling_dqn", {"buffer_size": 10**9}),
        "threads": ("dqn", {"threads": 10**6}),
    }
    for key, (algorithm, hyperparameters) in refused.items():
        response = api.post("/v1/jobs", json={**trip, "algorithm": algorithm, "hyperparameters": hyperparameters})
        assert loc(response) == ["body", "hyperparameters", key], response.text
    network = api.post("/v1/jobs", json={**trip, "algorithm": "dqn", "hyperparameters": {"hidden": 20_000, "n_hidden": 12}})
    assert loc(network) == ["body", "hyperparameters", "hidden"]
    weights = 11 * 20_000 * 20_000 * 4  # the hidden-to-hidden float32 weights alone: 17.6 GB
    assert float(network.json()["detail"][0]["msg"].split("about ")[1].split(" GiB")[0]) * 2**30 > weights
    batch = api.post("/v1/batches", json={**trip, "algorithms": ["qlearning", "dqn"], "seeds": 1, "hyperparameters": {"dqn": {"num_envs": 10**9}}})
    assert loc(batch) == ["body", "hyperparameters", "num_envs"], batch.text
    fits = api.post("/v1/jobs", json={**trip, "algorithm": "dqn", "hyperparameters": {"hidden": 256, "buffer_size": 1_000_000}})
    assert fits.status_code == 202, fits.text


# -- coordinates, polygons and numbers the geometry cannot hold ----------------------------


def test_overflowing_coordinates_touching_polygons_and_text_numbers_are_422s(api: httpx.Client) -> None:
    """A polygon at +-1e300 around the field answered 200 "no route"; a self-touching polygon, a GeoJSON
    position [x, y, "z"], "episodes": "100" and true for a number were accepted."""
    field = unique_field(api, 18_500 + time.time() % 1)
    trip = {"goal": [100, 50], "starts": [[10, 20]]}

    def plan(**extra: Any) -> httpx.Response:
        return api.post(f"/v1/fields/{field}/plan", json={**trip, **extra})

    huge = 1e300
    around = plan(obstacles=[[[-huge, -huge], [huge, -huge], [huge, huge], [-huge, huge]]])
    assert loc(around) == ["body", "obstacles", 0] and "within 1e+09 m" in around.text
    assert loc(plan(goal=[1e300, 50]))[:2] == ["body", "goal"]
    touching = plan(obstacles=[[[40, 40], [60, 40], [60, 60], [50, 40], [40, 60]]])  # the vertex (50, 40) lies on the first edge
    assert loc(touching) == ["body", "obstacles", 0] and "self-intersecting" in touching.text
    ring = [[40, 40, 0], [60, 40, 0], [60, 60, "z"], [40, 60, 0], [40, 40, 0]]
    altitude = plan(obstacles={"type": "Polygon", "coordinates": [ring]})
    assert loc(altitude)[:3] == ["body", "obstacles", "coordinates"] and "finite number" in altitude.text
    island = plan(obstacles=[[[40, 40], [60, 40], [60, 60], [40, 60]]])
    assert island.status_code == 200 and island.json()["paths"][0]["reached"], island.text

    job = {"field_id": field, "goal": [100, 50], "algorithm": "qlearning", "episodes": 10}
    for key, value in (("episodes", "100"), ("seed", True), ("max_steps", "200"), ("goal", ["100", 50])):
        refused = api.post("/v1/jobs", json={**job, key: value})
        assert loc(refused)[:2] == ["body", key], refused.text
        assert "must be a JSON number" in refused.text
    speed = api.post("/v1/jobs", json={**job, "vessel": {"speed": "1"}})
    assert loc(speed) == ["body", "vessel", "speed"]
    as_float = api.post("/v1/jobs", json={**job, "episodes": 10.0, "goal": [100, 50.0]})  # JSON numbers, integral: accepted
    assert as_float.status_code == 202 and as_float.json()["episodes"] == 10, as_float.text


# -- serve's exit status -------------------------------------------------------------------


def test_serve_exits_0_after_a_clean_sigterm_shutdown(tmp_path: Path) -> None:
    """The docs promise 0; uvicorn re-raised the signal after its shutdown and the process died of it (-15)."""
    db = Database("sqlite", tmp_path)
    env = {**FAST, "DATABASE_URL": db.url, "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_DEMO_FIELD": "false"}
    server = Server(env, tmp_path / "server.log")
    try:
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(20) == 0, server.log.read_text()[-2000:]
        assert "shut down" in server.log.read_text()  # the lifespan's end ran: a clean shutdown, not a kill
    finally:
        server.kill()
