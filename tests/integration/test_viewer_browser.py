"""The viewer in a real browser: Debian Chromium (software WebGL) via Playwright, the real API underneath.

One module-scoped set-up: the paper's Exp 2 field (three islands) and two small Q-learning jobs
(energy and lan reward) on the browser modules' shared ``flowroute serve`` (``viewer_sandbox``, a
temp SQLite file), the viewer in-process on an ephemeral port, one page of the shared Chromium. Pixel checks use
colours the page really renders: the speed image is unlit, so viridis appears as is.
"""

from __future__ import annotations

import io
import re
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frontend import colors, formats, mapframe, meshes
from frontend import timeline as tl
from frontend.app import start_viewer
from frontend.departures import BEST_RGB, CHOSEN_RGB
from frontend.scene import EXTRUDE, LAYERS
from frontend.state import job_label
from tests.integration.sandbox import (
    CANVAS,
    CHROMIUM,
    JET_LATS,
    JET_TIMES,
    JET_UPLOAD,
    Sandbox,
    canvas_size,
    jet_currents,
    open_viewer,
    wait_for,
    world_to_pixel,
)

pytestmark = [
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
    pytest.mark.timeout(420),
    pytest.mark.xdist_group("browser"),  # one worker for the modules on the shared viewer_sandbox and chromium
]

REPO = Path(__file__).resolve().parents[2]
EPISODES = 300


@pytest.fixture(scope="module")
def setup(chromium: Any, viewer_sandbox: Sandbox) -> Iterator[dict[str, Any]]:  # chromium first: no Playwright, no server
    sandbox = viewer_sandbox
    field, spec = sandbox.create_field(REPO / "scenarios" / "paper-exp2.json")
    runs = [{"algorithm": "qlearning", "reward": reward, "episodes": EPISODES, "seed": 0} for reward in ("energy", "lan")]
    jobs = {job["reward"]: job for job in sandbox.train(field["id"], spec, runs)}
    handle = start_viewer(sandbox.url, "127.0.0.1", 0, poll_s=1.0)
    try:
        page = open_viewer(chromium, handle.url, timeout_ms=120_000)  # a shared 2-core machine can be slow
        try:
            client = wait_for(lambda: next(iter(handle.server.get_clients().values()), None), 30, "the browser's websocket")
            viewer = handle.viewer
            wait_for(lambda: viewer.state.field is not None, 60, "the first field")
            if viewer.state.field["id"] != field["id"]:  # the sandbox is shared: another browser module's field came first
                choose(page, "Field", field_option(field))
                wait_for(lambda: viewer.state.field["id"] == field["id"], 60, "the Exp 2 field")
            pose = mapframe.top_down_pose(viewer.state.frame)
            wait_for(lambda: np.allclose(client.camera.position, pose[0], atol=0.5), 30, "the top-down camera")
            # The planner's reference routes come last (after the learned ones): the pictures start from the full scene.
            wait_for(lambda: viewer.state.routes and "/planner/routes" in viewer.scene.handles, 120, "the first routes")
            yield {"sandbox": sandbox, "viewer": viewer, "page": page, "client": client, "jobs": jobs, "spec": spec, "browser": chromium}
        finally:
            page.close()
    finally:
        handle.stop()


def canvas_pixels(page: Any) -> np.ndarray:
    """(H, W, 3) uint8 of the three.js canvas as rendered, after the scene has settled."""
    from PIL import Image

    page.wait_for_timeout(1500)
    # A page screenshot clipped to the canvas: an element screenshot first waits for the element to be
    # "stable" over animation frames, which a busy 2-core machine under software WebGL may not give in 30 s.
    box = page.locator(CANVAS).bounding_box()
    assert box is not None
    png = page.screenshot(clip=box, timeout=120_000)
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
    slow, rim = tuple(colors.colormap_rgb(0.05)), tuple(colors.colormap_rgb(0.85))
    loaded = canvas_pixels(page)
    deadline = time.monotonic() + 60
    while (near(loaded, slow) <= 2000 or near(loaded, rim) <= 2000) and time.monotonic() < deadline:
        loaded = canvas_pixels(page)  # software WebGL on a busy machine: the map's texture can lag the first frames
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
    assert near(loaded, slow) > 2000
    assert near(loaded, rim) > 2000
    assert near(empty, slow) == 0
    # The routes layer: the selected job's colour is on the map with it and gone without it (lines are lit, so
    # the rendered shade is near, not equal to, the input colour; viridis, land and the white planner are far).
    # Counting that colour, rather than diffing the two pictures, keeps the check blind to anything else that
    # is redrawn in between (the arrows re-space when the camera settles).
    job = viewer.state.selected_jobs()[0]
    route_rgb = tuple(colors.route_color(job["algorithm"], job["reward"]))
    with_routes = canvas_pixels(page)
    page.get_by_label("Routes", exact=True).uncheck()
    try:
        without_routes = canvas_pixels(page)
    finally:
        page.get_by_label("Routes", exact=True).check()
    assert near(with_routes, route_rgb, 70) > 1500
    assert near(without_routes, route_rgb, 70) < 50
    assert "/planner/routes" in viewer.scene.handles
    page.get_by_text("planner", exact=True).first.wait_for(timeout=5_000)


