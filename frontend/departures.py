"""The viewer's departure search: for the last start clicked, the effort of the planner's route at each
departure in the field's data (``POST /v1/fields/{id}/departures``), charted with the best marked. An analytic
field that changes in time (drifting vortices) has no data span: the search spans ``timeline.analytic_span``
from its reference time, the slider's marked window.

The chart lies in the scene just south of the map, one bar per departure, because viser's panel
charts (uPlot) take no clicks and the scene does: clicking a bar draws that departure's route
and moves the time slider to it. The problem is the selected job's: its goal, obstacles and
vessel, as the planner routes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from frontend import meshes
from frontend import timeline as tl
from frontend.charts import BarChart
from frontend.client import ApiError
from frontend.formats import EFFORT_UNIT, format_effort

if TYPE_CHECKING:
    from frontend.app import Viewer

JSON = dict[str, Any]
DEPARTURE_RGB = (255, 120, 0)
BEST_RGB = (0, 170, 80)
CHOSEN_RGB = (150, 60, 0)
"""The chosen bar, darker than the others (the best stays green when chosen)."""
DEFAULT_DEPARTURES = 11
CHART_HEIGHT = 0.3
GAP = 0.1
"""The chart's height and its gap below the map (room for the map's axis labels), of the map's longer side."""


@dataclass(frozen=True)
class Sweep:
    """One start's departures (in time order) and which one is the best (None: none arrives)."""

    entries: tuple[JSON, ...]
    best: int | None
    geographic: bool

    @classmethod
    def of_answer(cls, answer: JSON, geographic: bool) -> Sweep:
        """The answer of a one-start request: its ``departures`` and the index of its ``best``."""
        entries = tuple(answer["departures"])
        best = answer["best"][0] if answer["best"] else None
        index = next((i for i, e in enumerate(entries) if best is not None and e["departure"] == best["departure"]), None)
        return cls(entries, index, geographic)

    def efforts(self) -> tuple[float, ...]:
        """Each departure's effort, NaN where no route arrives (no bar)."""
        return tuple(float(e["effort"]) if e["reached"] else math.nan for e in self.entries)

    def colors(self, chosen: int | None) -> list[tuple[int, int, int]]:
        """Bar colours: the best green, the chosen one dark, the others orange."""
        return [BEST_RGB if k == self.best else CHOSEN_RGB if k == chosen else DEPARTURE_RGB for k in range(len(self.entries))]

    def when(self, k: int) -> str:
        return tl.time_text(tl.to_seconds(self.entries[k]["departure"]), self.geographic)

    def describe(self, k: int) -> str:
        """One departure in words: its time, its effort (or that it does not arrive), and whether it is the best."""
        e = self.entries[k]
        what = f"effort {format_effort(e['effort'])} {EFFORT_UNIT}" if e["reached"] else "no route arrives"
        return f"{self.when(k)}: {what}{' (the best)' if k == self.best else ''}"


def default_every(times: Sequence[Any], count: int = DEFAULT_DEPARTURES) -> float:
    """A step that gives about ``count`` departures from the first of ``times`` to the last (s), at least 1 s."""
    span = tl.to_seconds(times[-1]) - tl.to_seconds(times[0])
    return max(1.0, span / max(1, count - 1))


