"""Pure builders for everything the viewer draws: numpy in, numpy (or text) out.

No viser and no HTTP here, so every layer can be checked in a unit test without a browser.
Map coordinates are the API's local metric frame (m, x east, y north); *scene* coordinates are
those divided by a per-field scale (``MapFrame``), so a 120 x 100 m synthetic field and a
1,000 km CMEMS region look the same to the camera (its near/far planes and zoom limits).
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib import colormaps
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
ColorArray = NDArray[np.uint8]
Mesh = tuple[NDArray[np.float32], NDArray[np.uint32]]
Pose = tuple[tuple[float, float, float], tuple[float, float, float], float]

SCENE_SPAN = 120.0
"""Scene units spanned by a field's longer side."""

LAND_RGB = (150, 126, 92)
OBSTACLE_RGB = (120, 120, 130)
ARROW_RGB = (20, 20, 20)
PLANNER_RGB = (255, 255, 255)
VESSEL_RIM_RGB = (10, 10, 10)
EFFORT_UNIT = "m²/s"
"""Effort is the time integral of the squared through-water speed (SPEC 1 with kappa = 1, beta = 2)."""
COLORMAP = "viridis"


@dataclass(frozen=True)
class MapFrame:
    """Map (m) <-> scene units: ``scene = (map - (x_min, y_min)) / scale``."""

    x_min: float
    y_min: float
    width: float
    height: float

    @classmethod
    def from_bounds(cls, bounds: Mapping[str, float]) -> MapFrame:
        return cls(
            float(bounds["x_min"]),
            float(bounds["y_min"]),
            float(bounds["x_max"]) - float(bounds["x_min"]),
            float(bounds["y_max"]) - float(bounds["y_min"]),
        )

    @property
    def scale(self) -> float:
        """Meters per scene unit."""
        return max(self.width, self.height) / SCENE_SPAN

    @property
    def scene_size(self) -> tuple[float, float]:
        """(width, height) of the workspace in scene units."""
        return self.width / self.scale, self.height / self.scale

    def to_scene(self, xy: Any) -> FloatArray:
        """(n, 2) m -> (n, 2) scene units."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return (p - np.array([self.x_min, self.y_min])) / self.scale

    def to_map(self, scene_xy: Any) -> FloatArray:
        """(n, 2) scene units -> (n, 2) m."""
        p = np.atleast_2d(np.asarray(scene_xy, dtype=np.float64))
        return p * self.scale + np.array([self.x_min, self.y_min])


@dataclass(frozen=True)
class FieldGrid:
    """The API's ``/grid`` answer: u, v (ny, nx) m/s on the lattice ``x`` (nx,), ``y`` (ny,) m, NaN on land,
    the field's ``V_fm`` (m/s), and on geographic fields the lattice's ``lon`` (nx,) and ``lat`` (ny,) degrees.

    The viewer draws from these samples alone (nearest node), so it needs none of the service's field code.
    """

    x: FloatArray
    y: FloatArray
    u: FloatArray
    v: FloatArray
    v_fm: float
    bounds: Mapping[str, float]
    lon: FloatArray | None = None
    lat: FloatArray | None = None

    @classmethod
    def from_json(cls, body: Mapping[str, Any]) -> FieldGrid:
        """Land cells may carry null or 0 for u/v; the land mask decides, not the numbers."""
        land = np.asarray(body["land"], dtype=bool)
        u = np.array([[np.nan if c is None else c for c in row] for row in body["u"]], dtype=np.float64)
        v = np.array([[np.nan if c is None else c for c in row] for row in body["v"]], dtype=np.float64)
        u[land] = np.nan
        v[land] = np.nan
        lon, lat = body.get("lon"), body.get("lat")
        return cls(
            x=np.asarray(body["x"], dtype=np.float64),
            y=np.asarray(body["y"], dtype=np.float64),
            u=u,
            v=v,
            v_fm=float(body["v_fm"]),
            bounds=dict(body["bounds"]),
            lon=None if lon is None else np.asarray(lon, dtype=np.float64),
            lat=None if lat is None else np.asarray(lat, dtype=np.float64),
        )

    @property
    def land_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) True on land."""
        return np.isnan(self.u)

    @property
    def speed(self) -> FloatArray:
        """(ny, nx) m/s, NaN on land."""
        return np.hypot(self.u, self.v)

    def _nearest(self, points: Any) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        i = np.clip(np.searchsorted(self.x, p[:, 0]), 1, self.x.size - 1)
        j = np.clip(np.searchsorted(self.y, p[:, 1]), 1, self.y.size - 1)
        i -= p[:, 0] - self.x[i - 1] < self.x[i] - p[:, 0]
        j -= p[:, 1] - self.y[j - 1] < self.y[j] - p[:, 1]
        return j, i

    def sample(self, points: Any) -> tuple[FloatArray, NDArray[np.bool_]]:
        """(n, 2) u, v m/s at the nearest lattice node of each point (n, 2) m, and whether that node is land."""
        j, i = self._nearest(points)
        return np.column_stack([self.u[j, i], self.v[j, i]]), self.land_mask[j, i]

    @property
    def geographic(self) -> bool:
        return self.lon is not None and self.lat is not None

    def to_lonlat(self, points: Any) -> FloatArray:
        """(n, 2) m -> (n, 2) degrees, interpolated along each axis between the grid's own (x, lon) and (y, lat) pairs
        (the API's conformal frame is aligned: longitude follows x alone and latitude y alone)."""
        assert self.lon is not None and self.lat is not None, "not a geographic field"
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return np.column_stack([_linear(p[:, 0], self.x, self.lon), _linear(p[:, 1], self.y, self.lat)])

    def lon_to_x(self, lon: float) -> float:
        assert self.lon is not None
        return float(_linear(np.array([lon]), self.lon, self.x)[0])

    def lat_to_y(self, lat: float) -> float:
        assert self.lat is not None
        return float(_linear(np.array([lat]), self.lat, self.y)[0])