def test_click_on_the_map_adds_a_route_through_the_api(setup: dict[str, Any]) -> None:
    page, viewer, client, sandbox = setup["page"], setup["viewer"], setup["client"], setup["sandbox"]
    job = viewer.state.selected_jobs()[0]
    target = (60.0, 15.0)  # open water south of the islands, left of the control panel
    before = len(viewer.state.starts)
    x, y = world_to_pixel(client.camera, (*viewer.state.frame.to_scene([target])[0], 0.0), canvas_size(page))
    page.mouse.click(x, y)
    wait_for(lambda: len(viewer.state.starts) == before + 1 and len(viewer.state.routes.get(job["id"], [])) == before + 1, 60, "the clicked route")
    start = viewer.state.starts[-1]
    assert np.hypot(start[0] - target[0], start[1] - target[1]) < 1.5  # the click landed where it was aimed
    drawn = viewer.state.routes[job["id"]][-1]
    assert np.allclose(drawn["points"][0], start, atol=1e-6)
    # The same query, asked of the API directly, gives the route the viewer drew.
    direct = sandbox.http.post(f"/v1/jobs/{job['id']}/paths", json={"starts": [list(start)]}).json()["paths"][0]
    assert direct["effort"] == pytest.approx(drawn["effort"]) and direct["points"] == drawn["points"]
    # ... and the table in the page has the new row, effort included.
    page.get_by_text(formats.format_point(start), exact=True).first.wait_for(timeout=30_000)
    page.get_by_role("cell", name=formats.format_effort(drawn["effort"]), exact=True).first.wait_for(timeout=15_000)


def test_click_inside_an_island_shows_the_api_refusal(setup: dict[str, Any]) -> None:
    from app.domain.navigation.obstacles import points_in_polygon

    page, viewer, client = setup["page"], setup["viewer"], setup["client"]
    island = np.asarray(setup["spec"]["obstacles"][0], dtype=np.float64)
    inside = island.mean(axis=0)
    assert points_in_polygon(inside[None, :], island)[0]
    before = list(viewer.state.starts)
    page.mouse.click(*world_to_pixel(client.camera, (*viewer.state.frame.to_scene([inside])[0], 0.0), canvas_size(page)))
    page.get_by_text(re.compile("refused")).wait_for(timeout=45_000)
    assert viewer.state.starts == before


def test_choosing_another_job_redraws_the_routes(setup: dict[str, Any]) -> None:
    page, viewer, jobs = setup["page"], setup["viewer"], setup["jobs"]
    energy, lan = jobs["energy"], jobs["lan"]
    page.get_by_label("Jobs").click()
    page.get_by_role("option", name=job_label(energy), exact=True).click()
    wait_for(lambda: f"/paths/{energy['id']}" in viewer.scene.handles, 30, "the energy job's routes")
    red_before = near(canvas_pixels(page), colors.route_color("qlearning", "energy"), 60)
    energy_routes = [p["points"] for p in viewer.state.routes[energy["id"]]]

    page.get_by_label("Jobs").click()
    page.get_by_role("option", name=job_label(lan), exact=True).click()
    wait_for(
        lambda: f"/paths/{lan['id']}" in viewer.scene.handles and f"/paths/{energy['id']}" not in viewer.scene.handles, 30, "the lan job's routes"
    )
    lan_routes = [p["points"] for p in viewer.state.routes[lan["id"]]]
    red_after = near(canvas_pixels(page), colors.route_color("qlearning", "energy"), 60)
    assert lan_routes != energy_routes  # another policy, other routes, from the same starts
    assert red_before > 100 and red_after < red_before / 4  # and the energy colour left the map
    page.get_by_role("cell", name="Q·lan s0").first.wait_for(timeout=15_000)


