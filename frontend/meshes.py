"""What the scene draws, as arrays in scene units: flow arrows, obstacle and land meshes, route segments.

Pure builders (numpy in, numpy out; no viser), so every layer is checked in a unit test without a browser.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frontend.colors import ARROW_RGB, ColorArray
from frontend.mapframe import FieldGrid, FloatArray, MapFrame

Mesh = tuple[NDArray[np.float32], NDArray[np.uint32]]


def arrow_spacing(view_span_m: float, arrows_across: int) -> float:
    """Meters between arrows so that about ``arrows_across`` fit across the visible span."""
    return view_span_m / max(arrows_across, 1)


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


def route_segments(points_scene: Any, heights: Any = None, z: float = 0.1) -> NDArray[np.float32]:
    """A polyline (n, 2) as (n - 1, 2, 3) segments for ``add_line_segments``, at ``z`` or ``z + heights``."""
    p = np.atleast_2d(np.asarray(points_scene, dtype=np.float64))
    zs = np.full(len(p), z) if heights is None else z + np.asarray(heights, dtype=np.float64)
    p3 = np.column_stack([p, zs]).astype(np.float32)
    return np.stack([p3[:-1], p3[1:]], axis=1)
