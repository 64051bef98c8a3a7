"""The viewer in a real browser on analytic fields that change in time (drifting Lamb vortices).

Such a field lists one time (t = 0, the closed form holds at every time), yet its flow moves: the
viewer gives it a time slider over ``timeline.analytic_span`` and a departure chart like data with
several snapshots, while a static Lamb field keeps no slider. Set-up: paper-exp1 (static) and
drifting-vortices (120 x 100 m) on the browser modules' shared ``flowroute serve`` (``viewer_sandbox``),
one tiny Q-learning job on the drifting field, the viewer in-process, one page of the shared Chromium.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frontend import mapframe, meshes
from frontend import timeline as tl
from frontend.app import start_viewer
from frontend.departures import BEST_RGB, CHOSEN_RGB
from tests.integration.sandbox import CHROMIUM, Sandbox, canvas_size, open_viewer, wait_for, world_to_pixel
from tests.integration.test_viewer_browser import canvas_pixels, choose, field_option, near, time_slider

pytestmark = [
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
    pytest.mark.timeout(420),
    pytest.mark.xdist_group("browser"),  # one worker for the modules on the shared viewer_sandbox and chromium
]

REPO = Path(__file__).resolve().parents[2]
SPAN = 240.0
"""Two crossings of drifting-vortices' 120 m side at 1 m/s: the slider's and the departure search's window (s)."""


@pytest.fixture(scope="module")
def setup(chromium: Any, viewer_sandbox: Sandbox) -> Iterator[dict[str, Any]]:  # chromium first: no Playwright, no server
    sandbox = viewer_sandbox
    static, _ = sandbox.create_field(REPO / "scenarios" / "paper-exp1.json")  # first: the field the viewer opens on (alone)
    spec = json.loads((REPO / "scenarios" / "drifting-vortices.json").read_text())
    body = {"source": "lamb", "name": spec["name"], "bounds": spec["bounds"], "vortices": spec["vortices"], "starts": [spec["starts"][-1]]}
    response = sandbox.http.post("/v1/fields", json=body)  # one start: one learned and one planned route to wait for
    assert response.status_code == 201, response.text
    drifting = response.json()
    assert static["times"] == drifting["times"] == [0.0]  # the API lists one time for both
    assert (static["time_varying"], drifting["time_varying"]) == (False, True)  # and says which one moves
    (job,) = sandbox.train(drifting["id"], spec, [{"algorithm": "qlearning", "episodes": 5, "max_steps": 40, "seed": 0}])
    handle = start_viewer(sandbox.url, "127.0.0.1", 0, poll_s=1.0)
    try:
        page = open_viewer(chromium, handle.url, timeout_ms=120_000)
        try:
            client = wait_for(lambda: next(iter(handle.server.get_clients().values()), None), 30, "the browser's websocket")
            viewer = handle.viewer
            wait_for(lambda: viewer.state.field is not None, 60, "the first field")
            if viewer.state.field["id"] != static["id"]:  # the sandbox is shared: another browser module's field came first
                choose(page, "Field", field_option(static))
            wait_for(lambda: viewer.state.field is not None and viewer.state.field["id"] == static["id"], 60, "the static field")
            pose = mapframe.top_down_pose(viewer.state.frame)
            wait_for(lambda: np.allclose(client.camera.position, pose[0], atol=0.5), 30, "the top-down camera")
            yield {"sandbox": sandbox, "viewer": viewer, "page": page, "client": client, "static": static, "drifting": drifting, "job": job}
        finally:
            page.close()
    finally:
        handle.stop()


def show_drifting(setup: dict[str, Any]) -> None:
    """The viewer on the drifting field, its job's and the planner's routes drawn."""
    page, viewer, drifting, job = setup["page"], setup["viewer"], setup["drifting"], setup["job"]

    def shown() -> bool:
        with viewer.lock:
            state = viewer.state
            return bool(state.field and state.field["id"] == drifting["id"] and state.routes.get(job["id"]) and state.planner_routes)

    if not shown():
        choose(page, "Field", field_option(drifting))
    try:
        wait_for(shown, 240, "its routes")
    except TimeoutError as exc:
        state = viewer.state
        raise AssertionError(f"{exc}: field {state.field and state.field['name']}, routes {list(state.routes)}, {viewer.gui.status_md.content}") from None


def slider_label(page: Any) -> Any:
    return page.locator("label", has_text=re.compile(r"^Time \((s|h)\)$"))