# --- what a user meets in the first minutes (issue 12) ------------------------------------

FIELD_B = {
    "source": "lamb",
    "name": "browser-test-b",
    "bounds": {"x_min": 0, "x_max": 1200, "y_min": 0, "y_max": 1000},
    "vortices": [{"x": 300, "y": 300, "delta": 100, "gamma": -500}, {"x": 700, "y": 700, "delta": 100, "gamma": 500}],
    "starts": [[150, 150], [150, 850], [900, 120]],
}


def field_option(field: dict[str, Any]) -> str:
    return f"{field['name']} · {str(field['id'])[:8]}"


def dropdown(page: Any, label: str) -> Any:
    """A viser dropdown by its label (a Mantine Select: role combobox; ``get_by_label(exact=True)`` misses some)."""
    return page.get_by_role("combobox", name=label, exact=True)


def open_dropdown(page: Any, label: str) -> None:
    """Open a dropdown's list. ``force``: under software WebGL on a busy machine the panel's frames come too
    slowly for Playwright's "stable" check, though the element is visible and enabled."""
    dropdown(page, label).click(force=True)


def choose(page: Any, label: str, option: str) -> None:
    open_dropdown(page, label)
    page.get_by_role("option", name=option, exact=True).click(force=True)  # the list animates in: "stable" can lag as above


def test_a_field_created_through_the_api_appears_in_the_dropdown(setup: dict[str, Any]) -> None:
    page, sandbox = setup["page"], setup["sandbox"]
    response = sandbox.http.post("/v1/fields", json=FIELD_B)
    assert response.status_code == 201, response.text
    field = setup["field_b"] = response.json()
    job = sandbox.http.post(
        "/v1/jobs", json={"field_id": field["id"], "goal": [1100, 900], "algorithm": "qlearning", "episodes": EPISODES, "seed": 0}
    )
    assert job.status_code == 202, job.text
    setup["job_b"] = job.json()
    open_dropdown(page, "Field")
    try:
        page.get_by_role("option", name=field_option(field), exact=True).wait_for(timeout=6_000)
    finally:
        page.keyboard.press("Escape")


def test_switching_fields_shows_the_new_fields_own_default_routes(setup: dict[str, Any]) -> None:
    page, viewer, sandbox = setup["page"], setup["viewer"], setup["sandbox"]
    field_b, job_b = setup["field_b"], setup["job_b"]
    sandbox._wait([job_b["id"]], 300)
    field_a = next(f for f in viewer.state.fields if f["id"] == setup["jobs"]["energy"]["field_id"])
    a_starts = [tuple(s) for s in setup["spec"]["starts"]]
    b_starts = [tuple(map(float, s)) for s in FIELD_B["starts"]]
    # Back and forth: each switch must land on the new field's own starts and routes (a poll that raced the
    # switch used to put the old field's jobs back and drop every new start as "outside the workspace").
    for field, job_id, starts in [(field_b, job_b["id"], b_starts), (field_a, None, a_starts)] * 3:
        choose(page, "Field", field_option(field))

        def shown(field: dict[str, Any] = field, job_id: str | None = job_id, starts: list[Any] = starts) -> bool:
            with viewer.lock:
                if viewer.state.field is None or viewer.state.field["id"] != field["id"] or not viewer.state.routes:
                    return False
                ids = [j["id"] for j in viewer.state.selected_jobs()]
                return (job_id is None or ids == [job_id]) and all(len(viewer.state.routes.get(i, [])) == len(starts) for i in ids)

        wait_for(shown, 60, f"the routes of {field['name']}")
        page.wait_for_timeout(1500)  # a late, stale poll would land here
        assert shown(), viewer.gui.status_md.content
        assert [tuple(s) for s in viewer.state.starts] == starts
        assert "Dropped" not in viewer.gui.status_md.content


