"""Full-knowledge minimum-effort routes: Dijkstra on a fine lattice (SPEC 2).

The lattice has nodes every ``cell`` m (a sixth of a step, growing to at most a quarter step on
large boxes; ``Planner.lattice`` reports the choice) and 32 edge directions: the primitive
offsets with coordinates up to 3 cells. The search is compiled Dijkstra over compact arrays
(an indexed heap with decrease-key, int32 links: about 45 bytes a node), and edges of nodes
far from any obstacle skip the collision test, which is what lets a 70 x 35 degree box keep a
quarter-step lattice. Edge costs are the SPEC 1 effort integral of
the straight edge at the vessel's speed, and edges are collision-checked like vessel steps.
One search runs *backwards* from the goal, so a single run answers any number of starts.

Routes end at the goal point itself: they are the full-knowledge reference optimum of
``shared/notes/calibration.md`` (a learned route stops anywhere within the goal radius, so
its ``effort_ratio`` is at most one step's effort more favourable than a like-for-like one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from math import gcd
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy import ndimage

from app.domain.fields.base import FloatArray
from app.domain.navigation import kernels as k
from app.domain.navigation.paths import PathResult
from app.domain.navigation.world import World

MAX_NODES = 8_000_000
"""Lattice nodes a search may use: about 45 bytes each (cost, successor, heap, flags), ~360 MB."""


def lattice_offsets(reach: int = 3) -> np.ndarray:
    """Primitive integer offsets (dx, dy) with max(|dx|, |dy|) <= reach: 32 headings for reach 3."""
    out = [
        (dx, dy) for dx in range(-reach, reach + 1) for dy in range(-reach, reach + 1) if (dx, dy) != (0, 0) and gcd(abs(dx), abs(dy)) == 1
    ]
    out.sort(key=lambda o: math.atan2(o[1], o[0]))
    return np.array(out, dtype=np.int64)


class LatticeArrays(NamedTuple):
    """A search lattice as the compiled planners see it (one argument, as ``WorldArrays`` is the world)."""

    x0: float
    y0: float
    h: float
    """Frame m between nodes."""
    nx: int
    ny: int
    offsets: np.ndarray
    """(n, 2) int64 edge offsets in cells (``lattice_offsets``)."""
    free: np.ndarray
    """(nx * ny,) bool: nodes outside every obstacle."""
    spacing: float
    """Frame m between the collision samples of an edge (``World.collision_spacing``)."""


# --- the kernels' helpers, called only here (their signatures follow the world's arrays) ---


@njit(cache=True, nogil=True, inline="always")
def _edge_effort(arrays, t, x0, y0, x1, y1):  # type: ignore[no-untyped-def]
    """The edge's least effort among the vessel's feasible speeds; inf when none is within the through-water limit."""
    e, i = k.cheapest_leg(arrays, x0, y0, x1, y1, t)
    return e if i >= 0 else np.inf


@njit(cache=True, nogil=True, inline="always")
def _edge_blocked(arrays, x0, y0, x1, y1, spacing):  # type: ignore[no-untyped-def]
    n_samples = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / spacing))
    return k.segment_blocked(arrays, x0, y0, x1, y1, n_samples)


# --- an indexed binary heap: one slot per node, decrease-key in place (memory O(nodes)) ---


@njit(cache=True, nogil=True, inline="always")
def _sift_up(hk, hv, pos, i):  # type: ignore[no-untyped-def]
    key = hk[i]
    node = hv[i]
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= key:
            break
        hk[i] = hk[p]
        hv[i] = hv[p]
        pos[hv[i]] = i
        i = p
    hk[i] = key
    hv[i] = node
    pos[node] = i


@njit(cache=True, nogil=True, inline="always")
def _sift_down(hk, hv, pos, i, size):  # type: ignore[no-untyped-def]
    key = hk[i]
    node = hv[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if key <= hk[c]:
            break
        hk[i] = hk[c]
        hv[i] = hv[c]
        pos[hv[i]] = i
        i = c
    hk[i] = key
    hv[i] = node
    pos[node] = i


@njit(cache=True, nogil=True)
def _cost_to_goal(arrays, t, lat, clear, goal_cost):  # type: ignore[no-untyped-def]
    """Backward Dijkstra: ``dist[n]`` = least effort from node n to the goal, ``nxt[n]`` its successor,
    every edge costed on the flow at time ``t`` (a static field's only snapshot).

    ``goal_cost[n]`` is the effort of the last leg from node n straight to the goal point (inf
    for nodes not next to it); those nodes seed the search. ``clear[n]``: no obstacle within an
    edge's reach of node n, so its edges need no collision test.
    """
    x0, y0, h, nx, ny, offsets, free, coll_spacing = lat
    n_nodes = nx * ny
    dist = np.full(n_nodes, np.inf)
    nxt = np.full(n_nodes, -1, dtype=np.int32)
    pos = np.full(n_nodes, -1, dtype=np.int32)  # heap slot; -1 never queued, -2 settled
    hk = np.empty(n_nodes)
    hv = np.empty(n_nodes, dtype=np.int32)
    size = 0
    for n in range(n_nodes):
        if goal_cost[n] < np.inf:
            dist[n] = goal_cost[n]
            hk[size] = goal_cost[n]
            hv[size] = n
            _sift_up(hk, hv, pos, size)
            size += 1
    while size > 0:
        d = hk[0]
        u = hv[0]
        pos[u] = -2
        size -= 1
        if size > 0:
            hk[0] = hk[size]
            hv[0] = hv[size]
            _sift_down(hk, hv, pos, 0, size)
        ui = u % nx
        uj = u // nx
        ux = x0 + ui * h
        uy = y0 + uj * h
        for o in range(offsets.shape[0]):
            wi = ui - offsets[o, 0]
            wj = uj - offsets[o, 1]
            if wi < 0 or wj < 0 or wi >= nx or wj >= ny:
                continue
            w = wj * nx + wi
            if pos[w] == -2 or not free[w]:
                continue
            wx = x0 + wi * h
            wy = y0 + wj * h
            if not clear[w] and _edge_blocked(arrays, wx, wy, ux, uy, coll_spacing):
                continue
            c = d + _edge_effort(arrays, t, wx, wy, ux, uy)
            if c < dist[w]:  # an infeasible edge costs inf and never is
                dist[w] = c
                nxt[w] = u
                if pos[w] == -1:
                    hk[size] = c
                    hv[size] = w
                    _sift_up(hk, hv, pos, size)
                    size += 1
                else:
                    hk[pos[w]] = c
                    _sift_up(hk, hv, pos, pos[w])
    return dist, nxt


@njit(cache=True, nogil=True)
def _entry_chain(arrays, t, lat, dist, nxt, sx, sy):  # type: ignore[no-untyped-def]
    """The lattice nodes of the route from (sx, sy) (the entry node, then its successors to the
    goal) and the route's effort.

    The entry is the node within 1, then 2, then 3 cells of the start, reachable by a straight
    collision-free leg, with the least leg effort plus cost-to-goal (that sum is the route's
    effort: the search added up the same edge integrals); no nodes when there is none.
    """
    x0, y0, h, nx, ny, _, free, coll_spacing = lat
    ci = round((sx - x0) / h)
    cj = round((sy - y0) / h)
    best = -1
    best_cost = np.inf
    for r in range(1, 4):
        for j in range(max(0, cj - r), min(ny, cj + r + 1)):
            for i in range(max(0, ci - r), min(nx, ci + r + 1)):
                n = j * nx + i
                if not free[n] or not np.isfinite(dist[n]):
                    continue
                x = x0 + i * h
                y = y0 + j * h
                if _edge_blocked(arrays, sx, sy, x, y, coll_spacing):
                    continue
                cost = dist[n] + _edge_effort(arrays, t, sx, sy, x, y)
                if cost < best_cost:
                    best, best_cost = n, cost
        if best >= 0:
            break
    length = 0
    n = best
    while n >= 0:
        length += 1
        n = nxt[n]
    chain = np.empty(length, dtype=np.int64)
    n = best
    for m in range(length):
        chain[m] = n
        n = nxt[n]
    return chain, best_cost


@dataclass(frozen=True)
class PlannerConfig:
    """Lattice resolution: ``cell_fraction`` of a step per cell (<= 1/4), ``reach`` 3 = 32 headings.

    The cell is ``cell_fraction`` of a step while that needs at most ``fine_nodes`` nodes (the
    paper's scenarios: 48k); on larger boxes it grows toward SPEC's quarter step to stay within
    ``fine_nodes``, then stays at a quarter step up to ``max_nodes``. Only a box that needs
    more breaks SPEC's rule, and ``Planner.lattice`` says so.
    """

    cell_fraction: float = 1.0 / 6.0
    reach: int = 3
    fine_nodes: int = 250_000
    max_nodes: int = MAX_NODES


@dataclass(frozen=True)
class Lattice:
    """The search lattice as chosen for a world: what an answer reports about the planner."""

    cell: float
    """Ground m between nodes where they lie farthest apart (the frame's least scale factor; the node spacing on a metric field)."""
    cell_per_step: float
    nx: int
    ny: int
    headings: int
    coarsened: bool
    """True when the cell is over a quarter step (SPEC 2) because the box needs more than ``max_nodes``."""

    def to_dict(self) -> dict[str, object]:
        return {
            "cell_m": round(self.cell, 3), "cell_per_step": round(self.cell_per_step, 4), "nodes": self.nx * self.ny,
            "headings": self.headings, "coarsened": self.coarsened,
        }  # fmt: skip


def _lattice_cell(width: float, height: float, step: float, config: PlannerConfig) -> float:
    """The lattice cell (m) for a box: see ``PlannerConfig``."""

    def nodes(h: float) -> float:
        return (width / h + 1) * (height / h + 1)

    def finest_within(budget: float, lo: float, hi: float) -> float:
        for _ in range(40):  # bisect for the finest cell in [lo, hi] that fits the budget
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if nodes(mid) <= budget else (mid, hi)
        return hi

    fine, quarter = step * min(config.cell_fraction, 0.25), step / 4
    if nodes(fine) <= config.fine_nodes:
        return fine
    if nodes(quarter) <= config.fine_nodes:
        return finest_within(config.fine_nodes, fine, quarter)
    if nodes(quarter) <= config.max_nodes:
        return quarter
    return finest_within(config.max_nodes, quarter, max(width, height))


def choose_lattice(world: World, config: PlannerConfig) -> tuple[float, Lattice]:
    """The frame cell (m) and the lattice of a world: one rule for the static and the time-dependent planner, so
    both search the same cell for the same field and step. The cell is sized on the ground where a frame metre
    is the most ground (the least scale factor: the lattice's coarsest place)."""
    b = world.bounds
    step = world.vessel.step_length
    k_min = world.scale_range[0]
    h = _lattice_cell(b.width, b.height, step * k_min, config)
    ground = h / k_min
    nx, ny = math.floor(b.width / h) + 1, math.floor(b.height / h) + 1
    headings = len(lattice_offsets(config.reach))
    return h, Lattice(ground, ground / step, nx, ny, headings, ground > step / 4 * (1 + 1e-9))


def leg_speeds(world: World, points: FloatArray, t: float) -> FloatArray | None:
    """The speed the static search chose on each leg of its route (the cheapest feasible one, costed on the
    flow at ``t``); None for a vessel with one speed (every leg at ``speed``)."""
    if len(world.vessel.speed_set) == 1:
        return None
    a = world.arrays
    speeds = world.vessel.speed_set
    out = np.empty(len(points) - 1)
    for i in range(len(points) - 1):
        _, s = k.cheapest_leg(a, points[i, 0], points[i, 1], points[i + 1, 0], points[i + 1, 1], t)
        out[i] = speeds[max(int(s), 0)]
    return out


def limit_reason(world: World) -> str | None:
    """The through-water limit in words, for an answer with no route: ``no route within max_through_water 0.5 m/s``."""
    limit = world.vessel.max_through_water
    return None if limit is None else f"no route within max_through_water {limit:g} m/s"


class Planner:
    """Minimum-effort routes in a fully known world; build once, query many starts."""

    def __init__(self, world: World, config: PlannerConfig | None = None) -> None:
        self.world = world
        self.config = config or PlannerConfig()
        self.cell, self.lattice = choose_lattice(world, self.config)
        """Frame m between nodes, and the lattice as answers report it."""
        self.nx, self.ny = self.lattice.nx, self.lattice.ny
        self.offsets = lattice_offsets(self.config.reach)

    @property
    def nodes(self) -> FloatArray:
        b = self.world.bounds
        gx, gy = np.meshgrid(b.x_min + np.arange(self.nx) * self.cell, b.y_min + np.arange(self.ny) * self.cell)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def _clear(self, nodes: FloatArray) -> np.ndarray:
        """Nodes with no blocked raster cell within an edge's reach: their edges skip the collision test."""
        obst = self.world.obstacles
        if not obst.blocked.any():
            return np.ones(len(nodes), dtype=np.bool_)
        reach = self.cell * math.hypot(self.config.reach, self.config.reach)
        # Distance (m) from each raster cell's centre to the nearest blocked cell's centre.
        gap = ndimage.distance_transform_edt(~obst.blocked) * obst.cell
        ny, nx = obst.blocked.shape
        i = np.clip(((nodes[:, 0] - obst.x0) / obst.cell).astype(np.int64), 0, nx - 1)
        j = np.clip(((nodes[:, 1] - obst.y0) / obst.cell).astype(np.int64), 0, ny - 1)
        # A sample within ``reach`` of the node lies in a cell whose centre is within reach + one cell diagonal.
        return np.asarray(gap[j, i] > reach + 2 * obst.cell, dtype=np.bool_)

    @cached_property
    def _search(self) -> tuple[np.ndarray, np.ndarray, LatticeArrays]:
        w = self.world
        a = w.arrays
        nodes = self.nodes
        free = ~w.obstacles.is_blocked(nodes) & w.bounds.contains(nodes)
        goal = np.asarray(w.goal, dtype=np.float64)
        goal_cost = np.full(len(nodes), np.inf)
        for n in np.flatnonzero(free & (np.hypot(*(nodes - goal).T) <= 2 * self.cell)):
            if not w.segment_blocked(nodes[n], goal):
                effort, speed = k.cheapest_leg(a, nodes[n, 0], nodes[n, 1], goal[0], goal[1], w.start_time)
                goal_cost[n] = effort if speed >= 0 else np.inf
        clear = self._clear(nodes)
        del nodes
        lat = LatticeArrays(w.bounds.x_min, w.bounds.y_min, self.cell, self.nx, self.ny, self.offsets, free, w.collision_spacing)
        dist, nxt = _cost_to_goal(a, w.start_time, lat, clear, goal_cost)
        return dist, nxt, lat

    def prepare(self) -> Planner:
        """Run the lattice search now instead of on the first route; routes only read it afterwards."""
        _ = self._search
        return self

    def route(self, start: FloatArray) -> PathResult:
        """The minimum-effort route from ``start`` (2,) m; ``reached`` False when none exists. Every route carries
        the lattice it was planned on (``extra["lattice"]``: the answer's ``lattice``)."""
        start = np.asarray(start, dtype=np.float64)
        w = self.world
        goal = np.asarray(w.goal, dtype=np.float64)
        if w.ground_lengths(np.vstack([start, goal]))[0] <= w.radius:
            return PathResult((float(start[0]), float(start[1])), True, 0, 0.0, 0.0, 0.0, start[None].copy(), 1.0, self._extra())
        dist, nxt, lat = self._search
        b = w.bounds
        chain, effort = _entry_chain(w.arrays, w.start_time, lat, dist, nxt, float(start[0]), float(start[1]))
        if len(chain) == 0:
            extra = self._extra()
            reason = limit_reason(w)
            if reason is not None:
                extra["reason"] = reason
            return PathResult((float(start[0]), float(start[1])), False, 0, 0.0, 0.0, 0.0, start[None].copy(), None, extra)
        nodes = np.column_stack([b.x_min + (chain % self.nx) * self.cell, b.y_min + (chain // self.nx) * self.cell])
        points = np.vstack([start, nodes, goal])
        seg = w.ground_lengths(points)
        points = points[np.concatenate([[True], seg > 0])]
        seg = seg[seg > 0]
        distance = float(seg.sum())
        speeds = leg_speeds(w, points, w.start_time)
        legs = w.legs(points, w.start_time, speeds)
        return PathResult(
            start=(float(start[0]), float(start[1])),
            reached=True,
            steps=len(points) - 1,
            effort=float(effort),
            time=distance / w.vessel.speed if speeds is None else float((seg / speeds).sum()),
            distance=distance,
            points=points,
            effort_ratio=1.0,
            extra=self._extra(),
            leg_speeds=speeds,
            max_through_water_speed=legs.max_need,
            legs=legs,
        )

    def _extra(self) -> dict[str, object]:
        return {"lattice": self.lattice.to_dict()}

    def routes(self, starts: FloatArray) -> list[PathResult]:
        return [self.route(s) for s in np.atleast_2d(starts)]
