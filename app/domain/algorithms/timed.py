"""The time-dependent planner: minimum-effort routes for a given departure on a time-varying field.

The yardstick of every ``effort_ratio``. A forward label-setting search from the start over the
same lattice as the static ``Planner`` (nodes every ``cell`` m, 32 edge directions): each label
carries its effort and its arrival time, and each edge is costed with the SPEC 1 effort
integral sampled at every midpoint's own time (``t_dep + elapsed``). The vessel moves at its
fixed ground speed, so a label's time is its ground path length over the speed (on a
geographic field the kernels' ``ground_length`` of each frame leg).

Labels are popped in effort order (efforts are non-negative), so the first goal label popped is
the answer. A label at a node is dropped when a cheaper one there was expanded already and
arrived no later (less ``time_tolerance`` s): "cheaper and as early" dominates. On a static
field this is exact (a later arrival cannot lower a continuation's cost), so the answers are the
static planner's; on a time-varying field it keeps, per node, the Pareto front of (effort,
arrival time). On small drifting-vortex cases that front gives the exact optimum of a brute-force
search over (x, y, t) states (tests); a tolerance of one cell's crossing time already lost 11 %.

A vessel that chooses its speed tries every edge at every speed whose through-water need stays within
its limit (labels differ in time, the front keeps them); ``arrive_by`` bounds the search itself (a label
goes once its time plus ``_to_goal``'s time bound, the shortest free lattice path left at the top speed, passes it),
and a deadline that cannot be met is answered with the earliest arrival (the same search ordered by time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from app.domain.algorithms.cancel import CancelFlag
from app.domain.algorithms.planner import LatticeArrays, PlannerConfig, choose_lattice, lattice_offsets, limit_reason
from app.domain.errors import Cancelled, InvalidInput
from app.domain.fields.base import FloatArray
from app.domain.navigation import kernels as k
from app.domain.navigation.paths import PathResult, format_time, is_geographic
from app.domain.navigation.world import World

EDGE_UNKNOWN, EDGE_FREE, EDGE_BLOCKED = 0, 1, 2
SEARCH_DONE, SEARCH_FULL, SEARCH_CANCELLED = 0, 1, 2
LABEL_BYTES = 48
"""Memory of one label: node, time, effort and parent (8 bytes each) and its heap slot (key and value)."""
_NO_BOUND = np.zeros(0)
"""``to_go`` of a search without a deadline (never read)."""
CANCEL_EVERY = 4096
"""Expansions between two looks at the cancel flag."""
CACHE_SLOT_BYTES = 36
"""Memory of one effort-cache slot (one edge at one speed): its key (4 bytes) and four float64s."""
_EMPTY, _OK, _INFEASIBLE, _MIXED = 0, 1, 2, 3
"""A cache slot's state (its key's low two bits): unused, feasible everywhere in its interval, infeasible
everywhere, near the through-water limit somewhere (costed directly each time)."""
_SPLIT = -3
"""``_interval``: the samples straddle a snapshot."""
_NO_CACHE = (np.zeros(0, dtype=np.int32), np.zeros((0, 4)))


class GoalLinks(NamedTuple):
    """The goal point and the free nodes with a straight collision-free last leg to it (within 2 cells)."""

    x: float
    y: float
    near: np.ndarray
    """(nx * ny,) bool."""


class Query(NamedTuple):
    """One search: from (sx, sy) leaving at ``t_dep`` s, arriving by ``deadline`` s (inf: none)."""

    sx: float
    sy: float
    t_dep: float
    deadline: float
    to_go: np.ndarray
    """``_to_goal``'s time bound per node (s): read only with a deadline (may be empty without)."""
    effort_to_go: np.ndarray
    """``_to_goal``'s effort bound per node (m^2/s, a lower bound on the effort left): labels are ordered by their effort plus
    it (A*; zeros: by effort alone). Not read by an earliest-arrival search."""
    by_time: bool
    """Labels ordered by arrival time instead of effort: the earliest arrival (its "effort" is that time)."""
    tol: float
    """s: a label is dropped when a cheaper one expanded at its node arrived no later than this after it."""
    front: int
    max_labels: int
    cancel: np.ndarray
    """``CancelFlag.flag``: the search stops once ``cancel[0]`` is set."""


# --- a 4-ary min-heap of (effort, label) pairs: labels are many per node, so no decrease-key. Four children a
# node halve the depth of a binary heap, and a hole moves down (or up) instead of swapping pairs: a sweep's
# searches push and pop most of their 0.2-1M labels (a second pop per pop cost 29 % more search time). ---


