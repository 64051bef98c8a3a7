"""The FlowRoute map viewer: a viser server that draws what the HTTP API knows.

Everything it shows comes from ``FlowRouteClient`` (fields, grids, jobs, curves, routes); the
geometry is built by the pure functions of ``frontend.geometry``. One scene node per layer,
under stable names, so a layer toggle is one ``visible`` assignment:

    /field/speed      flow speed colour map (unlit image)     /field/arrows   flow arrows (one segment batch)
    /field/land       land cells of gridded fields            /obstacles      the jobs' obstacle polygons
    /markers/...      goals and route starts                  /labels/...     axis ticks (m or lon/lat)
    /paths/{job_id}   the routes of one job                   /planner/routes the planner's reference routes

The scene and GUI are shared by all browser tabs (one viewer, one picture); only the camera is
per tab. Sync GUI callbacks run on viser's thread pool and the progress poller on its own
thread, so state changes happen under one lock.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from frontend import geometry as geo
from frontend.client import JSON, ApiError, FlowRouteClient

VIEW_2D = "2-D map (north up)"
VIEW_3D = "3-D (route height = effort)"
EXTRUDE = 0.04 * geo.SCENE_SPAN
"""Height of obstacles and land in the 3-D view, scene units."""
EFFORT_HEIGHT = 0.3 * geo.SCENE_SPAN
"""Scene height of the costliest route drawn, in the 3-D view."""

LAYERS: dict[str, tuple[str, ...]] = {
    "Flow speed": ("/field/speed",),
    "Flow arrows": ("/field/arrows",),
    "Land and obstacles": ("/field/land", "/obstacles"),
    "Goal and starts": ("/markers",),
    "Routes": ("/paths",),
    "Planner route": ("/planner",),
    "Axis labels": ("/labels",),
}


def default_starts(bounds: dict[str, float]) -> list[tuple[float, float]]:
    """The paper's Exp 1 starts as fractions of the workspace, so a new field shows routes at once."""
    frame = geo.MapFrame.from_bounds(bounds)
    fractions = ((10 / 120, 20 / 100), (12 / 120, 80 / 100), (20 / 120, 85 / 100), (80 / 120, 10 / 100))
    return [(frame.x_min + fx * frame.width, frame.y_min + fy * frame.height) for fx, fy in fractions]


@dataclass
class Selection:
    """The jobs whose routes are drawn: one job, or every succeeded job of a batch."""

    label: str
    jobs: list[JSON]
    batch_id: str | None = None


def _job_kind(job: JSON) -> str:
    return f"{job['algorithm']}/{job['reward']}"


def job_label(job: JSON) -> str:
    return f"{_job_kind(job)} seed {job['seed']} · {str(job['id'])[:8]}"


SHORT_NAMES = {"qlearning": "Q", "sarsa": "SARSA", "dqn": "DQN", "dueling_dqn": "Duel"}


def _route_label(job: JSON) -> str:
    """Short enough for a table column: ``Q·energy s0``."""
    return f"{SHORT_NAMES.get(job['algorithm'], job['algorithm'])}·{job['reward']} s{job['seed']}"