def _linear(values: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``b`` as a function of increasing ``a``, linear between the samples and extrapolated from the end ones: the
    API samples the frame's lon (linear in x) and lat (not quite linear in y: the frame is conformal) per axis."""
    v = np.asarray(values, dtype=np.float64)
    out = np.asarray(np.interp(v, a, b), dtype=np.float64)
    lo, hi = v < a[0], v > a[-1]
    out[lo] = b[0] + (v[lo] - a[0]) * (b[1] - b[0]) / (a[1] - a[0])
    out[hi] = b[-1] + (v[hi] - a[-1]) * (b[-1] - b[-2]) / (a[-1] - a[-2])
    return out


def grid_request_shape(bounds: Mapping[str, float], longer_side_cells: int = 240) -> tuple[int, int]:
    """(nx, ny) to ask ``/grid`` for: square cells, ``longer_side_cells`` along the longer side."""
    frame = MapFrame.from_bounds(bounds)
    cell = max(frame.width, frame.height) / longer_side_cells
    return max(2, round(frame.width / cell)), max(2, round(frame.height / cell))


# --- speed colour map -------------------------------------------------------------------


def colormap_rgb(values: Any, name: str = COLORMAP) -> ColorArray:
    """Values in [0, 1] (any shape) -> uint8 RGB with a trailing axis of 3."""
    rgba = colormaps[name](np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0))
    return (np.asarray(rgba)[..., :3] * 255.0 + 0.5).astype(np.uint8)


def speed_image(grid: FieldGrid, vmax: float | None = None, land_rgb: tuple[int, int, int] = LAND_RGB) -> ColorArray:
    """(ny, nx, 4) RGBA of the flow speed over ``[0, vmax]`` (default ``V_fm``); land painted opaque.

    Row i is y[i] (south first): viser's ``add_image`` puts row 0 at the bottom of a plane
    that is looked at from above, so no flip is needed for a north-up map.
    """
    top = float(vmax if vmax is not None else grid.v_fm) or 1.0
    speed = grid.speed
    land = np.isnan(speed)
    rgb = colormap_rgb(np.nan_to_num(speed, nan=0.0) / top)
    rgb[land] = land_rgb
    alpha = np.full((*speed.shape, 1), 255, dtype=np.uint8)
    return np.concatenate([rgb, alpha], axis=-1)


def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Round tick values (1, 2, 2.5, 5 x 10^k steps) covering [lo, hi] with about ``target`` ticks."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw * 0.999)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return [round(k * step, 12) for k in range(first, last + 1)]


