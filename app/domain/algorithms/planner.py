"""Full-knowledge minimum-effort routes: Dijkstra on a fine lattice (SPEC 2).

The lattice has nodes every ``cell`` m (at most a quarter step) and 32 edge directions: the
primitive offsets with coordinates up to 3 cells. Edge costs are the SPEC 1 effort integral of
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

import numpy as np
from numba import njit

from app.domain.fields.base import FloatArray
from app.domain.navigation import kernels as k
from app.domain.navigation.paths import PathResult
from app.domain.navigation.world import World

MAX_NODES = 600_000


def lattice_offsets(reach: int = 3) -> np.ndarray:
    """Primitive integer offsets (dx, dy) with max(|dx|, |dy|) <= reach: 32 headings for reach 3."""
    out = [
        (dx, dy) for dx in range(-reach, reach + 1) for dy in range(-reach, reach + 1) if (dx, dy) != (0, 0) and gcd(abs(dx), abs(dy)) == 1
    ]
    out.sort(key=lambda o: math.atan2(o[1], o[0]))
    return np.array(out, dtype=np.int64)


@njit(cache=True)
def _heap_push(hk, hv, size, key, val):  # type: ignore[no-untyped-def]
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return size + 1


@njit(cache=True)
def _heap_pop(hk, hv, size):  # type: ignore[no-untyped-def]
    key = hk[0]
    val = hv[0]
    size -= 1
    hk[0] = hk[size]
    hv[0] = hv[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        c = left
        if left + 1 < size and hk[left + 1] < hk[left]:
            c = left + 1
        if hk[i] <= hk[c]:
            break
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c
    return key, val, size


@njit(cache=True)
def _cost_to_goal(vort, grid, ggeom, obst, ogeom, params, x0, y0, h, nx, ny, offsets, free, goal_cost, coll_spacing):  # type: ignore[no-untyped-def]
    """Backward Dijkstra: ``dist[n]`` = least effort from node n to the goal, ``nxt[n]`` its successor.

    ``goal_cost[n]`` is the effort of the last leg from node n straight to the goal point (inf
    for nodes not next to it); those nodes seed the search.
    """
    n_nodes = nx * ny
    dist = np.full(n_nodes, np.inf)
    nxt = np.full(n_nodes, -1, dtype=np.int64)
    cap = n_nodes * offsets.shape[0] + 1
    cap = min(cap, 64 * n_nodes + 16)
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    size = 0
    for n in range(n_nodes):
        if goal_cost[n] < np.inf:
            dist[n] = goal_cost[n]
            size = _heap_push(hk, hv, size, goal_cost[n], n)
    done = np.zeros(n_nodes, dtype=np.bool_)
    while size > 0:
        d, u, size = _heap_pop(hk, hv, size)
        if done[u]:
            continue
        done[u] = True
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
            if done[w] or not free[w]:
                continue
            wx = x0 + wi * h
            wy = y0 + wj * h
            length = h * math.sqrt(offsets[o, 0] ** 2 + offsets[o, 1] ** 2)
            n_samples = max(1, math.ceil(length / coll_spacing))
            if k.segment_blocked(obst, ogeom, params, wx, wy, ux, uy, n_samples):
                continue
            c = d + k.segment_effort(vort, grid, ggeom, params, wx, wy, ux, uy)
            if c < dist[w]:
                dist[w] = c
                nxt[w] = u
                if size >= cap:
                    continue  # heap full: extremely unlikely; the node keeps its better value
                size = _heap_push(hk, hv, size, c, w)
    return dist, nxt


@njit(cache=True)
def _entry_chain(vort, grid, ggeom, obst, ogeom, params, x0, y0, h, nx, ny, dist, nxt, free, sx, sy, coll_spacing):  # type: ignore[no-untyped-def]
    """The lattice nodes of the route from (sx, sy) (the entry node, then its successors to the
    goal) and the route's effort.

    The entry is the node within 1, then 2, then 3 cells of the start, reachable by a straight
    collision-free leg, with the least leg effort plus cost-to-goal (that sum is the route's
    effort: the search added up the same edge integrals); no nodes when there is none.
    """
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
                n_samples = max(1, math.ceil(math.hypot(x - sx, y - sy) / coll_spacing))
                if k.segment_blocked(obst, ogeom, params, sx, sy, x, y, n_samples):
                    continue
                cost = dist[n] + k.segment_effort(vort, grid, ggeom, params, sx, sy, x, y)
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
    """Lattice resolution: ``cell_fraction`` of a step per cell (<= 1/4), ``reach`` 3 = 32 headings."""

    cell_fraction: float = 1.0 / 6.0
    reach: int = 3


class Planner:
    """Minimum-effort routes in a fully known world; build once, query many starts."""

    def __init__(self, world: World, config: PlannerConfig | None = None) -> None:
        self.world = world
        self.config = config or PlannerConfig()
        b = world.bounds
        h = world.vessel.step_length * min(self.config.cell_fraction, 0.25)
        if (b.width / h + 1) * (b.height / h + 1) > MAX_NODES:
            # Very large regions: coarsen to stay within memory (documented in the README).
            h = math.sqrt(b.width * b.height / MAX_NODES)
        self.cell = h
        self.nx = math.floor(b.width / h) + 1
        self.ny = math.floor(b.height / h) + 1
        self.offsets = lattice_offsets(self.config.reach)

    @property
    def nodes(self) -> FloatArray:
        b = self.world.bounds
        gx, gy = np.meshgrid(b.x_min + np.arange(self.nx) * self.cell, b.y_min + np.arange(self.ny) * self.cell)
        return np.column_stack([gx.ravel(), gy.ravel()])

    @cached_property
    def _search(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = self.world
        a = w.arrays
        nodes = self.nodes
        free = ~w.obstacles.is_blocked(nodes) & w.bounds.contains(nodes)
        goal = np.asarray(w.goal, dtype=np.float64)
        goal_cost = np.full(len(nodes), np.inf)
        for n in np.flatnonzero(free & (np.hypot(*(nodes - goal).T) <= 2 * self.cell)):
            if not w.segment_blocked(nodes[n], goal):
                goal_cost[n] = w.polyline_effort(np.vstack([nodes[n], goal]))
        dist, nxt = _cost_to_goal(
            a.vort,
            a.grid,
            a.ggeom,
            a.obst,
            a.ogeom,
            a.params,
            w.bounds.x_min,
            w.bounds.y_min,
            self.cell,
            self.nx,
            self.ny,
            self.offsets,
            free,
            goal_cost,
            w.collision_spacing,
        )
        return dist, nxt, free

    def prepare(self) -> Planner:
        """Run the lattice search now instead of on the first route; routes only read it afterwards."""
        _ = self._search
        return self

    def route(self, start: FloatArray) -> PathResult:
        """The minimum-effort route from ``start`` (2,) m; ``reached`` False when none exists."""
        start = np.asarray(start, dtype=np.float64)
        w = self.world
        if math.hypot(start[0] - w.goal[0], start[1] - w.goal[1]) <= w.radius:
            return PathResult((float(start[0]), float(start[1])), True, 0, 0.0, 0.0, 0.0, start[None].copy(), 1.0)
        dist, nxt, free = self._search
        a = w.arrays
        b = w.bounds
        chain, effort = _entry_chain(
            a.vort, a.grid, a.ggeom, a.obst, a.ogeom, a.params, b.x_min, b.y_min, self.cell, self.nx, self.ny, dist, nxt, free,
            float(start[0]), float(start[1]), w.collision_spacing,
        )  # fmt: skip
        if len(chain) == 0:
            return PathResult((float(start[0]), float(start[1])), False, 0, 0.0, 0.0, 0.0, start[None].copy(), None)
        nodes = np.column_stack([b.x_min + (chain % self.nx) * self.cell, b.y_min + (chain // self.nx) * self.cell])
        points = np.vstack([start, nodes, np.asarray(w.goal, dtype=np.float64)])
        seg = np.hypot(*np.diff(points, axis=0).T)
        points = points[np.concatenate([[True], seg > 0])]
        distance = float(seg.sum())
        return PathResult(
            start=(float(start[0]), float(start[1])),
            reached=True,
            steps=len(points) - 1,
            effort=float(effort),
            time=distance / w.vessel.speed,
            distance=distance,
            points=points,
            effort_ratio=1.0,
        )

    def routes(self, starts: FloatArray) -> list[PathResult]:
        return [self.route(s) for s in np.atleast_2d(starts)]
