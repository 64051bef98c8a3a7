"""The FlowRoute map viewer: a viser server that draws what the HTTP API knows.

Three parts, one job each: ``frontend.state`` (the data, read through ``FlowRouteClient``),
``frontend.scene`` (the viser nodes, built by ``frontend.meshes``) and ``frontend.gui`` (the
panel). ``Viewer`` wires them: GUI callbacks and a background poller change the state and redraw.

The scene and GUI are shared by all browser tabs (one viewer, one picture); only the camera is
per tab. Sync GUI callbacks run on viser's thread pool and the poller on its own thread, so
state changes happen under one lock; API reads that may be slow (the poller's lists) happen
outside it and are applied only if still current.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from frontend import mapframe, meshes, tables
from frontend.client import ApiError, FlowRouteClient
from frontend.departures import DeparturesPanel
from frontend.gui import Gui
from frontend.scene import Scene, move_camera
from frontend.state import ViewerState, field_label


class Viewer:
    """Holds the viser server, the state, the scene and the panel, and keeps them in step."""

    def __init__(self, api: FlowRouteClient, server: viser.ViserServer, *, poll_s: float = 2.0) -> None:
        self.server = server
        self.poll_s = poll_s
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._arrow_timer: threading.Timer | None = None
        self.state = ViewerState(api)
        self.gui = Gui(server)
        self.scene = Scene(server, self.gui.layer_on)
        self._wire()
        self.departures = DeparturesPanel(self, self._guarded, self._on_time_choice)
        self.reload_fields()
        self._poller = threading.Thread(target=self._poll, name="viewer-poll", daemon=True)
        self._poller.start()

    def _wire(self) -> None:
        g = self.gui
        g.field_dd.on_update(lambda _: self._guarded(self._on_field_choice))
        g.job_dd.on_update(lambda _: self._guarded(self._on_job_choice))
        g.view_dd.on_update(self._on_view_choice)
        for name, cb in g.layer_cb.items():
            cb.on_update(lambda _, n=name: self.scene.set_layer_visible(n, g.layer_on(n)))  # type: ignore[misc]
        g.density.on_update(lambda _: self._guarded(self._respace_arrows))
        g.clear_btn.on_click(lambda _: self._guarded(self._clear_starts))
        g.depart_btn.on_click(lambda _: self._guarded(self._depart_at_shown_time))
        self.server.scene.on_click()(self._on_map_click)
        self.server.on_client_connect(self._on_connect)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        client.camera.on_update(self._on_camera)

    def _guarded(self, action: Callable[[], None]) -> None:
        """Run a GUI action under the lock; an API failure becomes a status line instead of a dead callback."""
        try:
            with self.lock:
                if not self.gui.quiet:
                    action()
        except ApiError as exc:
            self.gui.status(f"**{exc}**")

    # --- fields ------------------------------------------------------------------------

    def reload_fields(self) -> None:
        """Fetch the field list (a field created through the API appears); keep the shown field if it still exists."""
        try:
            fields = self.state.api.fields()
        except ApiError as exc:
            self.gui.status(f"**{exc}**")
            return
        with self.lock:
            replacement = self.state.set_fields(fields)
            if not fields:
                self.gui.status("The API has no fields yet: create one with `POST /v1/fields`.")
                return
            shown = field_label(replacement) if replacement is not None else self.gui.field_dd.value
            self.gui.set_options(self.gui.field_dd, self.state.field_labels, shown)
            if replacement is not None:
                self._guarded(self._on_field_choice)

    def _on_field_choice(self) -> None:
        field = self.state.field_by_label(self.gui.field_dd.value)
        if field is None:
            return
        self.state.select_field(field)
        self.departures.clear()
        self._show_time_axis()
        with self.server.atomic():  # the browser never shows the half-cleared scene
            self.scene.draw_field(self.state, int(self.gui.density.value))
        self.gui.colorbar.content = tables.colorbar_html(float(field["v_fm"]))
        self.scene.reset_cameras(self.state.frame)
        nx, ny = mapframe.grid_request_shape(field["bounds"])
        self.gui.status(f"Field **{field['name'] or field['source']}**, V_fm = {field['v_fm']:.3g} m/s, grid {nx} x {ny}.")
        self._show_routes()
        fetched = self.state.fetch_jobs()
        if fetched is not None:
            self._apply_jobs(*fetched, force=True)

    # --- jobs --------------------------------------------------------------------------

    def reload_jobs(self) -> None:
        """Refresh the job list of the shown field; redraw routes only when the selected jobs changed.

        The poller calls this every ``poll_s``: an unchanged picture must cost no scene update
        (each one makes every browser render frames again).
        """
        fetched = self.state.fetch_jobs()  # outside the lock: a slow answer must not stall the GUI
        if fetched is not None:
            with self.lock:
                self._apply_jobs(*fetched)

    def _apply_jobs(self, field_id: str, jobs: list[dict[str, object]], force: bool = False) -> None:
        update = self.state.apply_jobs(field_id, jobs, force)
        if update is None:
            return  # fetched for a field no longer shown
        self.gui.show_text(self.gui.progress_md, self.state.progress_markdown())
        self.gui.set_options(self.gui.job_dd, list(self.state.selections), self.state.selected)
        if update.selection:
            self._on_job_choice()

    def _on_job_choice(self) -> None:
        if self.gui.job_dd.value in self.state.selections:
            self.state.select(self.gui.job_dd.value)
        message = self.state.query_routes()
        with self.server.atomic():  # the browser never shows the old routes cleared before the new ones
            self.scene.draw_obstacles(self.state)
            self._show_routes()
        if message:
            self.gui.status(message)
        self.gui.show_chart(self.state.chart())

    # --- routes ------------------------------------------------------------------------

    def _show_routes(self) -> None:
        if self.state.extend_axis():  # the slider reaches the latest arrival
            self._show_time_axis()
        self.scene.draw_routes(self.state)
        self.gui.show_routes(self.state.route_rows(), self.state.legend(), self.state.geographic)

    # --- time --------------------------------------------------------------------------

    def _show_time_axis(self) -> None:
        self.gui.set_time_axis(self.state.axis, self.state.time, lambda: self._guarded(self._on_time_choice))
        self.gui.show_text(self.gui.time_md, self.state.time_markdown())

    def _on_time_choice(self) -> None:
        """Redraw the flow and the vessels at the slider's time. Callbacks queue up while the slider is dragged:
        each reads the slider's value now, so the first one draws the latest time and the rest find nothing to do."""
        axis = self.state.axis
        if axis is None or not self.state.set_time(axis.from_slider(float(self.gui.time_slider.value))):
            return
        with self.server.atomic():
            self.scene.draw_speed(self.state)
            self.scene.draw_arrows(self.state)
            self.scene.draw_vessels(self.state)
        self.gui.show_text(self.gui.time_md, self.state.time_markdown())

    def _depart_at_shown_time(self) -> None:
        message = self.state.depart_at_shown_time()
        with self.server.atomic():
            self._show_routes()
        self.gui.show_text(self.gui.time_md, self.state.time_markdown())
        self.gui.status(message)

    def _clear_starts(self) -> None:
        self.state.clear_starts()
        self._show_routes()

    def add_start(self, x: float, y: float) -> None:
        """A new start (m): checked by the API, then every selected job is routed from it."""
        with self.lock:
            message = self.state.add_start(x, y)
            with self.server.atomic():
                self._show_routes()
            self.gui.status(message)

    def _on_map_click(self, event: viser.SceneClickEvent) -> None:
        """The click's ray meets the map plane z = 0: on the departure chart it picks a departure, on the
        workspace it adds a start; elsewhere it is ignored."""
        origin, direction = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        if abs(direction[2]) < 1e-9 or (t := -origin[2] / direction[2]) <= 0:
            return
        scene_xy = (origin + t * direction)[:2]
        ((x, y),) = self.state.frame.to_map([scene_xy])
        try:
            if not self.departures.pick(scene_xy) and self.state.inside(float(x), float(y)):
                self.add_start(float(x), float(y))
        except ApiError as exc:
            self.gui.status(f"**{exc}**")

    # --- view and arrows ---------------------------------------------------------------

    def _on_view_choice(self, event: viser.GuiEvent) -> None:
        with self.lock:
            self.scene.is_3d = self.gui.is_3d
            if self.state.grid is not None:
                with self.server.atomic():
                    self.scene.draw_land(self.state)
                    self.scene.draw_routes(self.state)
            if event.client is not None:
                move_camera(event.client, self.scene.pose(self.state.frame))

    def _respace_arrows(self) -> None:
        if not self.gui.follow_zoom.value or not self.scene.arrow_spacing:
            frame = self.state.frame
            self.scene.arrow_spacing = meshes.arrow_spacing(max(frame.width, frame.height), int(self.gui.density.value))
        self.scene.draw_arrows(self.state)

    def _on_camera(self, camera: viser.CameraHandle) -> None:
        """Arrows follow the zoom: re-space them once the camera has been still for 0.3 s."""
        if not self.gui.follow_zoom.value or self.state.grid is None:
            return
        frame = self.state.frame
        eye = np.asarray(camera.position) - np.asarray(camera.look_at)
        span_m = mapframe.visible_span(float(np.linalg.norm(eye)), float(camera.fov), float(camera.aspect)) * frame.scale
        spacing = meshes.arrow_spacing(min(span_m, max(frame.width, frame.height)), int(self.gui.density.value))
        current = self.scene.arrow_spacing
        if current and abs(math.log(spacing / current)) < math.log(1.3):
            return
        if self._arrow_timer is not None:
            self._arrow_timer.cancel()

        def apply() -> None:
            with self.lock:
                self.scene.arrow_spacing = spacing
                self.scene.draw_arrows(self.state)

        self._arrow_timer = threading.Timer(0.3, apply)
        self._arrow_timer.daemon = True
        self._arrow_timer.start()

    # --- background --------------------------------------------------------------------

    def _poll(self) -> None:
        """Live lists: re-read the fields and the shown field's jobs every ``poll_s``."""
        while not self._stop.wait(self.poll_s):
            try:
                self.reload_fields()
                self.reload_jobs()
            except ApiError as exc:
                self.gui.status(f"**{exc}**")

    def stop(self) -> None:
        self._stop.set()
        if self._arrow_timer is not None:
            self._arrow_timer.cancel()
        self._poller.join(timeout=5)


@dataclass
class ViewerHandle:
    """What ``start_viewer`` returns: the viewer's URL and a way to stop it (server and poller)."""

    viewer: Viewer
    server: viser.ViserServer
    api: FlowRouteClient

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}/"

    def stop(self) -> None:
        self.viewer.stop()
        self.server.stop()
        self.api.close()


def start_viewer(api_url: str, host: str = "127.0.0.1", port: int = 8080, *, poll_s: float = 2.0, api_key: str | None = None) -> ViewerHandle:
    """Start the viewer (viser's own thread) against the API at ``api_url``; returns at once.

    ``flowroute serve`` calls this beside uvicorn; the API need not be up yet (the viewer keeps
    retrying and says so in its status line). The port may be bumped by viser if it is taken:
    read ``handle.port``.
    """
    api = FlowRouteClient(api_url, api_key=api_key)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        viewer = Viewer(api, server, poll_s=poll_s)
    except BaseException:
        server.stop()
        api.close()
        raise
    return ViewerHandle(viewer, server, api)