def test_the_learning_curve_is_drawn(setup: dict[str, Any]) -> None:
    from PIL import Image

    page, viewer = setup["page"], setup["viewer"]
    job = viewer.state.selected_jobs()[0]
    chart = page.locator(".uplot canvas").first
    chart.wait_for(timeout=15_000)
    chart.scroll_into_view_if_needed()
    page.wait_for_timeout(1000)
    box = chart.bounding_box()
    assert box is not None
    pixels = np.asarray(Image.open(io.BytesIO(page.screenshot(clip=box))).convert("RGB"))
    stroke = near(pixels, colors.route_color(job["algorithm"], job["reward"]), 60)
    rows = np.flatnonzero((np.abs(pixels.astype(int) - np.array(colors.route_color(job["algorithm"], job["reward"]))).sum(-1) < 60).any(axis=1))
    assert stroke > 100, "no curve pixels"
    assert rows.max() - rows.min() > 0.2 * pixels.shape[0], "the curve is flat: no y range"


def test_the_3d_view_keeps_the_routes_on_the_map(setup: dict[str, Any]) -> None:
    page, viewer = setup["page"], setup["viewer"]
    open_dropdown(page, "View")
    page.get_by_role("option", name=re.compile("^3-D")).click()
    try:
        wait_for(lambda: viewer.scene.is_3d, 15, "the 3-D view")
        page.wait_for_timeout(1000)
        with viewer.lock:
            routes = [h for n, h in viewer.scene.handles.items() if n.startswith(("/paths/", "/planner/"))]
            assert routes
            z = np.concatenate([np.asarray(h.points)[..., 2].ravel() for h in routes])
        assert z.min() >= 0.0
        assert z.max() <= EXTRUDE + 0.5  # on, or just above, the extruded land and islands
        job = viewer.state.selected_jobs()[0]
        assert near(canvas_pixels(page), colors.route_color(job["algorithm"], job["reward"]), 70) > 300
    finally:
        open_dropdown(page, "View")
        page.get_by_role("option", name=re.compile("^2-D")).click()


def assert_table_fits(page: Any) -> None:
    """The route table's last column ends inside the window."""
    header = page.get_by_role("columnheader", name="effort ratio").first
    header.wait_for(timeout=15_000)
    box = header.bounding_box()
    assert box is not None and box["x"] + box["width"] <= page.viewport_size["width"]


def test_the_route_table_fits_the_window(setup: dict[str, Any]) -> None:
    assert_table_fits(setup["page"])


def test_the_api_docs_work_without_the_network(setup: dict[str, Any]) -> None:
    browser, sandbox = setup["browser"], setup["sandbox"]
    context = browser.new_context()
    outside: list[str] = []

    def local_only(route: Any) -> None:
        if route.request.url.startswith(sandbox.url):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    context.route("**/*", local_only)
    try:
        page = context.new_page()
        page.goto(f"{sandbox.url}/docs")
        page.get_by_text("/v1/jobs/{job_id}/paths").first.wait_for(timeout=60_000)  # Swagger UI drew the operations
        assert outside == []  # ... from local files alone
        page.goto(f"{sandbox.url}/redoc")
        page.get_by_text("Energy-efficient vessel routes").first.wait_for(timeout=60_000)
        page.get_by_text("/v1/jobs/{job_id}/paths").first.wait_for(state="attached", timeout=60_000)
        # ReDoc's bundle asks for its own logo from its CDN (blocked here); the documentation does not need it.
        assert {url.rsplit("/", 1)[-1] for url in outside} <= {"logo-mini.svg"}
    finally:
        context.close()


def time_slider(page: Any, unit: str = "h") -> tuple[Any, Any]:
    """The time slider's thumb and its number box (viser labels the slider's root div, which ``get_by_label`` skips).
    Look them up just before use: a new axis (routes arriving later) replaces the slider."""
    root = page.locator(f'[id="{page.locator("label", has_text=f"Time ({unit})").get_attribute("for")}"]')
    return root.get_by_role("slider"), root.locator("xpath=..").locator("input.mantine-NumberInput-input")


def row_of_lat(page: Any, viewer: Any, client: Any, lat: float) -> float:
    grid, frame = viewer.state.grid, viewer.state.frame
    ((x, y),) = frame.to_scene([(frame.x_min + frame.width / 2, grid.lat_to_y(lat))])
    return world_to_pixel(client.camera, (x, y, 0.0), canvas_size(page))[1]