def colorbar_html(vmax: float, units: str = "m/s", name: str = COLORMAP) -> str:
    """A horizontal colour bar (CSS gradient sampled from the colour map) with tick labels."""
    stops = ", ".join(f"rgb({r},{g},{b}) {100 * i / 10:.0f}%" for i, (r, g, b) in enumerate(colormap_rgb(np.linspace(0, 1, 11), name)))
    ticks = "".join(
        f'<span style="position:absolute;left:{100 * t / vmax:.1f}%;transform:translateX(-50%)">{t:g}</span>'
        for t in nice_ticks(0.0, vmax, 5)
    )
    return (
        '<div style="padding:0 0.75em 1.6em 0.75em;font-size:0.8em">'
        f"<div>flow speed ({html.escape(units)})</div>"
        f'<div style="height:12px;border-radius:2px;background:linear-gradient(to right, {stops})"></div>'
        f'<div style="position:relative">{ticks}</div></div>'
    )


# --- flow arrows ------------------------------------------------------------------------


def arrow_spacing(view_span_m: float, arrows_across: int) -> float:
    """Meters between arrows so that about ``arrows_across`` fit across the visible span."""
    return view_span_m / max(arrows_across, 1)


def visible_span(camera_height: float, fov_rad: float, aspect: float = 1.0) -> float:
    """Width of the ground a camera at ``camera_height`` above it sees (same units as the height)."""
    return 2.0 * camera_height * math.tan(fov_rad / 2.0) * max(aspect, 1.0)


def arrow_segments(
    grid: FieldGrid,
    frame: MapFrame,
    spacing_m: float,
    *,
    max_arrows: int = 20_000,
    z: float = 0.05,
    head_fraction: float = 0.3,
    head_angle_deg: float = 25.0,
) -> tuple[NDArray[np.float32], ColorArray]:
    """Line segments (N, 2, 3) scene units and per-vertex colours (N, 2, 3): 3 segments per arrow.

    Arrows sit on a lattice ``spacing_m`` apart (coarsened to at most ``max_arrows``), centred on
    the lattice point, with length proportional to speed: ``V_fm`` draws 90 % of the spacing.
    Land points and still water get no arrow.
    """
    w, h = frame.width, frame.height
    spacing = max(spacing_m, math.sqrt(w * h / max_arrows))
    xs = frame.x_min + np.arange(spacing / 2, w, spacing)
    ys = frame.y_min + np.arange(spacing / 2, h, spacing)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    vel, land = grid.sample(pts)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    keep = ~land & np.isfinite(speed) & (speed > 1e-12)
    pts, vel, speed = pts[keep], vel[keep], speed[keep]
    length = 0.9 * spacing * speed / (grid.v_fm or float(speed.max(initial=1.0)))
    unit = vel / speed[:, None] if speed.size else vel
    half = unit * (length / 2)[:, None]
    tail, tip = pts - half, pts + half
    segments = [np.stack([tail, tip], axis=1)]
    a = math.radians(180.0 - head_angle_deg)
    for sign in (1.0, -1.0):
        c, s = math.cos(a), sign * math.sin(a)
        back = np.column_stack([unit[:, 0] * c - unit[:, 1] * s, unit[:, 0] * s + unit[:, 1] * c])
        segments.append(np.stack([tip, tip + back * (head_fraction * length)[:, None]], axis=1))
    seg_m = np.concatenate(segments, axis=0)
    seg = np.empty((*seg_m.shape[:2], 3), dtype=np.float32)
    seg[..., :2] = frame.to_scene(seg_m.reshape(-1, 2)).reshape(seg_m.shape)
    seg[..., 2] = z
    colors = np.broadcast_to(np.array(ARROW_RGB, dtype=np.uint8), seg.shape).copy()
    return seg, colors


# --- obstacle and land meshes -----------------------------------------------------------