class Viewer:
    """Holds the viser server, the API client and what is currently drawn."""

    def __init__(self, api: FlowRouteClient, server: viser.ViserServer, *, poll_s: float = 2.0) -> None:
        self.api = api
        self.server = server
        self.poll_s = poll_s
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._handles: dict[str, Any] = {}
        self.fields: list[JSON] = []
        self.field: JSON | None = None
        self.grid: geo.FieldGrid | None = None
        self.frame = geo.MapFrame(0.0, 0.0, geo.SCENE_SPAN, geo.SCENE_SPAN)
        self.jobs: list[JSON] = []
        self.selections: dict[str, Selection] = {}
        self.starts: list[tuple[float, float]] = []
        self.routes: dict[str, list[JSON]] = {}
        self.planner_routes: list[JSON] = []
        self._planner_cache: dict[str, JSON] = {}
        self._arrow_spacing = 0.0
        self._arrow_timer: threading.Timer | None = None
        self._quiet = False
        self._build_gui()
        server.scene.on_click()(self._on_map_click)
        server.on_client_connect(self._on_connect)
        self.reload_fields()
        self._poller = threading.Thread(target=self._poll, name="viewer-poll", daemon=True)
        self._poller.start()

    # --- GUI ---------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.main_panel.dock_right()  # docked, the panel never covers the map
        with gui.add_folder("Data"):
            self.field_dd = gui.add_dropdown("Field", ("(no fields)",))
            self.job_dd = gui.add_dropdown("Jobs", ("(no trained jobs)",), hint="A job, or all succeeded jobs of a batch")
            self.view_dd = gui.add_dropdown("View", (VIEW_2D, VIEW_3D))
            self.status_md = gui.add_markdown("Connecting to the API ...")
        with gui.add_folder("Layers"):
            self.layer_cb = {name: gui.add_checkbox(name, True) for name in LAYERS}
            self.density = gui.add_slider("Arrows across view", min=8, max=80, step=1, initial_value=36)
            self.follow_zoom = gui.add_checkbox("Arrows follow zoom", True)
            self.colorbar = gui.add_html("")
        with gui.add_folder("Routes"):
            gui.add_markdown("Click on the map to add a start; every selected job and the planner route from it.")
            self.clear_btn = gui.add_button("Clear starts")
            self.legend = gui.add_html("")
            self.table_md = gui.add_markdown(geo.route_table_markdown([]))
        self.training_folder = gui.add_folder("Training")
        with self.training_folder:
            self.progress_md = gui.add_markdown("")
        self._curve: Any = None

        self.field_dd.on_update(lambda _: self._guarded(self._on_field_choice))
        self.job_dd.on_update(lambda _: self._guarded(self._on_job_choice))
        self.view_dd.on_update(self._on_view_choice)
        for name, cb in self.layer_cb.items():
            cb.on_update(lambda _, n=name: self._set_layer_visible(n))  # type: ignore[misc]
        self.density.on_update(lambda _: self._guarded(self._draw_arrows))
        self.clear_btn.on_click(lambda _: self._guarded(self._clear_starts))

    def _guarded(self, action: Callable[[], None]) -> None:
        """Run a GUI action; an API failure becomes a status line instead of a dead callback."""
        try:
            with self._lock:
                if not self._quiet:
                    action()
        except ApiError as exc:
            self._status(f"**{exc}**")

    def _status(self, text: str) -> None:
        self.status_md.content = text

    # --- scene bookkeeping -------------------------------------------------------------

    def _layer_visible(self, name: str) -> bool:
        for layer, prefixes in LAYERS.items():
            if any(name.startswith(p) for p in prefixes):
                return bool(self.layer_cb[layer].value)
        return True

    def _put(self, name: str, add: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        """Add (or replace) the node ``name`` with the visibility of its layer."""
        self._handles[name] = add(name, *args, visible=self._layer_visible(name), **kwargs)

    def _drop(self, prefix: str) -> None:
        for name in [n for n in self._handles if n.startswith(prefix)]:
            self._handles.pop(name).remove()

    def _set_layer_visible(self, layer: str) -> None:
        with self._lock, self.server.atomic():
            for name, handle in self._handles.items():
                if any(name.startswith(p) for p in LAYERS[layer]):
                    handle.visible = bool(self.layer_cb[layer].value)

    @property
    def is_3d(self) -> bool:
        return self.view_dd.value == VIEW_3D

    # --- fields ------------------------------------------------------------------------

    def reload_fields(self) -> None:
        """Fetch the field list; keep the current field if it still exists, else show the first."""
        try:
            fields = self.api.fields()
        except ApiError as exc:
            self._status(f"**{exc}**")
            return
        with self._lock:
            self.fields = fields
            if not fields:
                self._status("The API has no fields yet: create one with `POST /v1/fields`.")
                return
            labels = [f"{f['name'] or f['source']} · {str(f['id'])[:8]}" for f in fields]
            current = self.field_dd.value if self.field_dd.value in labels else labels[0]
            self._options(self.field_dd, labels, current)
            if self.field is None or self.field["id"] not in {f["id"] for f in fields}:
                self._guarded(self._on_field_choice)

    def _options(self, dropdown: Any, options: Sequence[str], value: str) -> None:
        """Replace a dropdown's options without firing its callback (the caller acts itself)."""
        with self._lock:
            self._quiet = True
            try:
                dropdown.options = tuple(options)
                dropdown.value = value
            finally:
                self._quiet = False

    def _on_field_choice(self) -> None:
        labels = list(self.field_dd.options)
        if self.field_dd.value not in labels or not self.fields:
            return
        field = self.fields[labels.index(self.field_dd.value)]
        nx, ny = geo.grid_request_shape(field["bounds"])
        grid = self.api.grid(field["id"], nx, ny)
        self.field, self.grid = field, grid
        self.frame = geo.MapFrame.from_bounds(field["bounds"])
        self.starts = default_starts(field["bounds"])
        self.routes, self.planner_routes = {}, []
        self.jobs, self.selections = [], {}
        self._arrow_spacing = geo.arrow_spacing(max(self.frame.width, self.frame.height), int(self.density.value))
        with self.server.atomic():  # the browser never shows the half-cleared scene
            self._drop("/")
            self._draw_field()
            self._draw_arrows()
            self._draw_labels()
        self._reset_cameras()
        self._status(f"Field **{field['name'] or field['source']}**, V_fm = {field['v_fm']:.3g} m/s, grid {nx} x {ny}.")
        self.reload_jobs(force=True)

    def _draw_field(self) -> None:
        assert self.grid is not None
        w, h = self.frame.scene_size
        image = geo.speed_image(self.grid)
        self._put(
            "/field/speed",
            self.server.scene.add_image,
            image,
            render_width=w,
            render_height=h,
            format="png",
            position=(w / 2, h / 2, -0.05),
        )
        self.colorbar.content = geo.colorbar_html(self.grid.v_fm)
        self._draw_land()

    def _draw_land(self) -> None:
        assert self.grid is not None
        height = EXTRUDE if self.is_3d else 0.0
        verts, faces = geo.land_mesh(self.grid, self.frame, height)
        self._drop("/field/land")
        if len(faces):
            self._put("/field/land", self.server.scene.add_mesh_simple, verts, faces, color=geo.LAND_RGB, flat_shading=True, side="double")
        self._draw_obstacles()

    def _draw_obstacles(self) -> None:
        polygons: list[Any] = []
        seen: set[str] = set()
        for job in self._selected_jobs():
            for poly in job.get("obstacles") or []:
                if (key := repr(poly)) not in seen:
                    seen.add(key)
                    polygons.append(poly)
        self._drop("/obstacles")
        verts, faces = geo.obstacles_mesh(polygons, self.frame, EXTRUDE if self.is_3d else 0.0)
        if len(faces):
            self._put(
                "/obstacles/mesh", self.server.scene.add_mesh_simple, verts, faces, color=geo.OBSTACLE_RGB, flat_shading=True, side="double"
            )

    def _draw_arrows(self) -> None:
        if self.grid is None:
            return
        if not self.follow_zoom.value:
            self._arrow_spacing = geo.arrow_spacing(max(self.frame.width, self.frame.height), int(self.density.value))
        segments, colors = geo.arrow_segments(self.grid, self.frame, self._arrow_spacing)
        self._put("/field/arrows", self.server.scene.add_line_segments, segments, colors, thickness=1.5, thickness_units="screen")

    def _draw_labels(self) -> None:
        assert self.field is not None
        self._drop("/labels")
        for k, ((x, y), text) in enumerate(geo.axis_labels(self.field["bounds"], self.field.get("geo"))):
            sx, sy = self.frame.to_scene([(x, y)])[0]
            anchor = "top-center" if y == self.frame.y_min and x != self.frame.x_min else "center-right"
            self._put(f"/labels/{k}", self.server.scene.add_label, text, position=(sx, sy, 0.2), anchor=anchor, font_screen_scale=0.8)

    # --- cameras -----------------------------------------------------------------------

    def _pose(self) -> geo.Pose:
        return geo.perspective_pose(self.frame) if self.is_3d else geo.top_down_pose(self.frame)

    def _reset_cameras(self) -> None:
        """The default view follows the field; connected tabs are moved because the field changed."""
        position, look_at, fov = geo.top_down_pose(self.frame)
        cam = self.server.initial_camera
        cam.fov, cam.near, cam.far = fov, 0.05, 50 * geo.SCENE_SPAN
        cam.position, cam.look_at, cam.up = position, look_at, (0.0, 0.0, 1.0)
        for client in self.server.get_clients().values():
            self._move_camera(client, self._pose())

    @staticmethod
    def _move_camera(client: viser.ClientHandle, pose: geo.Pose) -> None:
        position, look_at, fov = pose
        with client.atomic():
            client.camera.fov = fov
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = position
            client.camera.look_at = look_at  # after position: setting position shifts look_at

    def _on_connect(self, client: viser.ClientHandle) -> None:
        client.camera.on_update(self._on_camera)

    def _on_camera(self, camera: viser.CameraHandle) -> None:
        """Arrows follow the zoom: re-space them once the camera has been still for 0.3 s."""
        if not self.follow_zoom.value or self.grid is None:
            return
        eye = np.asarray(camera.position) - np.asarray(camera.look_at)
        span_m = geo.visible_span(float(np.linalg.norm(eye)), float(camera.fov), float(camera.aspect)) * self.frame.scale
        spacing = geo.arrow_spacing(min(span_m, max(self.frame.width, self.frame.height)), int(self.density.value))
        if self._arrow_spacing and abs(math.log(spacing / self._arrow_spacing)) < math.log(1.3):
            return
        if self._arrow_timer is not None:
            self._arrow_timer.cancel()

        def apply() -> None:
            with self._lock:
                self._arrow_spacing = spacing
                self._draw_arrows()

        self._arrow_timer = threading.Timer(0.3, apply)
        self._arrow_timer.daemon = True
        self._arrow_timer.start()

    def _on_view_choice(self, event: viser.GuiEvent) -> None:
        with self._lock:
            if self.grid is not None:
                with self.server.atomic():
                    self._draw_land()
                    self._draw_routes()
            if event.client is not None:
                self._move_camera(event.client, self._pose())

    # --- jobs --------------------------------------------------------------------------

    def reload_jobs(self, force: bool = False) -> None:
        """Refresh the job list of the current field; redraw routes only when the selected jobs changed.

        The poller calls this every ``poll_s``: an unchanged picture must cost no scene update
        (each one makes every browser render frames again).
        """
        if self.field is None:
            return
        jobs = self.api.jobs(field_id=self.field["id"])
        with self._lock:
            before = {j["id"]: j["status"] for j in self.jobs}
            self.jobs = jobs
            self._show_progress()
            if not force and before == {j["id"]: j["status"] for j in jobs}:
                return
            selected_before = [j["id"] for j in self._selected_jobs()]
            self.selections = self._build_selections(jobs)
            labels = list(self.selections) or ["(no trained jobs)"]
            current = self.job_dd.value if self.job_dd.value in self.selections else labels[0]
            if labels != list(self.job_dd.options) or current != self.job_dd.value:
                self._options(self.job_dd, labels, current)
            if force or [j["id"] for j in self._selected_jobs()] != selected_before:
                self._on_job_choice()

    @staticmethod
    def _build_selections(jobs: Sequence[JSON]) -> dict[str, Selection]:
        """Batches first (all their trained seeds together), then single jobs, newest first."""
        done = [j for j in jobs if j["status"] == "succeeded"]
        done.sort(key=lambda j: str(j.get("created_at", "")), reverse=True)
        out: dict[str, Selection] = {}
        batches: dict[str, list[JSON]] = {}
        for job in done:
            if job.get("batch_id"):
                batches.setdefault(str(job["batch_id"]), []).append(job)
        for batch_id, members in batches.items():
            label = f"batch {batch_id[:8]} · {len(members)} jobs"
            out[label] = Selection(label, members, batch_id)
        for job in done:
            label = job_label(job)
            out[label] = Selection(label, [job])
        return out

    def _selected_jobs(self) -> list[JSON]:
        selection = self.selections.get(self.job_dd.value)
        return selection.jobs if selection else []

    def _on_job_choice(self) -> None:
        self.routes = {}
        with self.server.atomic():  # the browser never shows the old routes cleared before the new ones
            self._drop("/paths")
            if self.grid is None:
                return
            self._draw_obstacles()
            self._query_routes()
            self._draw_routes()
        self._show_curves()

    def _show_progress(self) -> None:
        active = [j for j in self.jobs if j["status"] in ("queued", "running")]
        lines = []
        for job in active:
            p = job.get("progress") or {}
            done, total = int(p.get("episodes_done") or 0), int(p.get("episodes_total") or job.get("episodes") or 0)
            ret = p.get("smoothed_return")
            ret_text = f", return {ret:.4g}" if isinstance(ret, int | float) else ""
            lines.append(f"- {job_label(job)}: **{job['status']}** {done}/{total} episodes{ret_text}")
        failed = sum(j["status"] == "failed" for j in self.jobs)
        summary = f"{len(self.jobs)} jobs on this field, {len(active)} active, {failed} failed."
        content = "\n".join([summary, *lines])
        if self.progress_md.content != content:
            self.progress_md.content = content

    def _show_curves(self) -> None:
        """Learning curves of the selection: one line per job, or per algorithm/reward a seed mean with a +-1 std band."""
        jobs = self._selected_jobs()
        if self._curve is not None:
            self._curve.remove()
            self._curve = None
        if not jobs:
            return
        curves = {job["id"]: self.api.curve(job["id"]) for job in jobs}
        top = max((max(c["episodes"], default=0) for c in curves.values()), default=0)
        x = np.linspace(0, top, 300) if top else np.zeros(1)
        data: list[np.ndarray] = [x]
        series: list[viser.uplot.Series] = [viser.uplot.Series(label="episode")]
        bands: list[viser.uplot.Band] = []
        selection = self.selections.get(self.job_dd.value)
        if selection is not None and selection.batch_id is not None:
            groups: dict[str, list[JSON]] = {}
            for job in jobs:
                groups.setdefault(_job_kind(job), []).append(job)
            for kind, members in groups.items():
                rgb = geo.route_color(members[0]["algorithm"], members[0]["reward"])
                mean, lo, hi = geo.seed_band(
                    [geo.resample_curve(curves[j["id"]]["episodes"], curves[j["id"]]["smoothed"], x) for j in members]
                )
                k = len(data)
                data += [mean, lo, hi]
                series += [
                    viser.uplot.Series(label=f"{kind} (mean of {len(members)})", stroke=f"rgb{rgb}", width=2),
                    viser.uplot.Series(label="-1 std", stroke=f"rgba{(*rgb, 0.3)}", width=1),
                    viser.uplot.Series(label="+1 std", stroke=f"rgba{(*rgb, 0.3)}", width=1),
                ]
                bands.append(viser.uplot.Band(series=(k + 2, k + 1), fill=f"rgba{(*rgb, 0.15)}"))
        else:
            for job in jobs:
                rgb = geo.route_color(job["algorithm"], job["reward"])
                data.append(geo.resample_curve(curves[job["id"]]["episodes"], curves[job["id"]]["smoothed"], x))
                series.append(viser.uplot.Series(label=_route_label(job), stroke=f"rgb{rgb}", width=2))
        with self.training_folder:
            self._curve = self.server.gui.add_uplot(
                tuple(data),
                tuple(series),
                title="Smoothed return per episode",
                bands=tuple(bands) or None,
                scales={"x": viser.uplot.Scale(time=False, auto=True), "y": viser.uplot.Scale(auto=True)},
                aspect=1.6,
            )

    # --- routes ------------------------------------------------------------------------

    def _query_routes(self) -> None:
        """Ask the API for every selected job's routes and the planner's from the current starts.

        A start the API refuses (422: inside an obstacle or land, outside the workspace) is
        dropped with its message in the status line, so one bad click never hides the others.
        """
        jobs = self._selected_jobs()
        if not jobs or not self.starts:
            return
        try:
            for job in jobs:
                self.routes[job["id"]] = self.api.paths(job["id"], self.starts)
        except ApiError as exc:
            if exc.status != 422:
                raise
            self.starts = [s for s in self.starts if self._refusal(jobs[0], s) is None]
            self._status(f"Dropped a start the API refused: {exc.message}")
            for job in jobs:
                self.routes[job["id"]] = self.api.paths(job["id"], self.starts) if self.starts else []
        self.planner_routes = self._plan(jobs) if self.starts else []

    def _refusal(self, job: JSON, start: tuple[float, float]) -> str | None:
        """The API's 422 message for a start (inside an obstacle, outside the workspace), or None if it is fine."""
        try:
            self.api.paths(job["id"], [start])
        except ApiError as exc:
            if exc.status != 422:
                raise
            return exc.message
        return None

    def _plan(self, jobs: Sequence[JSON]) -> list[JSON]:
        """Planner routes for each selected job's goal, obstacles and vessel, cached per start (the planner is the slow query)."""
        assert self.field is not None
        field_id = self.field["id"]

        def problem(job: JSON) -> str:
            return repr((field_id, job["goal"], job.get("obstacles"), job.get("vessel")))

        missing: dict[str, tuple[JSON, list[tuple[float, float]]]] = {}
        for job in jobs:
            for start in self.starts:
                if repr((problem(job), start)) not in self._planner_cache:
                    missing.setdefault(problem(job), (job, []))[1].append(start)
        for job, starts in missing.values():
            paths = self.api.plan(field_id, job["goal"], job.get("obstacles") or [], starts, job.get("vessel"))
            for start, path in zip(starts, paths, strict=True):
                self._planner_cache[repr((problem(job), start))] = path
        keys = dict.fromkeys(repr((problem(job), start)) for job in jobs for start in self.starts)
        return [self._planner_cache[key] for key in keys]

    def _heights(self, path: JSON, top_effort: float, speed: float) -> np.ndarray | None:
        """3-D only: height along the route = effort spent so far, the API's total at the end."""
        if not self.is_3d or self.grid is None or top_effort <= 0:
            return None
        profile = geo.cumulative_effort(path["points"], self.grid.flow, speed)
        end = profile[-1] if len(profile) and profile[-1] > 0 else 1.0
        return np.asarray(profile / end * float(path["effort"]) / top_effort * EFFORT_HEIGHT)

    def _draw_routes(self) -> None:
        jobs = {j["id"]: j for j in self._selected_jobs()}
        drawn = [(jobs[jid], p) for jid, paths in self.routes.items() if jid in jobs for p in paths]
        top = max([float(p["effort"]) for _, p in drawn] + [float(p["effort"]) for p in self.planner_routes] + [0.0])
        self._drop("/paths")
        self._drop("/planner")
        self._drop("/markers")
        for job_id, paths in self.routes.items():
            job = jobs.get(job_id)
            if job is None or not paths:
                continue
            speed = float((job.get("vessel") or {}).get("speed", 1.0))
            segs = [
                geo.route_segments(self.frame.to_scene(p["points"]), self._heights(p, top, speed), z=0.12)
                for p in paths
                if len(p["points"]) > 1
            ]
            if segs:
                rgb = geo.route_color(job["algorithm"], job["reward"])
                self._put(
                    f"/paths/{job_id}",
                    self.server.scene.add_line_segments,
                    np.concatenate(segs),
                    rgb,
                    thickness=3.0,
                    thickness_units="screen",
                )
        ref = [
            geo.route_segments(self.frame.to_scene(p["points"]), self._heights(p, top, 1.0), z=0.1)
            for p in self.planner_routes
            if len(p["points"]) > 1
        ]
        if ref:
            self._put(
                "/planner/routes",
                self.server.scene.add_line_segments,
                np.concatenate(ref),
                geo.PLANNER_RGB,
                thickness=5.0,
                thickness_units="screen",
            )
        self._draw_markers(list(jobs.values()))
        self._show_table(jobs)

    def _draw_markers(self, jobs: Sequence[JSON]) -> None:
        goals = {tuple(j["goal"]): j for j in jobs}
        for k, (goal, job) in enumerate(goals.items()):
            radius_m = float((job.get("vessel") or {}).get("step_length") or 0.03 * min(self.frame.width, self.frame.height))
            ((gx, gy),) = self.frame.to_scene([goal])
            self._put(
                f"/markers/goal/{k}",
                self.server.scene.add_icosphere,
                radius=radius_m / self.frame.scale,
                color=(255, 200, 0),
                position=(gx, gy, 0.3),
            )
        if self.starts:
            pts = np.column_stack([self.frame.to_scene(self.starts), np.full(len(self.starts), 0.3)]).astype(np.float32)
            self._put(
                "/markers/starts",
                self.server.scene.add_point_cloud,
                pts,
                np.array([250, 250, 250], np.uint8),
                point_size=0.008 * geo.SCENE_SPAN,
                point_shape="circle",
                precision="float32",
            )

    def _show_table(self, jobs: dict[str, JSON]) -> None:
        rows: list[geo.RouteRow] = []
        for job_id, paths in self.routes.items():
            if job_id in jobs:
                rows += [self._row(_route_label(jobs[job_id]), p) for p in paths]
        rows += [self._row("planner", p) for p in self.planner_routes]
        geo_field = self.field is not None and self.field.get("geo") is not None
        self.table_md.content = geo.route_table_markdown(rows, "start (lon, lat)" if geo_field else "start (m)")
        kinds = {(j["algorithm"], j["reward"]): _job_kind(j) for j in jobs.values()}
        entries = [(label, geo.route_color(a, r)) for (a, r), label in kinds.items()]
        self.legend.content = geo.legend_html([*entries, ("planner (reference)", geo.PLANNER_RGB)]) if entries else ""

    @staticmethod
    def _row(label: str, path: JSON) -> geo.RouteRow:
        start = path.get("lonlat", [path["start"]])[0] if path.get("lonlat") else path["start"]
        ratio = path.get("effort_ratio")
        return geo.RouteRow(
            label=label,
            start=(float(start[0]), float(start[1])),
            effort=float(path["effort"]),
            time=float(path["time"]),
            distance=float(path["distance"]),
            steps=int(path["steps"]),
            reached=bool(path["reached"]),
            effort_ratio=None if ratio is None else float(ratio),
        )

    def _clear_starts(self) -> None:
        self.starts, self.routes, self.planner_routes = [], {}, []
        self._draw_routes()

    def add_start(self, x: float, y: float) -> None:
        """A new start (m): check it against the API, then route every selected job from it."""
        with self._lock:
            jobs = self._selected_jobs()
            if not jobs:
                self._status("Select a trained job first.")
                return
            if (refusal := self._refusal(jobs[0], (x, y))) is not None:
                self._status(f"Start ({x:.4g}, {y:.4g}) refused: {refusal}")
                return
            self.starts.append((x, y))
            with self.server.atomic():
                self._query_routes()
                self._draw_routes()
            self._status(f"Added a start at ({x:.4g}, {y:.4g}) m.")

    def _on_map_click(self, event: viser.SceneClickEvent) -> None:
        """The click's ray meets the map plane z = 0; outside the workspace it is ignored."""
        origin, direction = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        if abs(direction[2]) < 1e-9 or (t := -origin[2] / direction[2]) <= 0:
            return
        ((x, y),) = self.frame.to_map([(origin + t * direction)[:2]])
        f = self.frame
        if not (f.x_min <= x <= f.x_min + f.width and f.y_min <= y <= f.y_min + f.height):
            return
        try:
            self.add_start(float(x), float(y))
        except ApiError as exc:
            self._status(f"**{exc}**")

    # --- background --------------------------------------------------------------------

    def _poll(self) -> None:
        """Live progress: re-read the job list every ``poll_s``; a newly succeeded job becomes selectable."""
        while not self._stop.wait(self.poll_s):
            try:
                if self.field is None:
                    self.reload_fields()
                else:
                    self.reload_jobs()
            except ApiError as exc:
                self._status(f"**{exc}**")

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


def start_viewer(api_url: str, host: str = "127.0.0.1", port: int = 8080, *, poll_s: float = 2.0) -> ViewerHandle:
    """Start the viewer (viser's own thread) against the API at ``api_url``; returns at once.

    ``flowroute serve`` calls this beside uvicorn; the API need not be up yet (the viewer keeps
    retrying and says so in its status line). The port may be bumped by viser if it is taken:
    read ``handle.port``.
    """
    api = FlowRouteClient(api_url)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        viewer = Viewer(api, server, poll_s=poll_s)
    except BaseException:
        server.stop()
        api.close()
        raise
    return ViewerHandle(viewer, server, api)