def look(page: Any, viewer: Any, client: Any) -> tuple[float, list[tuple[float, float]]]:
    """What the page draws (arrows hidden): the canvas row of the jet (the median row of its top-speed colour,
    viridis yellow) and the vessel markers (dark rims), each checked against where the state puts it."""
    pixels = canvas_pixels(page).astype(int)
    rows = np.nonzero(np.abs(pixels - colors.colormap_rgb(0.97).astype(int)).sum(axis=-1) < 60)[0]
    assert rows.size > 2000, "the jet's colour is not on the map"
    dark = np.argwhere(np.abs(pixels - np.array(colors.VESSEL_RIM_RGB)).sum(axis=-1) < 60)
    size = canvas_size(page)
    with viewer.lock:
        expected = [world_to_pixel(client.camera, (*viewer.state.frame.to_scene([xy])[0], 0.0), size) for xy, _ in viewer.state.vessels()]
    assert expected
    for x, y in expected:  # a dark rim (about 10 px out) round a disc of the route's colour
        assert (np.hypot(dark[:, 1] - x, dark[:, 0] - y) < 16).sum() > 20, f"no vessel drawn at ({x:.0f}, {y:.0f}) px"
    return float(np.median(rows)), expected


@pytest.fixture(scope="module")
def jet(setup: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[str, Any]]:
    """The moving-jet NetCDF uploaded as a field (three daily snapshots) and a tiny Q-learning job on it."""
    data = jet_currents(tmp_path_factory.mktemp("jet") / "jet.nc").read_bytes()
    uploaded = setup["sandbox"].http.post("/v1/fields", files={"file": ("jet.nc", data, "application/x-netcdf")}, data=JET_UPLOAD)
    assert uploaded.status_code == 201, uploaded.text
    field = uploaded.json()
    (job,) = setup["sandbox"].train(field["id"], {"goal": [60_000, 20_000]}, [{"algorithm": "qlearning", "episodes": 5, "max_steps": 40, "seed": 0}])
    return field, job


@contextmanager
def showing(setup: dict[str, Any], field: dict[str, Any], job: dict[str, Any]) -> Iterator[None]:
    """The viewer on ``field`` with ``job``'s and the planner's routes drawn; the first field again afterwards."""
    page, viewer = setup["page"], setup["viewer"]
    home = viewer.state.field
    wait_for(lambda: field_option(field) in viewer.state.field_labels, 30, "the uploaded field in the list")
    choose(page, "Field", field_option(field))
    try:
        wait_for(lambda: viewer.state.field["id"] == field["id"] and viewer.state.routes.get(job["id"]) and viewer.state.planner_routes, 240, "its routes")
        yield
    finally:
        choose(page, "Field", field_option(home))
        wait_for(lambda: viewer.state.field["id"] == home["id"] and viewer.state.routes, 60, "the first field again")


def test_the_time_slider_redraws_the_field_and_moves_the_vessels(setup: dict[str, Any], jet: tuple[dict[str, Any], dict[str, Any]]) -> None:
    page, viewer, client = setup["page"], setup["viewer"], setup["client"]
    field, job = jet
    with showing(setup, field, job):
        try:
            page.get_by_text("2024-03-01 00:00 UTC", exact=True).first.wait_for(timeout=15_000)  # the shown time, in the field's units
            page.get_by_label("Flow arrows", exact=True).uncheck(force=True)  # dark arrows would pass for vessel rims (force: as in open_dropdown)
            wait_for(lambda: not viewer.gui.layer_on("Flow arrows"), 30, "the arrows hidden")
            # The route table: when each route leaves and arrives, as UTC dates (the year in the cell's tooltip),
            # and with lon/lat starts and dates it still fits the window.
            for header in ("dep.", "arr."):
                page.get_by_role("columnheader", name=header).first.wait_for(timeout=15_000)
            rows = viewer.state.route_rows()
            assert {r.departure for r in rows} == {"2024-03-01 00:00"}
            page.get_by_role("cell", name="03-01 00:00", exact=True).first.wait_for(timeout=15_000)
            last_arrival = rows[-1].arrival[5:]  # "2024-03-01 13:27" -> "03-01 13:27"
            page.get_by_role("cell", name=last_arrival, exact=True).first.wait_for(timeout=15_000)
            assert page.get_by_role("cell", name="03-01 00:00", exact=True).first.get_attribute("title") == "2024-03-01 00:00 UTC"
            assert_table_fits(page)

            # At the first time the jet runs in the south; the vessels are at their starts.
            jet_row, at_start = look(page, viewer, client)
            assert abs(jet_row - row_of_lat(page, viewer, client, JET_LATS[0])) < 25

            # The slider to its end: the field is the last snapshot's (the jet in the north) and the vessels move on.
            thumb, _ = time_slider(page)
            thumb.focus()
            page.keyboard.press("End")
            wait_for(lambda: viewer.state.time == viewer.state.axis.last, 30, "the slider's end")
            jet_row, at_end = look(page, viewer, client)
            assert abs(jet_row - row_of_lat(page, viewer, client, JET_LATS[2])) < 25
            assert max(np.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(at_start, at_end, strict=True)) > 50

            # Typed into the slider's box: a day in, the jet mid-box; then the routes leave at that time.
            _, number = time_slider(page)
            number.fill("24")
            number.press("Enter")
            wait_for(lambda: viewer.state.time == viewer.state.axis.from_slider(24), 30, "the slider at 24 h")
            page.get_by_role("button", name="Depart at this time").click(timeout=90_000)
            wait_for(lambda: viewer.state.departure == viewer.state.time, 90, "the click on Depart at this time")
            page.get_by_role("cell", name="03-02 00:00", exact=True).first.wait_for(timeout=120_000)  # the routes asked again
            with viewer.lock:
                assert {p["departure"] for p in viewer.state.routes[job["id"]] + viewer.state.planner_routes} == {JET_TIMES[1]}
            jet_row, at_departure = look(page, viewer, client)  # leaving now: every vessel is at its start
            assert abs(jet_row - row_of_lat(page, viewer, client, JET_LATS[1])) < 25
            assert np.allclose(at_departure, at_start, atol=1.0)
        finally:
            page.get_by_label("Flow arrows", exact=True).check(force=True)


