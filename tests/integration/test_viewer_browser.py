"""The viewer in a real browser: Debian Chromium (software WebGL) via Playwright, the real API underneath.

One module-scoped set-up (about a minute on 2 cores): ``flowroute serve`` on a temp SQLite
file with the paper's Exp 2 field (three islands) and two small Q-learning jobs (energy and
lan reward), the viewer in-process on an ephemeral port, one Chromium page. Pixel checks use
colours the page really renders: the speed image is unlit, so viridis appears as is.
"""

from __future__ import annotations

import io
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frontend import geometry as geo
from frontend.app import LAYERS, job_label, start_viewer
from frontend.sandbox import CHROMIUM, Sandbox, launch_chromium, open_viewer, wait_for, world_to_pixel

pytestmark = [
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
    pytest.mark.timeout(420),
]

REPO = Path(__file__).resolve().parents[2]
EPISODES = 300


@pytest.fixture(scope="module")
def setup() -> Iterator[dict[str, Any]]:
    sync_playwright = pytest.importorskip("playwright.sync_api").sync_playwright

    sandbox = Sandbox()
    try:
        field, spec = sandbox.create_field(REPO / "scenarios" / "paper-exp2.json")
        runs = [{"algorithm": "qlearning", "reward": reward, "episodes": EPISODES, "seed": 0} for reward in ("energy", "lan")]
        jobs = {job["reward"]: job for job in sandbox.train(field["id"], spec, runs)}
        handle = start_viewer(sandbox.url, "127.0.0.1", 0, poll_s=1.0)
        try:
            with sync_playwright() as p:
                browser = launch_chromium(p)
                page = open_viewer(browser, handle.url)
                client = wait_for(lambda: next(iter(handle.server.get_clients().values()), None), 30, "the browser's websocket")
                pose = geo.top_down_pose(handle.viewer.frame)
                wait_for(lambda: np.allclose(client.camera.position, pose[0], atol=0.5), 30, "the top-down camera")
                # The planner's reference routes come last (after the learned ones): the pictures start from the full scene.
                wait_for(lambda: handle.viewer.routes and "/planner/routes" in handle.viewer._handles, 120, "the first routes")
                yield {"sandbox": sandbox, "viewer": handle.viewer, "page": page, "client": client, "jobs": jobs, "spec": spec}
                browser.close()
        finally:
            handle.stop()
    finally:
        sandbox.close()


