"""Issue 11: with API keys set, the viewer that `serve` starts still draws routes.

Its routes are POSTs (``/paths``, ``/plan``), which need a key once FLOWROUTE_API_KEYS is set;
it got 401s until `serve` handed it FLOWROUTE_VIEWER_API_KEY. One `flowroute serve` (API,
embedded worker, viewer) on a temp SQLite file with keys set and the viewer's key configured,
a small trained job, and Debian Chromium on the viewer's page (software WebGL via Playwright).
"""

from __future__ import annotations

import io
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from frontend import colors
from frontend.client import FlowRouteClient
from tests.integration.conftest import FAST, Server, free_port
from tests.integration.sandbox import CHROMIUM, open_viewer, wait_for

pytestmark = [
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
    pytest.mark.timeout(480),
    pytest.mark.xdist_group("browser"),  # beside the other browser modules: the same chromium and Ray head
]

ADMIN_KEY = "admin-key-for-tests"
VIEWER_KEY = "viewer-key-for-tests"
FIELD = {
    "source": "lamb",
    "name": "viewer-keys",
    "bounds": {"x_min": 0, "x_max": 120, "y_min": 0, "y_max": 100},
    "vortices": [{"x": 30, "y": 30, "delta": 10, "gamma": -50}, {"x": 70, "y": 70, "delta": 10, "gamma": 50}],
    "starts": [[10, 20], [12, 80]],
}
GOAL = [110, 90]


@pytest.fixture(scope="module")
def keyed(ray_head: str) -> Iterator[dict[str, Any]]:
    """`serve` with keys and the viewer's key, and one succeeded Q-learning job on a field with default starts."""
    with tempfile.TemporaryDirectory(prefix="frk-") as tmp:
        viewer_port = free_port()
        env = {
            **FAST,
            "DATABASE_URL": f"sqlite:///{tmp}/flowroute.db",
            "FLOWROUTE_DEMO_FIELD": "false",
            "FLOWROUTE_API_KEYS": ADMIN_KEY,
            "FLOWROUTE_VIEWER_API_KEY": VIEWER_KEY,
            "FLOWROUTE_VIEWER": "true",
            "FLOWROUTE_VIEWER_PORT": str(viewer_port),
            "RAY_ADDRESS": ray_head,  # the session's Ray head: a local Ray of its own takes 10-15 s to start
        }
        server = Server(env, Path(tmp) / "serve.log")
        try:
            admin = {"X-API-Key": ADMIN_KEY}
            with httpx.Client(base_url=server.url, timeout=60) as api:
                field = api.post("/v1/fields", json=FIELD, headers=admin)
                assert field.status_code == 201, field.text
                job = api.post("/v1/jobs", json={"field_id": field.json()["id"], "goal": GOAL, "algorithm": "qlearning", "episodes": 300}, headers=admin)
                assert job.status_code == 202, job.text
                wait_for(lambda: api.get(f"/v1/jobs/{job.json()['id']}").json()["status"] == "succeeded", 300, "the training job")
            yield {"server": server, "field": field.json(), "job": job.json(), "viewer_url": f"http://127.0.0.1:{viewer_port}"}
        finally:
            server.terminate()


def test_writes_need_a_key_and_the_viewers_key_is_one(keyed: dict[str, Any]) -> None:
    """At the HTTP level: the viewer's client sends its key on every request, and the API takes it for POSTs."""
    url, field, job = keyed["server"].url, keyed["field"], keyed["job"]
    plan = {"goal": GOAL, "starts": FIELD["starts"]}
    assert httpx.post(f"{url}/v1/fields/{field['id']}/plan", json=plan, timeout=60).status_code == 401
    assert httpx.post(f"{url}/v1/fields/{field['id']}/plan", json=plan, headers={"X-API-Key": "wrong"}, timeout=60).status_code == 403
    sent: list[tuple[str, str | None]] = []

    class Recording(httpx.HTTPTransport):
        """The real transport, noting each request's method and key on its way out."""

        def handle_request(self, request: httpx.Request) -> httpx.Response:
            sent.append((request.method, request.headers.get("X-API-Key")))
            return super().handle_request(request)

    client = FlowRouteClient(url, api_key=VIEWER_KEY, transport=Recording())
    try:
        assert len(client.paths(job["id"], FIELD["starts"])) == 2
        assert len(client.plan(field["id"], GOAL, [], FIELD["starts"], None)) == 2
        assert client.jobs(field_id=field["id"])
    finally:
        client.close()
    assert {method for method, _ in sent} == {"GET", "POST"}
    assert all(key == VIEWER_KEY for _, key in sent), sent


def canvas_pixels(page: Any) -> np.ndarray:
    """(H, W, 3) uint8 of the three.js canvas as rendered (a page screenshot clipped to it)."""
    from PIL import Image

    page.wait_for_timeout(1500)
    box = page.locator('canvas[data-engine^="three.js"]').bounding_box()
    assert box is not None
    return np.asarray(Image.open(io.BytesIO(page.screenshot(clip=box, timeout=120_000))).convert("RGB"))


def test_the_viewer_of_a_keyed_server_draws_the_routes(keyed: dict[str, Any], chromium: Any) -> None:
    """In Chromium: the route table lists the job's and the planner's routes, and the job's colour is on the map."""
    job = keyed["job"]
    route_rgb = np.array(colors.route_color(job["algorithm"], job["reward"]))
    page = open_viewer(chromium, keyed["viewer_url"], timeout_ms=120_000)
    try:
        # The table fills only once both POSTs (the job's /paths and the planner's /plan) were answered.
        page.get_by_text("planner", exact=True).first.wait_for(timeout=120_000)
        assert "requires an API key" not in page.content()  # the 401 the viewer used to show
        deadline = time.monotonic() + 60
        while True:
            pixels = canvas_pixels(page)
            drawn = int((np.abs(pixels.astype(int) - route_rgb).sum(axis=-1) <= 70).sum())
            if drawn > 1500 or time.monotonic() > deadline:  # software WebGL on a busy machine can lag
                break
        assert drawn > 1500, f"only {drawn} pixels of the route colour {tuple(route_rgb)}"
    finally:
        page.close()