def _signed_area(poly: FloatArray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def triangulate_polygon(vertices: Any) -> NDArray[np.uint32]:
    """Ear-clipping triangulation of a simple polygon (n, 2) -> (n - 2, 3) indices, counter-clockwise.

    User obstacles can be concave (islands are), so a fan from one vertex is not enough.
    """
    poly = np.asarray(vertices, dtype=np.float64)
    if len(poly) > 3 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    idx = list(range(len(poly)))
    if _signed_area(poly) < 0:
        idx.reverse()
    faces: list[tuple[int, int, int]] = []

    def cross(o: int, a: int, b: int) -> float:
        return float((poly[a, 0] - poly[o, 0]) * (poly[b, 1] - poly[o, 1]) - (poly[a, 1] - poly[o, 1]) * (poly[b, 0] - poly[o, 0]))

    guard = 0
    while len(idx) > 3 and guard < 10 * len(poly) ** 2:
        guard += 1
        n = len(idx)
        for k in range(n):
            i, j, m = idx[k - 1], idx[k], idx[(k + 1) % n]
            if cross(i, j, m) <= 1e-15:
                continue  # reflex or degenerate corner: not an ear
            inside = any(cross(i, j, p) >= 0 and cross(j, m, p) >= 0 and cross(m, i, p) >= 0 for p in idx if p not in (i, j, m))
            if not inside:
                faces.append((i, j, m))
                idx.pop(k)
                break
        else:
            break  # numerically stuck (near-degenerate input): fan the rest
    faces.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    return np.asarray(faces, dtype=np.uint32).reshape(-1, 3)


def _walls(ring: FloatArray, z0: float, z1: float) -> Mesh:
    """Vertical quads along a closed ring (n, 2), outward for a counter-clockwise ring."""
    n = len(ring)
    bottom = np.column_stack([ring, np.full(n, z0)])
    top = np.column_stack([ring, np.full(n, z1)])
    verts = np.concatenate([bottom, top]).astype(np.float32)
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.concatenate([np.column_stack([i, j, n + j]), np.column_stack([i, n + j, n + i])]).astype(np.uint32)
    return verts, faces


def merge_meshes(meshes: Iterable[Mesh]) -> Mesh:
    """One vertex/face array pair from many, so a layer is one scene node."""
    verts: list[NDArray[np.float32]] = []
    faces: list[NDArray[np.uint32]] = []
    offset = 0
    for v, f in meshes:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    if not verts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    return np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.uint32)


def polygon_mesh(vertices_scene: Any, height: float = 0.0, z0: float = 0.01) -> Mesh:
    """A polygon as a flat cap at ``z0`` (2-D) or a prism up to ``z0 + height`` with walls (3-D)."""
    poly = np.asarray(vertices_scene, dtype=np.float64)
    if len(poly) > 3 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    faces = triangulate_polygon(poly)
    cap = np.column_stack([poly, np.full(len(poly), z0 + height)]).astype(np.float32)
    if height <= 0:
        return cap, faces
    ring = poly if _signed_area(poly) > 0 else poly[::-1]
    return merge_meshes([(cap, faces), _walls(ring, z0, z0 + height)])


def obstacles_mesh(obstacles_m: Sequence[Sequence[Sequence[float]]], frame: MapFrame, height: float = 0.0) -> Mesh:
    """All user obstacle polygons (meters) as one mesh in scene units."""
    return merge_meshes(polygon_mesh(frame.to_scene(poly), height) for poly in obstacles_m if len(poly) >= 3)


def _quad(x0: float, x1: float, y0: float, y1: float, z: float) -> Mesh:
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)


def _wall(a: tuple[float, float], b: tuple[float, float], z0: float, z1: float) -> Mesh:
    v = np.array([[a[0], a[1], z0], [b[0], b[1], z0], [b[0], b[1], z1], [a[0], a[1], z1]], dtype=np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)


def land_mesh(grid: FieldGrid, frame: MapFrame, height: float = 0.0, z0: float = 0.01) -> Mesh:
    """Land cells (each node owns the cell around it, clipped to the workspace) as one mesh.

    Each row's runs of land cells become one quad, so a CMEMS coastline costs hundreds of
    triangles rather than one pair per cell; in 3-D, walls rise where land meets water.
    """
    land = grid.land_mask
    if not land.any():
        return merge_meshes([])
    xs, ys = grid.x, grid.y
    xe = np.concatenate([[xs[0]], (xs[:-1] + xs[1:]) / 2, [xs[-1]]])
    ye = np.concatenate([[ys[0]], (ys[:-1] + ys[1:]) / 2, [ys[-1]]])
    sx = frame.to_scene(np.column_stack([xe, np.full_like(xe, frame.y_min)]))[:, 0]
    sy = frame.to_scene(np.column_stack([np.full_like(ye, frame.x_min), ye]))[:, 1]
    top = z0 + max(height, 0.0)
    parts: list[Mesh] = []
    for j in range(land.shape[0]):
        row = np.concatenate([[False], land[j], [False]])
        edges = np.flatnonzero(np.diff(row.astype(np.int8)))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            parts.append(_quad(sx[a], sx[b], sy[j], sy[j + 1], top))
    if height > 0:
        padded = np.pad(land, 1, constant_values=False)
        core = padded[1:-1, 1:-1]
        for j, i in zip(*np.nonzero(core & ~padded[1:-1, :-2]), strict=True):  # west face
            parts.append(_wall((sx[i], sy[j + 1]), (sx[i], sy[j]), z0, top))
        for j, i in zip(*np.nonzero(core & ~padded[1:-1, 2:]), strict=True):  # east face
            parts.append(_wall((sx[i + 1], sy[j]), (sx[i + 1], sy[j + 1]), z0, top))
        for j, i in zip(*np.nonzero(core & ~padded[:-2, 1:-1]), strict=True):  # south face
            parts.append(_wall((sx[i], sy[j]), (sx[i + 1], sy[j]), z0, top))
        for j, i in zip(*np.nonzero(core & ~padded[2:, 1:-1]), strict=True):  # north face
            parts.append(_wall((sx[i + 1], sy[j + 1]), (sx[i], sy[j + 1]), z0, top))
    return merge_meshes(parts)