def canvas_pixels(page: Any) -> np.ndarray:
    """(H, W, 3) uint8 of the three.js canvas as rendered, after the scene has settled."""
    from PIL import Image

    page.wait_for_timeout(1500)
    png = page.locator('canvas[data-engine^="three.js"]').screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def near(pixels: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> int:
    """Pixels within an L1 distance ``tol`` of ``rgb``."""
    return int((np.abs(pixels.astype(int) - np.array(rgb)).sum(axis=-1) < tol).sum())


def set_layers(page: Any, on: bool) -> None:
    for name in LAYERS:
        box = page.get_by_label(name, exact=True)
        box.check() if on else box.uncheck()


def test_scene_renders_the_field_and_the_routes(setup: dict[str, Any]) -> None:
    page, viewer = setup["page"], setup["viewer"]
    loaded = canvas_pixels(page)
    set_layers(page, False)
    try:
        empty = canvas_pixels(page)
    finally:
        set_layers(page, True)
    # An empty viser scene is one flat background; the map is a textured picture.
    assert empty.reshape(-1, 3).std(axis=0).max() < 10
    assert loaded.reshape(-1, 3).std(axis=0).max() > 30
    assert np.abs(loaded.astype(int) - empty.astype(int)).sum(axis=-1).astype(bool).mean() > 0.4
    # The speed colour map: slow water (viridis purple) and the vortex rims (viridis yellow-green) both show.
    assert near(loaded, tuple(geo.colormap_rgb(0.05))) > 2000
    assert near(loaded, tuple(geo.colormap_rgb(0.85))) > 2000
    assert near(empty, tuple(geo.colormap_rgb(0.05))) == 0
    # The routes layer: the selected job's colour is on the map with it and gone without it (lines are lit, so
    # the rendered shade is near, not equal to, the input colour; viridis, land and the white planner are far).
    # Counting that colour, rather than diffing the two pictures, keeps the check blind to anything else that
    # is redrawn in between (the arrows re-space when the camera settles).
    job = viewer._selected_jobs()[0]
    route_rgb = tuple(geo.route_color(job["algorithm"], job["reward"]))
    with_routes = canvas_pixels(page)
    page.get_by_label("Routes", exact=True).uncheck()
    try:
        without_routes = canvas_pixels(page)
    finally:
        page.get_by_label("Routes", exact=True).check()
    assert near(with_routes, route_rgb, 70) > 1500
    assert near(without_routes, route_rgb, 70) < 50
    assert "/planner/routes" in viewer._handles
    page.get_by_text("planner", exact=True).first.wait_for(timeout=5_000)


def test_click_on_the_map_adds_a_route_through_the_api(setup: dict[str, Any]) -> None:
    page, viewer, client, sandbox = setup["page"], setup["viewer"], setup["client"], setup["sandbox"]
    job = viewer._selected_jobs()[0]
    target = (60.0, 15.0)  # open water south of the islands, left of the control panel
    before = len(viewer.starts)
    x, y = world_to_pixel(client.camera, (*viewer.frame.to_scene([target])[0], 0.0))
    page.mouse.click(x, y)
    wait_for(lambda: len(viewer.starts) == before + 1 and len(viewer.routes[job["id"]]) == before + 1, 30, "the clicked route")
    start = viewer.starts[-1]
    assert np.hypot(start[0] - target[0], start[1] - target[1]) < 1.5  # the click landed where it was aimed
    drawn = viewer.routes[job["id"]][-1]
    assert np.allclose(drawn["points"][0], start, atol=1e-6)
    # The same query, asked of the API directly, gives the route the viewer drew.
    direct = sandbox.http.post(f"/v1/jobs/{job['id']}/paths", json={"starts": [list(start)]}).json()["paths"][0]
    assert direct["effort"] == pytest.approx(drawn["effort"]) and direct["points"] == drawn["points"]
    # ... and the table in the page has the new row, effort included.
    page.get_by_role("cell", name=f"{start[0]:.4g}, {start[1]:.4g}").first.wait_for(timeout=15_000)
    page.get_by_role("cell", name=f"{drawn['effort']:.4g}", exact=True).first.wait_for(timeout=15_000)


def test_click_inside_an_island_shows_the_api_refusal(setup: dict[str, Any]) -> None:
    from app.domain.navigation.obstacles import points_in_polygon

    page, viewer, client = setup["page"], setup["viewer"], setup["client"]
    island = np.asarray(setup["spec"]["obstacles"][0], dtype=np.float64)
    inside = island.mean(axis=0)
    assert points_in_polygon(inside[None, :], island)[0]
    before = list(viewer.starts)
    page.mouse.click(*world_to_pixel(client.camera, (*viewer.frame.to_scene([inside])[0], 0.0)))
    page.get_by_text(re.compile("refused")).wait_for(timeout=15_000)
    assert viewer.starts == before


def test_choosing_another_job_redraws_the_routes(setup: dict[str, Any]) -> None:
    page, viewer, jobs = setup["page"], setup["viewer"], setup["jobs"]
    energy, lan = jobs["energy"], jobs["lan"]
    page.get_by_label("Jobs").click()
    page.get_by_role("option", name=job_label(energy), exact=True).click()
    wait_for(lambda: f"/paths/{energy['id']}" in viewer._handles, 30, "the energy job's routes")
    red_before = near(canvas_pixels(page), geo.route_color("qlearning", "energy"), 60)
    energy_routes = [p["points"] for p in viewer.routes[energy["id"]]]

    page.get_by_label("Jobs").click()
    page.get_by_role("option", name=job_label(lan), exact=True).click()
    wait_for(
        lambda: f"/paths/{lan['id']}" in viewer._handles and f"/paths/{energy['id']}" not in viewer._handles, 30, "the lan job's routes"
    )
    lan_routes = [p["points"] for p in viewer.routes[lan["id"]]]
    red_after = near(canvas_pixels(page), geo.route_color("qlearning", "energy"), 60)
    assert lan_routes != energy_routes  # another policy, other routes, from the same starts
    assert red_before > 100 and red_after < red_before / 4  # and the energy colour left the map
    page.get_by_role("cell", name="Q·lan s0").first.wait_for(timeout=15_000)