class DeparturesPanel:
    """The "Departures" folder (search button, status) and the chart it draws south of the map."""

    def __init__(self, viewer: Viewer, guarded: Callable[[Callable[[], None]], None], on_time: Callable[[], None]) -> None:
        """``guarded`` runs a callback under the viewer's lock with its errors shown; ``on_time`` redraws at the slider's time."""
        self.viewer = viewer
        self.on_time = on_time
        self.sweep: Sweep | None = None
        self.chart: BarChart | None = None
        self.chosen: int | None = None
        gui = viewer.server.gui
        self.folder = gui.add_folder("Departures", expand_by_default=False)
        with self.folder:
            gui.add_markdown(
                "The best time to leave from the last start clicked, for the selected job's goal and vessel, over the "
                "field's data (on an analytic field, the time slider's marked window). "
                "The chart appears below the map: click a bar to draw that departure's route and show its time."
            )
            self.count = gui.add_slider("Count", min=2, max=40, step=1, initial_value=DEFAULT_DEPARTURES)
            self.search_btn = gui.add_button("Search departures")
            self.status_md = gui.add_markdown("")
        self.search_btn.on_click(lambda _: guarded(self.search))

    def search(self) -> None:
        """Ask the API for every departure over the field's data (an analytic field's window) from the last start; chart them."""
        state = self.viewer.state
        field, jobs, axis = state.field, state.selected_jobs(), state.axis
        if field is None or axis is None:
            self.status_md.content = "This field does not change in time: every departure meets the same flow."
            return
        if not state.starts or not jobs:
            self.status_md.content = "Select a job and click a start on the map first."
            return
        job = jobs[0]
        times = field.get("times") or []  # the data's own times (no rounding can leave its span), else the analytic window
        window = [tl.to_api(t, state.geographic_field) for t in axis.window] if axis.analytic else [times[0], times[-1]]
        body: JSON = {
            "goal": list(job["goal"]),
            "obstacles": job.get("obstacles") or [],
            "starts": [list(map(float, state.starts[-1]))],
            "window": window,
            "every": default_every(window, int(self.count.value)),
        }
        if job.get("vessel"):
            body["vessel"] = {k: v for k, v in job["vessel"].items() if k in ("speed", "step_length", "speeds", "max_through_water")}
        self.status_md.content = "Searching ..."
        try:
            answer = state.api.departures(field["id"], body)
        except ApiError as exc:
            self.status_md.content = f"**{exc}**"
            return
        self.show(Sweep.of_answer(answer, state.geographic_field))

    def show(self, sweep: Sweep) -> None:
        """Chart ``sweep`` below the map, frame the map and the chart together, and choose the best departure."""
        self.sweep = sweep
        w, h = self.viewer.state.frame.scene_size
        side = max(w, h)
        self.chart = BarChart(0.0, -(GAP + CHART_HEIGHT) * side, w, CHART_HEIGHT * side, sweep.efforts())
        scene = self.viewer.scene
        scene.below = (GAP + CHART_HEIGHT) * side
        scene.reset_cameras(self.viewer.state.frame)
        self.chosen = None
        self._draw_chart()
        if sweep.best is not None:
            self.choose(sweep.best)
        else:
            self.status_md.content = "No departure arrives."

    def _draw_chart(self) -> None:
        assert self.sweep is not None and self.chart is not None
        sweep, chart, scene = self.sweep, self.chart, self.viewer.scene
        add_label = self.viewer.server.scene.add_label
        scene.drop("/departures/chart")
        scene.put(
            "/departures/chart/bars",
            self.viewer.server.scene.add_image,
            chart.image(sweep.colors(self.chosen)),
            render_width=chart.width,
            render_height=chart.height,
            format="png",
            position=(chart.x0 + chart.width / 2, chart.y0 + chart.height / 2, 0.0),
        )
        top = chart.y0 + chart.height
        title = f"effort ({EFFORT_UNIT}) by departure, best green: click a bar"
        scene.put("/departures/chart/title", add_label, title, position=(chart.x0 + 0.01 * chart.width, top, 0.2), anchor="top-left")
        peak = chart.y0 + chart.height * BarChart.BAR_TOP
        scene.put("/departures/chart/top", add_label, format_effort(chart.top), position=(chart.x0, peak, 0.2), anchor="center-right")
        scene.put("/departures/chart/floor", add_label, format_effort(chart.floor), position=(chart.x0, chart.y0, 0.2), anchor="center-right")
        for k in sorted({0, len(sweep.entries) - 1}):
            x = chart.bar_center(k)[0]
            scene.put(f"/departures/chart/time/{k}", add_label, sweep.when(k), position=(x, chart.y0, 0.2), anchor="top-center", font_screen_scale=0.8)

    def pick(self, scene_xy: Sequence[float]) -> bool:
        """A click on the map plane (scene units): True if it fell on the chart (then its bar is chosen)."""
        if self.chart is None or (k := self.chart.bar_at(float(scene_xy[0]), float(scene_xy[1]))) is None:
            return False
        with self.viewer.lock:
            self.choose(k)
        return True

    def choose(self, k: int) -> None:
        """Draw departure ``k``'s route, mark its bar and move the time slider to its departure."""
        assert self.sweep is not None
        entry = self.sweep.entries[k]
        viewer, state = self.viewer, self.viewer.state
        self.chosen = k
        viewer.scene.drop("/departures/route")
        with viewer.server.atomic():
            if len(entry["points"]) > 1:
                segs = meshes.route_segments(state.frame.to_scene(entry["points"]), z=viewer.scene.z(0.2))
                viewer.scene.put("/departures/route", viewer.server.scene.add_line_segments, segs, DEPARTURE_RGB, thickness=5.0, thickness_units="screen")
            self._draw_chart()
        self.status_md.content = f"Shown: departure {k + 1} of {len(self.sweep.entries)}, **{self.sweep.describe(k)}**."
        axis = state.axis
        if axis is not None:
            viewer.gui.time_slider.value = round(min(max(axis.to_slider(tl.to_seconds(entry["departure"])), 0.0), axis.slider_max), 6)
            self.on_time()

    def clear(self) -> None:
        """No chart, no chosen route (a new field): the 2-D view frames the map alone again."""
        self.sweep = self.chart = self.chosen = None
        self.viewer.scene.below = 0.0
        self.viewer.scene.drop("/departures")
        self.status_md.content = ""
