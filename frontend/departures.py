"""The viewer's departure search: for the last start clicked, the effort of the planner's route at each
departure in the field's data (``POST /v1/fields/{id}/departures``), charted with the best marked.

Choosing a departure in the list draws its route and moves the time slider to it. (viser's uPlot
charts take no clicks, so the chart shows and the list picks; each entry says its effort and marks
the best.) The problem is the selected job's: its goal, obstacles and vessel, as the planner routes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from frontend import meshes
from frontend import timeline as tl
from frontend.client import ApiError

if TYPE_CHECKING:
    from frontend.app import Viewer

JSON = dict[str, Any]
DEPARTURE_RGB = (255, 120, 0)
NO_SWEEP = "(search first)"
BEST_MARK = " ★ best"
DEFAULT_DEPARTURES = 11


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

    def labels(self) -> list[str]:
        """One line per departure for the list: its time, its effort (or why it does not arrive), the best marked."""
        out = []
        for i, e in enumerate(self.entries):
            when = tl.time_text(tl.to_seconds(e["departure"]), self.geographic)
            what = f"effort {e['effort']:.4g}" if e["reached"] else "no route"
            out.append(f"{i + 1}. {when}: {what}{BEST_MARK if i == self.best else ''}")
        return out

    def chart(self, origin: float) -> tuple[tuple[np.ndarray, ...], str]:
        """uPlot data: departure (h or s after ``origin``), effort (NaN where no route), the best alone; and the x unit."""
        seconds = np.array([tl.to_seconds(e["departure"]) - origin for e in self.entries], dtype=np.float64)
        hours = self.geographic or (seconds.max(initial=0.0) > 3 * 3600)
        x = seconds / 3600.0 if hours else seconds
        effort = np.array([e["effort"] if e["reached"] else math.nan for e in self.entries], dtype=np.float64)
        best = np.full_like(effort, math.nan)
        if self.best is not None:
            best[self.best] = effort[self.best]
        return (x, effort, best), ("h" if hours else "s")


def default_every(times: Sequence[Any], count: int = DEFAULT_DEPARTURES) -> float:
    """A step that gives about ``count`` departures over the data's span (s), at least 1 s."""
    span = tl.to_seconds(times[-1]) - tl.to_seconds(times[0])
    return max(1.0, span / max(1, count - 1))


class DeparturesPanel:
    """The "Departures" folder: search button, the chart, the list; draws the chosen route on the map."""

    def __init__(self, viewer: Viewer, guarded: Callable[[Callable[[], None]], None], on_time: Callable[[], None]) -> None:
        """``guarded`` runs a callback under the viewer's lock with its errors shown; ``on_time`` redraws at the slider's time."""
        self.viewer = viewer
        self.on_time = on_time
        self.sweep: Sweep | None = None
        self._chart: Any = None
        self._route: Any = None
        self._quiet = False
        gui = viewer.server.gui
        self.folder = gui.add_folder("Departures", expand_by_default=False)
        with self.folder:
            gui.add_markdown("The best time to leave from the last start clicked, for the selected job's goal and vessel.")
            self.count = gui.add_slider("Departures", min=2, max=40, step=1, initial_value=DEFAULT_DEPARTURES)
            self.search_btn = gui.add_button("Search departures")
            self.status_md = gui.add_markdown("")
            self.list_dd: Any = gui.add_dropdown("Departure", (NO_SWEEP,), hint="Draws its route and shows the map at its time")
        self.search_btn.on_click(lambda _: guarded(self.search))
        self.list_dd.on_update(lambda _: None if self._quiet else guarded(self.choose))

    def search(self) -> None:
        """Ask the API for every departure over the field's data from the last start; chart and list them."""
        state = self.viewer.state
        field, jobs = state.field, state.selected_jobs()
        times = (field or {}).get("times") or []
        if field is None or len(times) < 2:
            self.status_md.content = "This field has one snapshot (no time axis): departures are searched on data with several times."
            return
        if not state.starts or not jobs:
            self.status_md.content = "Select a job and click a start on the map first."
            return
        job = jobs[0]
        body: JSON = {
            "goal": list(job["goal"]),
            "obstacles": job.get("obstacles") or [],
            "starts": [list(map(float, state.starts[-1]))],
            "window": [times[0], times[-1]],
            "every": default_every(times, int(self.count.value)),
        }
        if job.get("vessel"):
            body["vessel"] = {k: v for k, v in job["vessel"].items() if k in ("speed", "step_length", "speeds", "max_through_water")}
        self.status_md.content = "Searching ..."
        try:
            answer = state.api.departures(field["id"], body)
        except ApiError as exc:
            self.status_md.content = f"**{exc}**"
            return
        self.show(Sweep.of_answer(answer, state.geographic_field), tl.to_seconds(times[0]))

    def show(self, sweep: Sweep, origin: float) -> None:
        self.sweep = sweep
        best = sweep.entries[sweep.best] if sweep.best is not None else None
        self.status_md.content = (
            f"Best: **{tl.time_text(tl.to_seconds(best['departure']), sweep.geographic)}**, effort {best['effort']:.4g}"
            if best
            else "No departure arrives."
        )
        self._quiet = True
        try:
            labels = sweep.labels()
            self.list_dd.options = tuple(labels)
            self.list_dd.value = labels[sweep.best or 0]
        finally:
            self._quiet = False
        self._draw_chart(sweep, origin)
        if sweep.best is not None:
            self.choose()

    def _draw_chart(self, sweep: Sweep, origin: float) -> None:
        if self._chart is not None:
            self._chart.remove()
        data, unit = sweep.chart(origin)
        series = (
            viser.uplot.Series(label=f"departure ({unit} after the first time)"),
            viser.uplot.Series(label="effort", stroke="rgba(255, 120, 0, 1)", width=2),
            viser.uplot.Series(
                label="best",
                stroke="rgba(0, 170, 80, 1)",
                width=0,
                points=viser.uplot.Series_Points(show=True, size=12, fill="rgba(0, 170, 80, 1)"),
            ),
        )
        with self.folder:
            self._chart = self.viewer.server.gui.add_uplot(
                data,
                series,
                title="Effort against departure",
                scales={"x": viser.uplot.Scale(time=False, auto=True), "y": viser.uplot.Scale(auto=True)},
                aspect=1.6,
            )

    def chosen(self) -> JSON | None:
        if self.sweep is None or self.list_dd.value not in self.sweep.labels():
            return None
        return self.sweep.entries[self.sweep.labels().index(self.list_dd.value)]

    def choose(self) -> None:
        """Draw the chosen departure's route and move the time slider to its departure."""
        entry = self.chosen()
        if entry is None:
            return
        viewer = self.viewer
        state = viewer.state
        self.clear_route()
        if len(entry["points"]) > 1:
            segs = meshes.route_segments(state.frame.to_scene(entry["points"]), z=viewer.scene.z(0.2))
            self._route = viewer.server.scene.add_line_segments(
                "/departures/route", segs, DEPARTURE_RGB, thickness=5.0, thickness_units="screen"
            )
        axis = state.axis
        if axis is not None:
            viewer.gui.time_slider.value = round(min(max(axis.to_slider(tl.to_seconds(entry["departure"])), 0.0), axis.slider_max), 6)
            self.on_time()

    def clear_route(self) -> None:
        if self._route is not None:
            self._route.remove()
            self._route = None