# --- routes -----------------------------------------------------------------------------

ROUTE_PALETTE: dict[tuple[str, str], tuple[int, int, int]] = {
    ("qlearning", "energy"): (230, 57, 70),
    ("qlearning", "lan"): (255, 105, 180),
    ("sarsa", "energy"): (255, 140, 0),
    ("sarsa", "lan"): (150, 75, 20),
    ("dqn", "energy"): (0, 150, 255),
    ("dqn", "lan"): (0, 235, 235),
    ("dueling_dqn", "energy"): (200, 60, 220),
    ("dueling_dqn", "lan"): (120, 90, 255),
    ("pqn", "energy"): (40, 200, 120),
    ("pqn", "lan"): (170, 220, 60),
    ("planner", ""): PLANNER_RGB,
}


def route_color(algorithm: str, reward: str = "") -> tuple[int, int, int]:
    """One colour per (algorithm, reward); each baseline (lan) colour is its own hue, not a pale copy of the energy one."""
    key = (algorithm, "" if algorithm == "planner" else reward)
    if key in ROUTE_PALETTE:
        return ROUTE_PALETTE[key]
    h = sum(ord(c) * (i + 1) for i, c in enumerate(f"{algorithm}/{reward}"))  # stable, unlike hash()
    return tuple(int(c) for c in colormap_rgb((h % 97) / 96.0, "hsv").ravel())  # type: ignore[return-value]


def route_segments(points_scene: Any, heights: Any = None, z: float = 0.1) -> NDArray[np.float32]:
    """A polyline (n, 2) as (n - 1, 2, 3) segments for ``add_line_segments``, at ``z`` or ``z + heights``."""
    p = np.atleast_2d(np.asarray(points_scene, dtype=np.float64))
    zs = np.full(len(p), z) if heights is None else z + np.asarray(heights, dtype=np.float64)
    p3 = np.column_stack([p, zs]).astype(np.float32)
    return np.stack([p3[:-1], p3[1:]], axis=1)


# --- labels, table, legend, curves ------------------------------------------------------


def _hemisphere(value: float, pos: str, neg: str) -> str:
    return f"{abs(value):g}°{pos if value >= 0 else neg}"


def axis_labels(bounds: Mapping[str, float], grid: FieldGrid | None = None, target: int = 5) -> list[tuple[tuple[float, float], str]]:
    """Tick labels along the south and west edges: ((x, y) m, text), in lon/lat when ``grid`` is geographic."""
    frame = MapFrame.from_bounds(bounds)
    x0, x1, y0, y1 = frame.x_min, frame.x_min + frame.width, frame.y_min, frame.y_min + frame.height
    labels: list[tuple[tuple[float, float], str]] = []
    if grid is None or not grid.geographic:
        labels += [((x, y0), format_metres(x)) for x in nice_ticks(x0, x1, target)]
        labels += [((x0, y), format_metres(y)) for y in nice_ticks(y0, y1, target) if y != y0]  # the corner has its x label
        return labels
    (lon_lo, lat_lo), (lon_hi, lat_hi) = grid.to_lonlat([[x0, y0], [x1, y1]])
    labels += [((grid.lon_to_x(lon), y0), _hemisphere(lon, "E", "W")) for lon in nice_ticks(float(lon_lo), float(lon_hi), target)]
    labels += [((x0, grid.lat_to_y(lat)), _hemisphere(lat, "N", "S")) for lat in nice_ticks(float(lat_lo), float(lat_hi), target)]
    return labels