def test_clicking_a_departure_on_the_chart_draws_its_route_and_moves_the_slider(
    setup: dict[str, Any], jet: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    page, viewer, client, sandbox = setup["page"], setup["viewer"], setup["client"], setup["sandbox"]
    field, job = jet
    panel = viewer.departures
    with showing(setup, field, job):
        panel.count.value = 2  # at 0 and 48 h: two planner runs
        page.get_by_text("Departures", exact=True).first.click(force=True)  # the folder opens
        page.get_by_role("button", name="Search departures").click(timeout=30_000)
        chart = wait_for(lambda: panel.chart, 180, "the departure chart")
        sweep = panel.sweep
        assert sweep is not None and sweep.best is not None and len(sweep.entries) == 2
        wait_for(lambda: np.allclose(client.camera.position, viewer.scene.pose(viewer.state.frame)[0], atol=0.5), 30, "the view of map and chart")
        # The page draws the chart, the best bar green. (Until a frame with the new view is drawn, the browser casts
        # a click's ray from the old camera, so this also makes the click below land on the chart.)
        wait_for(lambda: near(canvas_pixels(page), BEST_RGB, 30) > 500, 60, "the best bar drawn")
        k = 1 - sweep.best  # not the best: that one is shown when the chart appears
        page.mouse.click(*world_to_pixel(client.camera, (*chart.bar_center(k), 0.0), canvas_size(page)))
        wait_for(lambda: panel.chosen == k, 30, f"the clicked departure ({viewer.gui.status_md.content})")
        entry = sweep.entries[k]
        # The API, asked for that departure alone, plans the route the viewer drew.
        body = {"goal": job["goal"], "obstacles": job["obstacles"], "starts": [list(viewer.state.starts[-1])], "departure": entry["departure"]}
        direct = sandbox.http.post(f"/v1/fields/{field['id']}/plan", json=body).json()["paths"][0]
        assert direct["effort"] == pytest.approx(entry["effort"])
        expected = meshes.route_segments(viewer.state.frame.to_scene(direct["points"]))
        with viewer.lock:
            drawn = np.asarray(viewer.scene.handles["/departures/route"].points)
            seconds = tl.to_seconds(entry["departure"])
            assert viewer.state.time == pytest.approx(seconds, abs=1.0)
        np.testing.assert_allclose(drawn[..., :2], expected[..., :2], atol=1e-3)
        # The page's slider shows that departure's time (h after the field's first), and its bar is dark.
        _, number = time_slider(page)
        wait_for(lambda: float(number.input_value()) == pytest.approx(viewer.state.axis.to_slider(seconds), abs=0.01), 30, "the slider moved")
        assert near(canvas_pixels(page), CHOSEN_RGB, 30) > 500