@njit(cache=True, nogil=True)
def _heap_push(hk, hv, size, key, val):  # type: ignore[no-untyped-def]
    i = size
    while i > 0:
        p = (i - 1) >> 2
        if hk[p] <= key:
            break
        hk[i] = hk[p]
        hv[i] = hv[p]
        i = p
    hk[i] = key
    hv[i] = val
    return size + 1


@njit(cache=True, nogil=True)
def _heap_pop(hk, hv, size):  # type: ignore[no-untyped-def]
    key = hk[0]
    val = hv[0]
    size -= 1
    last_k = hk[size]
    last_v = hv[size]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        end = min(c + 4, size)
        m = c
        mk = hk[c]
        for j in range(c + 1, end):
            if hk[j] < mk:
                m = j
                mk = hk[j]
        if last_k <= mk:
            break
        hk[i] = mk
        hv[i] = hv[m]
        i = m
    hk[i] = last_k
    hv[i] = last_v
    return key, val, size


@njit(cache=True, nogil=True)
def _grow(a, n):  # type: ignore[no-untyped-def]
    out = np.empty(n, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _leg_floor(w, peak, x0, y0, x1, y1):  # type: ignore[no-untyped-def]
    """A lower bound on ``k.feasible_effort`` of a straight leg at any departure and any of the vessel's speeds.

    ``peak`` (grid rows, columns): at each grid node the largest flow component along the leg's heading over every
    snapshot (or the largest flow speed, for any heading). At each of the leg's ``EFFORT_SAMPLES`` samples the flow
    is a convex combination of its grid cell's corners at two snapshots, so its component along the heading is at
    most their largest ``peak``, and ``||v_ground - v_flow||`` is at least the speed less that; the leg takes its
    ground length over the speed."""
    params = w.params
    ggeom = w.ggeom
    nyg, nxg = peak.shape
    dx = x1 - x0
    dy = y1 - y0
    glen = k.ground_length(w, y0, y1, math.sqrt(dx * dx + dy * dy))
    beta = params[k.P_BETA]
    best = np.inf
    for si in range(int(params[k.P_N_SPEEDS])):
        sp = w.dirs[si * k.N_DIRS, 2]
        acc = 0.0
        for s in range(k.EFFORT_SAMPLES):
            t = (s + 0.5) / k.EFFORT_SAMPLES
            i0, j0, _tx, _ty = k._cell(ggeom, nxg, nyg, x0 + t * dx, y0 + t * dy)
            m = max(peak[j0, i0], peak[j0, i0 + 1], peak[j0 + 1, i0], peak[j0 + 1, i0 + 1])
            gap = max(sp - m, 0.0)
            acc += gap * gap if beta == 2.0 else gap**beta
        best = min(best, params[k.P_KAPPA] * acc * (glen / sp) / k.EFFORT_SAMPLES)
    return best


@njit(cache=True, nogil=True, inline="always")
def _leg_to_goal(w, by_effort, top, peak, x0, y0, x1, y1, length):  # type: ignore[no-untyped-def]
    """One leg's cost in ``_to_goal`` (``length`` frame m): ``_leg_floor`` or its seconds at the top speed ``top``."""
    if by_effort:
        return _leg_floor(w, peak, x0, y0, x1, y1)
    return k.ground_length(w, y0, y1, length) / top


@njit(cache=True, nogil=True)
def _to_goal(w, lat, goal, edges, by_effort, peak, along):  # type: ignore[no-untyped-def]
    """A lower bound from each lattice node to the goal on what any route still costs (inf where the goal is out of
    reach): a backward Dijkstra over the search's free edges (and collision cache), shared by every search of a planner.

    ``by_effort`` False: seconds along the shortest free lattice path at the vessel's top speed, the deadline's
    bound on the time left (exact where the fastest route is feasible: a looser one, the straight line over the
    frame's largest scale, let labels that cannot make a deadline crowd out, at a node's front, the ones that could).

    ``by_effort`` True: effort (m^2/s), each edge costed by ``_leg_floor`` with ``along[o]`` its ``peak`` for the edges
    of offset ``o`` and ``peak`` (the largest flow speed) for the goal legs: the search's A* bound. It is
    consistent (an edge's floor is at most its effort at any time), so the first goal label popped is still the
    least effort; it only spares the labels that could not beat it."""
    x0, y0, h, nx, ny, offsets, free, coll_spacing = lat
    goal_x, goal_y, near_goal = goal
    top = 0.0
    for si in range(int(w.params[k.P_N_SPEEDS])):
        top = max(top, w.dirs[si * k.N_DIRS, 2])
    n_off = offsets.shape[0]
    dist = np.full(nx * ny, np.inf)
    hk = np.empty(nx * ny * 4 + 16)
    hv = np.empty(nx * ny * 4 + 16, dtype=np.int64)
    size = 0
    for n in range(nx * ny):
        if near_goal[n]:
            x = x0 + (n % nx) * h
            y = y0 + (n // nx) * h
            dist[n] = _leg_to_goal(w, by_effort, top, peak, x, y, goal_x, goal_y, math.hypot(goal_x - x, goal_y - y))
            if size >= hk.shape[0]:
                hk = _grow(hk, 2 * size)
                hv = _grow(hv, 2 * size)
            size = _heap_push(hk, hv, size, dist[n], n)
    while size > 0:
        d, v, size = _heap_pop(hk, hv, size)
        if d > dist[v]:
            continue
        vi = v % nx
        vj = v // nx
        vx = x0 + vi * h
        vy = y0 + vj * h
        for o in range(n_off):
            ui = vi - offsets[o, 0]
            uj = vj - offsets[o, 1]
            if ui < 0 or uj < 0 or ui >= nx or uj >= ny:
                continue
            u = uj * nx + ui
            if not free[u]:
                continue
            ux = x0 + ui * h
            uy = y0 + uj * h
            length = h * math.sqrt(offsets[o, 0] ** 2 + offsets[o, 1] ** 2)
            du = d + _leg_to_goal(w, by_effort, top, along[o], ux, uy, vx, vy, length)
            if du >= dist[u]:
                continue
            e = u * n_off + o
            if edges[e] == EDGE_UNKNOWN:
                n_samples = max(1, math.ceil(length / coll_spacing))
                edges[e] = EDGE_BLOCKED if k.segment_blocked(w, ux, uy, vx, vy, n_samples) else EDGE_FREE
            if edges[e] == EDGE_BLOCKED:
                continue
            dist[u] = du
            if size >= hk.shape[0]:
                hk = _grow(hk, 2 * size)
                hv = _grow(hv, 2 * size)
            size = _heap_push(hk, hv, size, du, u)
    return dist


@njit(cache=True, nogil=True, inline="always")
def _holds(times, key, t0, duration):  # type: ignore[no-untyped-def]
    """Whether every effort sample of a segment leaving at ``t0`` lasting ``duration`` s lies in ``key``'s interval
    (``_interval``); the sample times as ``segment_cost`` computes them."""
    n = times.shape[0]
    if n == 1:
        return True
    first = t0 + (0.5 / k.EFFORT_SAMPLES) * duration
    last = t0 + ((k.EFFORT_SAMPLES - 0.5) / k.EFFORT_SAMPLES) * duration
    if key == -1:
        return last <= times[0]
    if key == n - 1:
        return first >= times[n - 1]
    return first >= times[key] and last < times[key + 1]


@njit(cache=True, nogil=True, inline="always")
def _interval(times, t0, duration):  # type: ignore[no-untyped-def]
    """Where a segment's effort samples lie: -1 all at or before the first snapshot, ``n - 1`` all at or after the
    last (or one snapshot: n = 1), s all in [T_s, T_s+1); ``_SPLIT`` when they straddle a snapshot."""
    n = times.shape[0]
    if n == 1:
        return 0
    first = t0 + (0.5 / k.EFFORT_SAMPLES) * duration
    last = t0 + ((k.EFFORT_SAMPLES - 0.5) / k.EFFORT_SAMPLES) * duration
    if last <= times[0]:
        return -1
    if first >= times[n - 1]:
        return n - 1
    if first < times[0]:
        return _SPLIT
    lo = k.time_bracket(times, first)[0]  # times[lo] <= first < times[lo + 1]
    return lo if last < times[lo + 1] else _SPLIT


@njit(cache=True, nogil=True, **k.NO_REFCOUNT)
def _edge_effort(w, cache, slot, x0, y0, x1, y1, t0, speed):  # type: ignore[no-untyped-def]
    """``k.feasible_effort`` of a lattice edge at one speed, through ``cache`` (tag, coef): per slot (edge x speed) the
    quadratic of ``k.segment_quadratic`` for the snapshot interval it was last costed in, so each later departure
    in that interval costs a few flops instead of 8 bilinear samples at two snapshots. The slot keeps one interval:
    a search costs an edge at each of a node's labels (4.6 times an edge and interval on the benchmark's field),
    mostly in one interval. The same numbers as the direct integral to rounding (tests/unit/test_sweep_sharing.py),
    the same through-water decisions (near the limit the slot costs directly each time). Empty cache: direct."""
    tag, coef = cache
    if tag.shape[0] == 0:
        return k.feasible_effort(w, x0, y0, x1, y1, t0, speed)
    times = w.gtimes
    n = times.shape[0]
    cur = tag[slot]
    key = (cur >> 2) - 2
    if cur == _EMPTY or not _holds(times, key, t0, coef[slot, 3]):
        dx = x1 - x0
        dy = y1 - y0
        duration = k.ground_length(w, y0, y1, math.sqrt(dx * dx + dy * dy)) / speed
        key = _interval(times, t0, duration)
        if key == _SPLIT:
            return k.feasible_effort(w, x0, y0, x1, y1, t0, speed)
        if key == -1 or key == n - 1:
            sa = 0 if key == -1 else n - 1
            sb = sa
            span = 0.0
        else:
            sa = key
            sb = key + 1
            span = times[key + 1] - times[key]
        a, b, c, hi, lo = k.segment_quadratic(w, x0, y0, x1, y1, speed, duration, sa, sb, span)
        limit = w.params[k.P_MAX_TW2]
        state = _OK
        if limit != k.NO_LIMIT2 and hi > limit * (1.0 - 1e-9):
            state = _INFEASIBLE if lo > limit * (1.0 + 1e-9) else _MIXED
        coef[slot, 0] = a
        coef[slot, 1] = b
        coef[slot, 2] = c
        coef[slot, 3] = duration
        cur = ((key + 2) << 2) | state
        tag[slot] = cur
    state = cur & 3
    if state == _INFEASIBLE:
        return -1.0
    if state == _MIXED:
        return k.feasible_effort(w, x0, y0, x1, y1, t0, speed)
    acc = coef[slot, 0]
    if key >= 0 and key < n - 1:
        w0 = (t0 - times[key]) / (times[key + 1] - times[key])
        acc = acc + w0 * (coef[slot, 1] + w0 * coef[slot, 2])
    return w.params[k.P_KAPPA] * acc * coef[slot, 3] / k.EFFORT_SAMPLES


@njit(cache=True, nogil=True)
def _timed_search(w, lat, goal, edges, q, cache):  # type: ignore[no-untyped-def]
    """Forward search of ``q`` (a ``Query``) on ``lat`` (``LatticeArrays``), each edge at each of the vessel's speeds whose
    through-water need stays within its limit (``k.feasible_effort``); no label arrives after ``deadline``
    (a label is dropped when its time plus ``to_go`` at its node, ``_to_goal``'s time bound's lower bound on the time left,
    passes it).

    Returns (chain of lattice nodes from the entry to the last node before the goal, effort,
    arrival time, labels expanded, labels stored, status); an empty chain when the goal is
    unreachable, or when the search stopped: status ``SEARCH_FULL`` (the label store holds at
    most ``max_labels``: its arrays never grow past it) or ``SEARCH_CANCELLED`` (``cancel[0]`` set).
    ``edges`` (n_nodes * n_offsets,) caches each edge's collision test, ``cache`` its efforts (``_edge_effort``;
    slot ``edge * n_speeds + speed``). The chain's leg speeds (indices into
    the vessel's speeds, entry leg first, goal leg last) come as the seventh value.
    """
    x0, y0, h, nx, ny, offsets, free, coll_spacing = lat
    goal_x, goal_y, near_goal = goal
    sx, sy, t_dep, deadline, to_go, floor, by_time, tol, front, max_labels, cancel = q
    n_speeds = int(w.params[k.P_N_SPEEDS])
    bounded = deadline < np.inf
    n_nodes = nx * ny
    n_off = offsets.shape[0]
    earliest = np.full(n_nodes, np.inf)  # arrival time of the latest-expanded (i.e. earliest useful) label
    count = np.zeros(n_nodes, dtype=np.int64)  # labels expanded per node (at most ``front``)
    # Per node the cheapest and the earliest label pushed (effort and time: the two ends of its pending labels'
    # front): a new label that one of them matches in effort and time would be dropped when popped, so it is
    # not pushed (a third of the pushes, and of the pops that dropped them, on the launch benchmark).
    pend_e = np.full(n_nodes, np.inf)
    pend_t = np.full(n_nodes, np.inf)
    early_e = np.full(n_nodes, np.inf)
    early_t = np.full(n_nodes, np.inf)
    # Seconds each offset's edge takes from each row at each speed: the ground_length and the division each
    # relaxation used to compute.
    lengths = np.empty(n_off)
    secs_of = np.empty((ny, n_off, n_speeds))
    for o in range(n_off):
        lengths[o] = h * math.sqrt(offsets[o, 0] ** 2 + offsets[o, 1] ** 2)
        for j in range(ny):
            glen = k.ground_length(w, y0 + j * h, y0 + (j + offsets[o, 1]) * h, lengths[o])
            for si in range(n_speeds):
                secs_of[j, o, si] = glen / w.dirs[si * k.N_DIRS, 2]
    cap = min(1 << 16, max_labels)
    l_node = np.empty(cap, dtype=np.int64)
    l_time = np.empty(cap)
    l_eff = np.empty(cap)
    l_parent = np.empty(cap, dtype=np.int64)
    l_speed = np.empty(cap, dtype=np.int64)
    hcap = min(1 << 18, max_labels)
    hk = np.empty(hcap)
    hv = np.empty(hcap, dtype=np.int64)
    size = 0
    n_labels = 0
    # Entry legs: every free node within 2 cells reachable by a straight collision-free leg.
    ci = round((sx - x0) / h)
    cj = round((sy - y0) / h)
    for j in range(max(0, cj - 2), min(ny, cj + 3)):
        for i in range(max(0, ci - 2), min(nx, ci + 3)):
            n = j * nx + i
            if not free[n]:
                continue
            x = x0 + i * h
            y = y0 + j * h
            length = math.hypot(x - sx, y - sy)
            if k.segment_blocked(w, sx, sy, x, y, max(1, math.ceil(length / coll_spacing))):
                continue
            glen = k.ground_length(w, sy, y, length)
            for si in range(n_speeds):
                sp = w.dirs[si * k.N_DIRS, 2]
                tx = t_dep + glen / sp
                if bounded and tx + to_go[n] > deadline:
                    continue
                ex = k.feasible_effort(w, sx, sy, x, y, t_dep, sp)
                if ex < 0.0:
                    continue
                if n_labels >= max_labels:
                    return np.empty(0, dtype=np.int64), np.inf, np.inf, 0, n_labels, SEARCH_FULL, np.empty(0, dtype=np.int64)
                if n_labels >= l_node.shape[0]:
                    l_node = _grow(l_node, min(2 * n_labels, max_labels))
                    l_time = _grow(l_time, min(2 * n_labels, max_labels))
                    l_eff = _grow(l_eff, min(2 * n_labels, max_labels))
                    l_parent = _grow(l_parent, min(2 * n_labels, max_labels))
                    l_speed = _grow(l_speed, min(2 * n_labels, max_labels))
                l_node[n_labels] = n
                l_time[n_labels] = tx
                l_eff[n_labels] = ex
                l_parent[n_labels] = -1
                l_speed[n_labels] = si
                if size >= hk.shape[0]:
                    hk = _grow(hk, min(2 * size, max_labels))
                    hv = _grow(hv, min(2 * size, max_labels))
                size = _heap_push(hk, hv, size, tx - t_dep if by_time else ex + floor[n], n_labels)
                n_labels += 1
    expanded = 0
    while size > 0:
        key, lab, size = _heap_pop(hk, hv, size)
        u = l_node[lab]
        tu = l_time[lab]
        d = key if by_time else l_eff[lab]
        if u < 0:  # a goal label: the cheapest way to the goal
            chain_len = 0
            p = l_parent[lab]
            while p >= 0:
                chain_len += 1
                p = l_parent[p]
            chain = np.empty(chain_len, dtype=np.int64)
            legs = np.empty(chain_len + 1, dtype=np.int64)
            legs[chain_len] = l_speed[lab]
            p = l_parent[lab]
            for m in range(chain_len - 1, -1, -1):
                chain[m] = l_node[p]
                legs[m] = l_speed[p]
                p = l_parent[p]
            return chain, d, tu, expanded, n_labels, SEARCH_DONE, legs
        if tu >= earliest[u] - tol or count[u] >= front:
            continue  # a cheaper label here was expanded, arriving about as early or earlier
        earliest[u] = tu
        count[u] += 1
        expanded += 1
        if expanded % CANCEL_EVERY == 0 and cancel[0]:
            return np.empty(0, dtype=np.int64), np.inf, np.inf, expanded, n_labels, SEARCH_CANCELLED, np.empty(0, dtype=np.int64)
        if n_labels + (n_off + 1) * n_speeds > max_labels:
            return np.empty(0, dtype=np.int64), np.inf, np.inf, expanded, n_labels, SEARCH_FULL, np.empty(0, dtype=np.int64)
        if n_labels + (n_off + 1) * n_speeds >= l_node.shape[0]:
            l_node = _grow(l_node, min(2 * l_node.shape[0], max_labels))
            l_time = _grow(l_time, min(2 * l_time.shape[0], max_labels))
            l_eff = _grow(l_eff, min(2 * l_eff.shape[0], max_labels))
            l_parent = _grow(l_parent, min(2 * l_parent.shape[0], max_labels))
            l_speed = _grow(l_speed, min(2 * l_speed.shape[0], max_labels))
        if size + (n_off + 1) * n_speeds >= hk.shape[0]:
            hk = _grow(hk, min(2 * hk.shape[0], max_labels))
            hv = _grow(hv, min(2 * hv.shape[0], max_labels))
        ui = u % nx
        uj = u // nx
        ux = x0 + ui * h
        uy = y0 + uj * h
        if near_goal[u]:
            glen = k.ground_length(w, uy, goal_y, math.hypot(goal_x - ux, goal_y - uy))
            for si in range(n_speeds):
                sp = w.dirs[si * k.N_DIRS, 2]
                tg = tu + glen / sp
                if tg > deadline:
                    continue
                eg = k.feasible_effort(w, ux, uy, goal_x, goal_y, tu, sp)
                if eg < 0.0:
                    continue
                l_node[n_labels] = -1
                l_time[n_labels] = tg
                l_eff[n_labels] = d + eg
                l_parent[n_labels] = lab
                l_speed[n_labels] = si
                size = _heap_push(hk, hv, size, tg - t_dep if by_time else d + eg, n_labels)
                n_labels += 1
        for o in range(n_off):
            vi = ui + offsets[o, 0]
            vj = uj + offsets[o, 1]
            if vi < 0 or vj < 0 or vi >= nx or vj >= ny:
                continue
            v = vj * nx + vi
            if not free[v]:
                continue
            vy = y0 + vj * h
            left = to_go[v] if bounded else 0.0
            for si in range(n_speeds):
                sp = w.dirs[si * k.N_DIRS, 2]
                tv = tu + secs_of[uj, o, si]
                if tv >= earliest[v] - tol or count[v] >= front:
                    continue
                if bounded and tv + left > deadline:
                    continue
                e = u * n_off + o
                if edges[e] == EDGE_UNKNOWN:
                    vx = x0 + vi * h
                    n_samples = max(1, math.ceil(lengths[o] / coll_spacing))
                    edges[e] = EDGE_BLOCKED if k.segment_blocked(w, ux, uy, vx, vy, n_samples) else EDGE_FREE
                if edges[e] == EDGE_BLOCKED:
                    break
                ev = _edge_effort(w, cache, e * n_speeds + si, ux, uy, x0 + vi * h, vy, tu, sp)
                if ev < 0.0:
                    continue
                c = tv - t_dep if by_time else d + ev
                if (c >= pend_e[v] and tv >= pend_t[v] - tol) or (c >= early_e[v] and tv >= early_t[v] - tol):
                    continue  # a pending label here is cheaper and about as early
                if c < pend_e[v]:
                    pend_e[v] = c
                    pend_t[v] = tv
                if tv < early_t[v]:
                    early_e[v] = c
                    early_t[v] = tv
                l_node[n_labels] = v
                l_time[n_labels] = tv
                l_eff[n_labels] = c
                l_parent[n_labels] = lab
                l_speed[n_labels] = si
                size = _heap_push(hk, hv, size, c if by_time else c + floor[v], n_labels)
                n_labels += 1
    return np.empty(0, dtype=np.int64), np.inf, np.inf, expanded, n_labels, SEARCH_DONE, np.empty(0, dtype=np.int64)


@dataclass(frozen=True)
class TimedConfig:
    """Lattice as the static planner's; ``time_tolerance`` in lattice-cell crossing times (0: a full
    Pareto search), at most ``front`` labels expanded per node (the cheapest); at most ``max_labels``
    labels stored by one search (``LABEL_BYTES`` each: 6M is 240 MB), past which it stops with an error; every
    search of one planner shares its edge-effort cache, at most ``effort_cache_bytes``."""

    cell_fraction: float = 1.0 / 6.0
    reach: int = 3
    time_tolerance: float = 0.2
    front: int = 6
    max_labels: int = 6_000_000
    effort_cache_bytes: int = 256_000_000
    """Bound on the edge-effort cache (``CACHE_SLOT_BYTES`` a slot, one per edge and speed, memory touched only as
    slots fill): past it, or on fields it does not fit (vortices, beta other than 2), efforts are computed directly."""

    @property
    def lattice_config(self) -> PlannerConfig:
        """The static planner's lattice rule at this cell fraction and reach (``choose_lattice``)."""
        return PlannerConfig(cell_fraction=self.cell_fraction, reach=self.reach)


class TimedPlanner:
    """Minimum-effort routes through a time-varying field for given departures; build once, query many starts."""

    def __init__(self, world: World, config: TimedConfig | None = None) -> None:
        self.world = world
        self.config = config or TimedConfig()
        b = world.bounds
        self.cell, self.lattice = choose_lattice(world, self.config.lattice_config)
        """Frame m between nodes (the static planner's for the same field and step), and the lattice as answers report it."""
        self.nx, self.ny = self.lattice.nx, self.lattice.ny
        h = self.cell
        self.offsets = lattice_offsets(self.config.reach)
        gx, gy = np.meshgrid(b.x_min + np.arange(self.nx) * h, b.y_min + np.arange(self.ny) * h)
        nodes = np.column_stack([gx.ravel(), gy.ravel()])
        free = ~world.obstacles.is_blocked(nodes) & b.contains(nodes)
        goal = np.asarray(world.goal, dtype=np.float64)
        near = free & (np.hypot(*(nodes - goal).T) <= 2 * h)
        for n in np.flatnonzero(near):
            near[n] = not world.segment_blocked(nodes[n], goal)
        self.arrays = LatticeArrays(b.x_min, b.y_min, h, self.nx, self.ny, self.offsets, free, world.collision_spacing)
        self.goal_links = GoalLinks(float(goal[0]), float(goal[1]), near)
        self.edges = np.zeros(len(nodes) * len(self.offsets), dtype=np.int8)
        """Each edge's collision test, made on first use and kept for every later search."""
        self.last_expanded = 0
        self.last_stored = 0
        self._to_go: FloatArray | None = None
        self._floor: FloatArray | None = None
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (to a sweep's workers) without the effort cache: each process fills its own."""
        return {**self.__dict__, "_cache": None}

    def effort_cache(self) -> tuple[np.ndarray, np.ndarray]:
        """(key, coefficients) per slot (``_edge_effort``), shared by every search of this planner (its departures and
        starts, in this process; not by threads at once). Allocated lazily with ``np.zeros``/``np.empty``, so only the
        pages of the slots filled are resident; empty where it does not apply or would pass ``effort_cache_bytes``."""
        if self._cache is None:
            a = self.world.arrays
            slots = len(self.edges) * int(a.params[k.P_N_SPEEDS])
            fits = a.vort.shape[0] == 0 and a.grid.shape[2] > 1 and a.grid.shape[3] > 1 and a.params[k.P_BETA] == 2.0
            if fits and slots * CACHE_SLOT_BYTES <= self.config.effort_cache_bytes:
                self._cache = (np.zeros(slots, dtype=np.int32), np.empty((slots, 4)))
            else:
                self._cache = _NO_CACHE
        return self._cache

    def effort_to_go(self) -> FloatArray:
        """``_to_goal``'s effort bound per node (m^2/s), computed on the first search and shared by every later one (all
        departures and starts: work a sweep shares); zeros (no heuristic: plain effort order) on analytic fields,
        whose flow has no grid to bound it on."""
        if self._floor is None:
            a = self.world.arrays
            if a.vort.shape[0] == 0 and a.grid.shape[2] > 1 and a.grid.shape[3] > 1:
                u, v = a.grid[:, 0], a.grid[:, 1]  # (snapshots, rows, columns)
                peak = np.sqrt(u**2 + v**2).max(axis=0)
                off = self.arrays.offsets.astype(np.float64)
                heading = off / np.hypot(off[:, 0], off[:, 1])[:, None]  # the frame is conformal: its directions are true
                along = np.stack([(hx * u + hy * v).max(axis=0) for hx, hy in heading])
                self._floor = _to_goal(a, self.arrays, self.goal_links, self.edges, True, peak, np.ascontiguousarray(along))
            else:
                self._floor = np.zeros(self.nx * self.ny)
        return self._floor

    def time_to_go(self) -> FloatArray:
        """``_to_goal``'s time bound per node (s), computed on the first deadline and shared by every later search."""
        if self._to_go is None:
            none = np.zeros((1, 1))  # no flow bound: the time bound reads none
            self._to_go = _to_goal(self.world.arrays, self.arrays, self.goal_links, self.edges, False, none, none[None])
        return self._to_go

    def route(
        self, start: FloatArray, departure: float, cancel: CancelFlag | None = None, arrive_by: float | None = None
    ) -> PathResult:
        """The minimum-effort route from ``start`` (2,) m leaving at ``departure`` s (resolved by the caller: a request's,
        a scenario's or the field's first time),
        arriving no later than ``arrive_by`` s when given (a bound inside the search, not a filter on its answer);
        each leg at the vessel's speed that costs least within its through-water limit. Without a route,
        ``extra["reason"]`` says why when it is the limit or the deadline (with the earliest feasible arrival).

        Raises ``Cancelled`` once ``cancel`` is set, and ``InvalidInput`` (``vessel.step_length``) when the
        search would store more than ``max_labels`` labels."""
        start = np.asarray(start, dtype=np.float64)
        w = self.world
        t0 = w.check_departure(departure)
        geographic = is_geographic(w)
        s = (float(start[0]), float(start[1]))
        if w.ground_lengths(np.vstack([start, w.goal]))[0] <= w.radius:
            return PathResult(s, True, 0, 0.0, 0.0, 0.0, start[None].copy(), 1.0, self._extra(), departure=t0, geographic=geographic)
        b = w.bounds
        deadline = math.inf if arrive_by is None else float(arrive_by)
        chain, effort, arrival, legs = self._search(s, t0, cancel, deadline, False)
        if len(chain) == 0:
            reason = self._no_route_reason(s, t0, cancel, arrive_by)
            extra = self._extra() if reason is None else {**self._extra(), "reason": reason}
            return PathResult(
                s, False, 0, 0.0, 0.0, 0.0, start[None].copy(), None, extra, departure=t0, geographic=geographic, arrive_by=arrive_by
            )
        nodes = np.column_stack([b.x_min + (chain % self.nx) * self.cell, b.y_min + (chain // self.nx) * self.cell])
        points = np.vstack([start, nodes, np.asarray(w.goal, dtype=np.float64)])
        seg = w.ground_lengths(points)
        points = points[np.concatenate([[True], seg > 0])]
        speeds = None if len(w.vessel.speed_set) == 1 else np.asarray(w.vessel.speed_set)[legs[seg > 0]]
        duration = float(arrival - t0)
        legs = w.legs(points, t0, speeds)
        return PathResult(
            start=s,
            reached=True,
            steps=len(points) - 1,
            effort=float(effort),
            time=duration,
            distance=float(seg.sum()),
            points=points,
            effort_ratio=1.0,
            extra=self._extra(),
            departure=t0,
            beyond_data_s=w.beyond_data(t0, duration),
            geographic=geographic,
            leg_speeds=speeds,
            arrive_by=arrive_by,
            max_through_water_speed=legs.max_need,
            legs=legs,
        )

    def _extra(self) -> dict[str, Any]:
        return {"lattice": self.lattice.to_dict()}

    def _search(self, s: tuple[float, float], t0: float, cancel: CancelFlag | None, deadline: float, by_time: bool) -> tuple[Any, ...]:
        """(chain, effort, arrival, legs) of one search; a cancelled search raises ``Cancelled``, a full
        label store ``InvalidInput`` naming the step (the counts stay in ``last_expanded`` / ``last_stored``)."""
        w = self.world
        c = self.config
        to_go = self.time_to_go() if deadline < math.inf else _NO_BOUND
        tol = c.time_tolerance * self.cell / w.vessel.speed
        floor = _NO_BOUND if by_time else self.effort_to_go()
        query = Query(s[0], s[1], t0, deadline, to_go, floor, by_time, tol, c.front, c.max_labels, (cancel or CancelFlag()).flag)
        chain, effort, arrival, expanded, stored, status, legs = _timed_search(
            w.arrays, self.arrays, self.goal_links, self.edges, query, self.effort_cache()
        )
        self.last_expanded = int(expanded)
        self.last_stored = int(stored)
        if status == SEARCH_CANCELLED:
            raise Cancelled("the route search was cancelled")
        if status == SEARCH_FULL:
            raise InvalidInput(
                "vessel.step_length",
                f"the time-dependent search stopped at its bound of {self.config.max_labels} labels "
                f"({self.config.max_labels * LABEL_BYTES / 1e6:.0f} MB) on a {self.nx} x {self.ny} lattice; "
                "use a longer step (a coarser lattice) or strategy static",
            )
        return chain, effort, arrival, legs

    def earliest_arrival(self, start: FloatArray, departure: float, cancel: CancelFlag | None = None) -> float | None:
        """The earliest time (s) a route from ``start`` leaving at ``departure`` can reach the goal within the
        through-water limit (a search ordered by arrival time); None when no route exists at all."""
        start = np.asarray(start, dtype=np.float64)
        t0 = self.world.check_departure(departure)
        chain, _, arrival, *_ = self._search((float(start[0]), float(start[1])), t0, cancel, math.inf, True)
        return None if len(chain) == 0 else float(arrival)

    def _no_route_reason(self, s: tuple[float, float], t0: float, cancel: CancelFlag | None, arrive_by: float | None) -> str | None:
        """Why no route was found: the deadline (with the earliest feasible arrival) or the through-water limit."""
        if arrive_by is not None:
            earliest = self.earliest_arrival(np.asarray(s), t0, cancel)
            if earliest is not None:
                when = format_time(earliest, is_geographic(self.world))
                unit = "" if isinstance(when, str) else " s"
                return f"arrive_by cannot be met: the earliest feasible arrival is {when}{unit}"
        return limit_reason(self.world)

    def routes(
        self, starts: FloatArray, departure: float, cancel: CancelFlag | None = None, arrive_by: float | None = None
    ) -> list[PathResult]:
        """One search per start (a forward search from each; the lattice and edge tests are shared)."""
        return [self.route(s, departure, cancel, arrive_by) for s in np.atleast_2d(starts)]


def check_window(window: tuple[float, float] | None) -> tuple[float, float] | None:
    """A departure window [start, end] s with start <= end, both finite."""
    if window is None:
        return None
    lo, hi = float(window[0]), float(window[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
        raise InvalidInput("departure_window", "must be [start, end] with start <= end")
    return lo, hi