def format_metres(value: float) -> str:
    """A coordinate in metres with sensible digits: ``50 m``, ``12.5 m``, ``165.7 km``."""
    if abs(value) >= 10_000:
        return f"{value / 1000:.5g} km"
    return f"{value:.4g} m" if abs(value) < 1000 else f"{value:.0f} m"


def format_lonlat(lon: float, lat: float) -> str:
    """``12.3456°E, 45.6789°N``: four decimals are about 10 m."""
    return f"{abs(lon):.4f}°{'E' if lon >= 0 else 'W'}, {abs(lat):.4f}°{'N' if lat >= 0 else 'S'}"


def format_point(point: Sequence[float], grid: FieldGrid | None = None) -> str:
    """A map point (m) as the user of its field reads it: lon/lat on geographic fields, else metres."""
    if grid is not None and grid.geographic:
        ((lon, lat),) = grid.to_lonlat([point])
        return format_lonlat(float(lon), float(lat))
    return f"{format_metres(float(point[0]))}, {format_metres(float(point[1]))}"


def format_quantity(value: float, unit: str) -> str:
    """Readable at both scales: seconds become min/h/d, meters become km."""
    if unit == "s":
        for limit, div, name in ((120, 1, "s"), (7200, 60, "min"), (172800, 3600, "h")):
            if abs(value) < limit:
                return f"{value / div:.3g} {name}"
        return f"{value / 86400:.3g} d"
    if unit == "m" and abs(value) >= 10_000:
        return f"{value / 1000:.4g} km"
    return f"{value:.4g} {unit}".rstrip()


@dataclass(frozen=True)
class RouteRow:
    """One line of the route table."""

    label: str
    start: str
    """As the user reads it: lon/lat on geographic fields, else metres (``format_point``)."""
    departure: str
    arrival: str
    """In the field's units: UTC date and time on geographic fields, else seconds (``timeline.time_text``)."""
    effort: float
    time: float
    distance: float
    steps: int
    reached: bool
    effort_ratio: float | None


ROUTE_COLUMNS = (
    ("route", "algorithm·reward and seed of the job, or the planner's reference route"),
    ("start", "where the route starts: lon, lat on geographic fields, else m"),
    ("dep.", "departure: UTC month-day hour:minute on geographic fields (the year in the cell's tooltip), else s"),
    ("arr.", "arrival (departure + travel time): UTC month-day hour:minute on geographic fields, else s"),
    (f"effort ({EFFORT_UNIT})", "the time integral of the squared through-water speed (SPEC 1, kappa = 1, beta = 2)"),
    ("time", "travel time (s, min, h or d)"),
    ("dist.", "distance sailed (m or km), blocked steps excluded"),
    ("steps", "vessel steps (learned routes) or lattice legs (planner)"),
    ("reached", "whether the route came within the goal radius"),
    ("effort ratio", "effort / the planner's effort from the same start; – if it did not arrive"),
)
"""The route table's headers, short so all ten columns fit the docked panel, each with a tooltip."""


def format_effort(value: float) -> str:
    """Four significant digits, whole numbers from 10^4 to 10^7 (geographic voyages: ``123456``, not ``1.235e+05``)."""
    return f"{value:.0f}" if 1e4 <= abs(value) < 1e7 else f"{value:.4g}"


def _time_cell(text: str, style: str) -> str:
    """A departure or arrival cell: a UTC ``2024-03-01 00:00`` as ``03-01 00:00`` on two lines if need be (the year
    and the zone in its tooltip), seconds (``2.5 min``) as they are."""
    if len(text) == 16 and text[4] == "-" and text[10] == " ":
        day, clock = text[5:10], text[11:]
        nowrap = '<span style="white-space:nowrap">'
        return f'<td title="{html.escape(text)} UTC" style="{style}">{nowrap}{day}</span> {nowrap}{clock}</span></td>'
    return f'<td style="{style}">{html.escape(text)}</td>'


