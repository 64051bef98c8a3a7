"""The viewer's 3-D scene: one viser node per layer, under stable names, drawn from ``ViewerState``.

    /field/speed      flow speed colour map (unlit image)     /field/arrows   flow arrows (one segment batch)
    /field/land       land cells of gridded fields            /obstacles      the jobs' obstacle polygons
    /markers/...      goals and route starts                  /labels/...     axis ticks (m or lon/lat)
    /paths/{job_id}   the routes of one job                   /planner/routes the planner's reference routes
    /vessels/...      each route's vessel at the shown time (fields with several times)
    /departures/...   the departure chart south of the map (click a bar) and the chosen departure's route

A layer toggle is one ``visible`` assignment per node of its prefixes. The arrays come from
the pure builders of ``frontend.meshes`` and ``frontend.colors``; nothing here talks to the API.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from frontend import colors, formats, mapframe, meshes
from frontend.state import ViewerState

EXTRUDE = 0.04 * mapframe.SCENE_SPAN
"""Height of obstacles and land in the 3-D view, scene units."""
ROUTE_LIFT = 0.12
"""Routes, markers: this far above the map (2-D) or above the extruded land and islands (3-D), scene units."""

LAYERS: dict[str, tuple[str, ...]] = {
    "Flow speed": ("/field/speed",),
    "Flow arrows": ("/field/arrows",),
    "Land and obstacles": ("/field/land", "/obstacles"),
    "Goal and starts": ("/markers",),
    "Routes": ("/paths",),
    "Planner route": ("/planner",),
    "Vessels": ("/vessels",),
    "Axis labels": ("/labels",),
    "Departure chart": ("/departures",),
}


class Scene:
    """The drawn nodes of one viser server; ``visible`` says which layers the GUI shows."""

    def __init__(self, server: viser.ViserServer, visible: Callable[[str], bool]) -> None:
        self.server = server
        self._visible = visible
        self.handles: dict[str, Any] = {}
        self.is_3d = False
        self.arrow_spacing = 0.0
        self.below = 0.0
        """Scene units south of the map that the 2-D view frames too: the departure chart's, while it is shown."""

    # --- bookkeeping -------------------------------------------------------------------

    def _layer_visible(self, name: str) -> bool:
        for layer, prefixes in LAYERS.items():
            if any(name.startswith(p) for p in prefixes):
                return self._visible(layer)
        return True

    def put(self, name: str, add: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        """Add (or replace) the node ``name`` with the visibility of its layer."""
        self.handles[name] = add(name, *args, visible=self._layer_visible(name), **kwargs)

    def drop(self, prefix: str) -> None:
        for name in [n for n in self.handles if n.startswith(prefix)]:
            self.handles.pop(name).remove()

    def set_layer_visible(self, layer: str, visible: bool) -> None:
        with self.server.atomic():
            for name, handle in self.handles.items():
                if any(name.startswith(p) for p in LAYERS[layer]):
                    handle.visible = visible

    def z(self, lift: float = ROUTE_LIFT) -> float:
        """Height of what lies on the map: routes stay on it, in 3-D just above the extruded land, so no wall hides them."""
        return (EXTRUDE if self.is_3d else 0.0) + lift

    # --- the field ---------------------------------------------------------------------

    def draw_field(self, state: ViewerState, arrows_across: int) -> None:
        """Everything of a newly shown field (the caller wraps it in ``server.atomic()``)."""
        assert state.grid is not None
        self.drop("/")
        self.draw_speed(state)
        self.draw_land(state)
        self.arrow_spacing = meshes.arrow_spacing(max(state.frame.width, state.frame.height), arrows_across)
        self.draw_arrows(state)
        self.draw_labels(state)

    def draw_speed(self, state: ViewerState) -> None:
        """The speed colour map of the grid at the shown time (replaced as a whole when the time moves)."""
        assert state.grid is not None
        w, h = state.frame.scene_size
        self.put(
            "/field/speed",
            self.server.scene.add_image,
            colors.speed_image(state.grid),
            render_width=w,
            render_height=h,
            format="png",
            position=(w / 2, h / 2, -0.05),
        )

    def draw_land(self, state: ViewerState) -> None:
        assert state.grid is not None
        height = EXTRUDE if self.is_3d else 0.0
        self.drop("/field/land")
        verts, faces = meshes.land_mesh(state.grid, state.frame, height)
        if len(faces):
            self.put("/field/land", self.server.scene.add_mesh_simple, verts, faces, color=colors.LAND_RGB, flat_shading=True, side="double")
        self.draw_obstacles(state)

    def draw_obstacles(self, state: ViewerState) -> None:
        self.drop("/obstacles")
        verts, faces = meshes.obstacles_mesh(state.obstacles(), state.frame, EXTRUDE if self.is_3d else 0.0)
        if len(faces):
            self.put("/obstacles/mesh", self.server.scene.add_mesh_simple, verts, faces, color=colors.OBSTACLE_RGB, flat_shading=True, side="double")

    def draw_arrows(self, state: ViewerState) -> None:
        if state.grid is None:
            return
        segments, rgb = meshes.arrow_segments(state.grid, state.frame, self.arrow_spacing)
        self.put("/field/arrows", self.server.scene.add_line_segments, segments, rgb, thickness=1.5, thickness_units="screen")

    def draw_labels(self, state: ViewerState) -> None:
        assert state.field is not None
        self.drop("/labels")
        frame = state.frame
        for k, ((x, y), text) in enumerate(formats.axis_labels(state.field["bounds"], state.grid)):
            sx, sy = frame.to_scene([(x, y)])[0]
            anchor = "top-center" if y == frame.y_min and x != frame.x_min else "center-right"
            self.put(f"/labels/{k}", self.server.scene.add_label, text, position=(sx, sy, 0.2), anchor=anchor, font_screen_scale=0.8)

    # --- routes ------------------------------------------------------------------------

    def draw_routes(self, state: ViewerState) -> None:
        """The selected jobs' routes (one node per job), the planner's, the goals and the starts."""
        self.drop("/paths")
        self.drop("/planner")
        self.drop("/markers")
        frame = state.frame
        for job, paths in state.drawn_routes():
            segs = [meshes.route_segments(frame.to_scene(p["points"]), z=self.z()) for p in paths if len(p["points"]) > 1]
            if segs:
                rgb = colors.route_color(job["algorithm"], job["reward"])
                self.put(f"/paths/{job['id']}", self.server.scene.add_line_segments, np.concatenate(segs), rgb, thickness=3.0, thickness_units="screen")
        ref = [meshes.route_segments(frame.to_scene(p["points"]), z=self.z(0.1)) for p in state.planner_routes if len(p["points"]) > 1]
        if ref:
            self.put("/planner/routes", self.server.scene.add_line_segments, np.concatenate(ref), colors.PLANNER_RGB, thickness=5.0, thickness_units="screen")
        for k, (goal, radius_m) in enumerate(state.goals()):
            ((gx, gy),) = frame.to_scene([goal])
            self.put(
                f"/markers/goal/{k}", self.server.scene.add_icosphere, radius=radius_m / frame.scale, color=(255, 200, 0), position=(gx, gy, self.z(0.3))
            )
        if state.starts:
            pts = np.column_stack([frame.to_scene(state.starts), np.full(len(state.starts), self.z(0.3))]).astype(np.float32)
            self.put(
                "/markers/starts",
                self.server.scene.add_point_cloud,
                pts,
                np.array([250, 250, 250], np.uint8),
                point_size=0.008 * mapframe.SCENE_SPAN,
                point_shape="circle",
                precision="float32",
            )
        self.draw_vessels(state)

    def draw_vessels(self, state: ViewerState) -> None:
        """A dark-rimmed disc in its route's colour where each vessel is at the shown time (readable on any map)."""
        vessels = state.vessels()
        if not vessels:
            self.drop("/vessels")
            return
        # An arrived vessel shows on its goal.
        above_goals = max((radius_m / state.frame.scale for _, radius_m in state.goals()), default=0.0)
        z = self.z(0.4) + above_goals
        pts = np.column_stack([state.frame.to_scene([xy for xy, _ in vessels]), np.full(len(vessels), z)]).astype(np.float32)
        size = 0.016 * mapframe.SCENE_SPAN
        self.put(
            "/vessels/rim",
            self.server.scene.add_point_cloud,
            pts,
            np.array(colors.VESSEL_RIM_RGB, np.uint8),
            point_size=size,
            point_shape="circle",
            precision="float32",
        )
        fill = np.array([rgb for _, rgb in vessels], np.uint8)
        pts[:, 2] += 0.05
        self.put(
            "/vessels/fill", self.server.scene.add_point_cloud, pts, fill, point_size=0.6 * size, point_shape="circle", precision="float32"
        )

    # --- cameras -----------------------------------------------------------------------

    def pose(self, frame: mapframe.MapFrame) -> mapframe.Pose:
        return mapframe.perspective_pose(frame) if self.is_3d else mapframe.top_down_pose(frame, below=self.below)

    def reset_cameras(self, frame: mapframe.MapFrame) -> None:
        """The default view follows the field (and the departure chart); connected tabs are moved because it changed."""
        position, look_at, fov = mapframe.top_down_pose(frame, below=self.below)
        cam = self.server.initial_camera
        cam.fov, cam.near, cam.far = fov, 0.05, 50 * mapframe.SCENE_SPAN
        cam.position, cam.look_at, cam.up = position, look_at, (0.0, 0.0, 1.0)
        for client in self.server.get_clients().values():
            move_camera(client, self.pose(frame))


def move_camera(client: viser.ClientHandle, pose: mapframe.Pose) -> None:
    position, look_at, fov = pose
    with client.atomic():
        client.camera.fov = fov
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = position
        client.camera.look_at = look_at  # after position: setting position shifts look_at