def test_a_drifting_analytic_field_shows_the_time_slider_and_a_static_one_does_not(setup: dict[str, Any]) -> None:
    page, viewer, job = setup["page"], setup["viewer"], setup["job"]
    # The static field (no drift): no axis, and the page shows no time slider.
    page.get_by_text("Clear starts").wait_for(timeout=15_000)
    assert viewer.state.axis is None
    assert not any(label.is_visible() for label in slider_label(page).all())

    show_drifting(setup)
    axis = viewer.state.axis
    assert axis is not None and axis.analytic and axis.unit == "s" and axis.window == (0.0, SPAN)
    latest = max(tl.to_seconds(p["arrival"]) for p in viewer.state.routes[job["id"]] + viewer.state.planner_routes)
    assert axis.last == max(SPAN, latest)  # the slider reaches every arrival
    slider_label(page).first.wait_for(state="visible", timeout=30_000)
    page.get_by_text(re.compile(r"Shown: 0 s\b")).first.wait_for(timeout=60_000)  # the shown time, in the field's units

    # Typed into the slider's box: the flow drawn is the closed form's at that time (the vortices have moved).
    before = viewer.state.grid
    _, number = time_slider(page, "s")
    number.fill("120")
    number.press("Enter")
    wait_for(lambda: viewer.state.time == 120.0, 30, "the slider at 120 s")
    after = viewer.state.grid
    assert before is not None and after is not None
    assert float(np.nanmax(np.hypot(after.u - before.u, after.v - before.v))) > 0.1  # m/s: vortices 12-19 m away
    wait_for(lambda: "Shown: **2 min**" in viewer.gui.time_md.content, 30, "the shown time in the panel")
    page.get_by_text(re.compile(r"Shown: 2 min\b")).first.wait_for(timeout=60_000)  # a loaded 2-core machine renders slowly


def test_clicking_a_departure_of_a_drifting_field_draws_its_route_and_moves_the_slider(setup: dict[str, Any]) -> None:
    page, viewer, client, sandbox, drifting, job = (setup[k] for k in ("page", "viewer", "client", "sandbox", "drifting", "job"))
    show_drifting(setup)
    panel = viewer.departures
    panel.count.value = 3  # at 0, 120 and 240 s: three planner runs
    page.get_by_text("Departures", exact=True).first.click(force=True)  # the folder opens
    page.get_by_role("button", name="Search departures").click(timeout=30_000)
    # The chart, or the panel's answer when there is none (before analytic fields had a time axis: "one snapshot").
    wait_for(lambda: panel.chart is not None or panel.status_md.content not in ("", "Searching ..."), 180, "the departure search")
    chart = panel.chart
    assert chart is not None, panel.status_md.content
    sweep = panel.sweep
    assert sweep is not None and sweep.best is not None
    assert [e["departure"] for e in sweep.entries] == [0.0, 120.0, 240.0]  # the analytic window, in field seconds
    reached = [e["effort"] for e in sweep.entries if e["reached"]]
    assert len(reached) == 3 and sweep.entries[sweep.best]["effort"] == min(reached)
    assert max(reached) > 1.02 * min(reached)  # the drift matters: when to leave changes the effort
    wait_for(lambda: np.allclose(client.camera.position, viewer.scene.pose(viewer.state.frame)[0], atol=0.5), 30, "the view of map and chart")
    wait_for(lambda: near(canvas_pixels(page), BEST_RGB, 30) > 500, 60, "the best bar drawn")

    k = next(i for i in range(3) if i != sweep.best and sweep.entries[i]["departure"] != viewer.state.time)
    page.mouse.click(*world_to_pixel(client.camera, (*chart.bar_center(k), 0.0), canvas_size(page)))
    wait_for(lambda: panel.chosen == k, 30, f"the clicked departure ({viewer.gui.status_md.content})")
    entry = sweep.entries[k]
    # The API, asked for that departure alone, plans the route the viewer drew.
    body = {"goal": job["goal"], "obstacles": job["obstacles"], "starts": [list(viewer.state.starts[-1])], "departure": entry["departure"]}
    direct = sandbox.http.post(f"/v1/fields/{drifting['id']}/plan", json=body).json()["paths"][0]
    assert direct["effort"] == pytest.approx(entry["effort"])
    expected = meshes.route_segments(viewer.state.frame.to_scene(direct["points"]))
    with viewer.lock:
        drawn = np.asarray(viewer.scene.handles["/departures/route"].points)
        assert viewer.state.time == pytest.approx(float(entry["departure"]), abs=1e-6)
    np.testing.assert_allclose(drawn[..., :2], expected[..., :2], atol=1e-3)
    # The page's slider shows that departure's time (s after t = 0), and its bar is dark.
    _, number = time_slider(page, "s")
    wait_for(lambda: float(number.input_value()) == pytest.approx(float(entry["departure"]), abs=0.01), 30, "the slider moved")
    assert near(canvas_pixels(page), CHOSEN_RGB, 30) > 500