def route_table_html(rows: Sequence[RouteRow], start_label: str = "start") -> str:
    """The route table, small type and tight cells so all ten columns fit the docked panel in a 1600 px
    window even with lon/lat starts, dates and 6-digit efforts (markdown tables kept the panel's large type):
    labels, starts and times may wrap at their spaces, headers are short with their meaning in tooltips."""
    if not rows:
        return '<p style="padding:0 0.75em;font-size:0.85em"><i>No routes yet: click on the map to ask for one.</i></p>'
    wrap = "padding:1px 2px;text-align:right"
    cell = wrap + ";white-space:nowrap"
    head = [(start_label if name == "start" else name, tip) for name, tip in ROUTE_COLUMNS]
    out = [
        '<table style="font-size:0.66em;border-collapse:collapse;margin:0 0.25em;line-height:1.25">',
        "<tr>"
        + "".join(f'<th title="{html.escape(tip)}" style="padding:1px 2px;vertical-align:bottom">{html.escape(h)}</th>' for h, tip in head)
        + "</tr>",
    ]
    for r in rows:
        ratio = "–" if r.effort_ratio is None or not math.isfinite(r.effort_ratio) else f"{r.effort_ratio:.3f}"
        rest = [
            format_effort(r.effort),
            format_quantity(r.time, "s"),
            format_quantity(r.distance, "m"),
            str(r.steps),
            "yes" if r.reached else "no",
            ratio,
        ]
        out.append(
            "<tr>"
            + "".join(f'<td style="{wrap}">{html.escape(v)}</td>' for v in (r.label, r.start))
            + _time_cell(r.departure, wrap)
            + _time_cell(r.arrival, wrap)
            + "".join(f'<td style="{cell}">{html.escape(v)}</td>' for v in rest)
            + "</tr>"
        )
    return "".join(out) + "</table>"


def legend_html(entries: Sequence[tuple[str, tuple[int, int, int]]]) -> str:
    """Colour swatches with labels, one line per route colour."""
    lines = "".join(
        f'<div><span style="display:inline-block;width:1.6em;height:0.35em;margin-right:0.5em;vertical-align:middle;'
        f'background:rgb({r},{g},{b});border:1px solid #555"></span>{html.escape(label)}</div>'
        for label, (r, g, b) in entries
    )
    return f'<div style="padding:0 0.75em;font-size:0.85em">{lines}</div>'


def shared_episode_axis(episodes: Sequence[Sequence[float]], points: int = 300) -> FloatArray:
    """One x for every curve of a chart (uPlot needs one): the episodes that all of them cover.

    A NaN anywhere in a series breaks uPlot's y range (the chart draws only its x axis), so the
    axis starts at the latest first episode and ends at the earliest last one.
    """
    spans = [(float(e[0]), float(e[-1])) for e in episodes if len(e)]
    if not spans:
        return np.zeros(1)
    first, last = max(s[0] for s in spans), min(s[1] for s in spans)
    return np.linspace(first, last, points) if last > first else np.array([first])


def resample_curve(episodes: Any, values: Any, grid: FloatArray) -> FloatArray:
    """A learning curve on a shared episode axis (see ``shared_episode_axis``); NaN outside its own range."""
    e = np.asarray(episodes, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if e.size == 0:
        return np.full(grid.shape, np.nan)
    return np.interp(grid, e, y, left=np.nan, right=np.nan)


def seed_band(curves: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(mean, mean - std, mean + std) across seeds at each episode, ignoring curves that ended."""
    stack = np.vstack(curves)
    counts = np.sum(np.isfinite(stack), axis=0)
    safe = np.where(counts > 0, counts, 1)
    mean = np.where(counts > 0, np.nansum(stack, axis=0) / safe, np.nan)
    var = np.where(counts > 0, np.nansum((stack - mean) ** 2, axis=0) / safe, np.nan)
    std = np.sqrt(var)
    return mean, mean - std, mean + std


def top_down_pose(frame: MapFrame, fov_deg: float = 30.0, margin: float = 1.15) -> Pose:
    """(position, look_at, fov rad) of a near-orthographic north-up map view.

    viser has no orthographic camera: a narrow field of view from high above is close, and a
    tiny southward offset keeps screen-up pointing north (an exact nadir has no "up").
    """
    w, h = frame.scene_size
    fov = math.radians(fov_deg)
    height = max(h / 2, w / 2 / (16 / 9)) / math.tan(fov / 2) * margin
    return (w / 2, h / 2 - 0.01 * height, height), (w / 2, h / 2, 0.0), fov


def perspective_pose(frame: MapFrame) -> Pose:
    """(position, look_at, fov rad): a 3-D view from the south-west, above the map."""
    w, h = frame.scene_size
    return (w * 0.5, -h * 0.9, max(w, h) * 0.8), (w / 2, h / 2, 0.0), math.radians(50.0)
