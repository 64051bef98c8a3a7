"""The viewer's control panel: viser GUI widgets and the text they show (status, table, legend, chart).

Widgets only: what a callback does is ``frontend.app.Viewer``'s, the data is ``ViewerState``'s.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import viser

from frontend import tables
from frontend.scene import LAYERS
from frontend.state import Chart
from frontend.timeline import TimeAxis

VIEW_2D = "2-D map (north up)"
VIEW_3D = "3-D perspective"
NO_FIELDS = "(no fields)"
NO_JOBS = "(no trained jobs)"


class Gui:
    """The panel, docked right so it never covers the map; shared by every browser tab."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self._quiet = threading.local()
        gui = server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.main_panel.dock_right()
        with gui.add_folder("Data"):
            self.field_dd = gui.add_dropdown("Field", (NO_FIELDS,))
            self.job_dd = gui.add_dropdown("Jobs", (NO_JOBS,), hint="A job, or all succeeded jobs of a batch")
            self.view_dd = gui.add_dropdown("View", (VIEW_2D, VIEW_3D))
            self.status_md = gui.add_markdown("Connecting to the API ...")
        self.time_folder = gui.add_folder("Time", visible=False)  # shown for fields that change in time
        with self.time_folder:
            self.time_slider: Any = gui.add_slider("Time", min=0, max=1, step=1, initial_value=0)
            self.time_md = gui.add_markdown("")
            self.depart_btn = gui.add_button("Depart at this time", hint="Every route is asked again, leaving at the shown time")
        with gui.add_folder("Layers"):
            self.layer_cb = {name: gui.add_checkbox(name, True) for name in LAYERS}
            self.density = gui.add_slider("Arrows across view", min=8, max=80, step=1, initial_value=36)
            self.follow_zoom = gui.add_checkbox("Arrows follow zoom", True)
            self.colorbar = gui.add_html("")
        with gui.add_folder("Routes"):
            gui.add_markdown("Click on the map to add a start; every selected job and the planner route from it.")
            self.clear_btn = gui.add_button("Clear starts")
            self.legend = gui.add_html("")
            self.table = gui.add_html(tables.route_table_html([]))
        self.training_folder = gui.add_folder("Training")
        with self.training_folder:
            self.progress_md = gui.add_markdown("")
        self._curve: Any = None

    @property
    def quiet(self) -> bool:
        """True while the viewer itself is changing a dropdown (its callback must not act on that)."""
        return bool(getattr(self._quiet, "on", False))

    @property
    def is_3d(self) -> bool:
        return self.view_dd.value == VIEW_3D

    def layer_on(self, layer: str) -> bool:
        return bool(self.layer_cb[layer].value)

    def status(self, text: str) -> None:
        self.status_md.content = text

    def set_options(self, dropdown: Any, options: Sequence[str], value: str) -> None:
        """Replace a dropdown's options and value, if they changed, without acting on its callback."""
        options = tuple(options) or ((NO_FIELDS,) if dropdown is self.field_dd else (NO_JOBS,))
        value = value if value in options else options[0]
        if tuple(dropdown.options) == options and dropdown.value == value:
            return
        self._quiet.on = True
        try:
            dropdown.options = options
            dropdown.value = value
        finally:
            self._quiet.on = False

    def show_text(self, content: Any, text: str) -> None:
        """Assign markdown only when it changed: every update makes each browser render again."""
        if content.content != text:
            content.content = text

    def set_time_axis(self, axis: TimeAxis | None, value_s: float | None, on_change: Callable[[], None]) -> None:
        """A new slider for ``axis`` (its range, unit and the snapshots as marks) at ``value_s`` field seconds,
        or the time folder hidden for a field that does not change in time. viser cannot change a slider's marks, so it
        is replaced."""
        self.time_folder.visible = axis is not None
        if axis is None or value_s is None:
            return
        order = self.time_slider.order
        self.time_slider.remove()
        with self.time_folder:
            self.time_slider = self.server.gui.add_slider(
                f"Time ({axis.unit})",
                min=0.0,
                max=axis.slider_max,
                step=axis.step,
                initial_value=round(min(max(axis.to_slider(value_s), 0.0), axis.slider_max), 6),
                marks=axis.marks(),
                hint=(
                    "From the field's reference time (it holds at every time); the marks end the departure search"
                    if axis.analytic
                    else "From the field's first time; the marks are its snapshots"
                ),
                order=order,
            )
        self.time_slider.on_update(lambda _: on_change())

    def show_routes(self, rows: Sequence[tables.RouteRow], legend: Sequence[tuple[str, tuple[int, int, int]]], geographic: bool) -> None:
        self.table.content = tables.route_table_html(rows, "start (lon, lat)" if geographic else "start")
        self.legend.content = tables.legend_html(legend) if legend else ""

    def show_chart(self, chart: Chart | None) -> None:
        """The learning curves (uPlot), replaced as a whole."""
        if self._curve is not None:
            self._curve.remove()
            self._curve = None
        if chart is None:
            return
        data = [chart.episodes, *(s.values for s in chart.series)]
        series = [viser.uplot.Series(label="episode")] + [
            viser.uplot.Series(label=s.label, stroke=f"rgba{(*s.rgb, s.alpha)}", width=s.width) for s in chart.series
        ]
        bands = [
            viser.uplot.Band(series=(k + 1, s.band_of), fill=f"rgba{(*s.rgb, 0.15)}")
            for k, s in enumerate(chart.series)
            if s.band_of is not None
        ]
        with self.training_folder:
            self._curve = self.server.gui.add_uplot(
                tuple(data),
                tuple(series),
                title="Smoothed return per episode",
                bands=tuple(bands) or None,
                scales={"x": viser.uplot.Scale(time=False, auto=True), "y": viser.uplot.Scale(auto=True)},
                aspect=1.6,
            )
