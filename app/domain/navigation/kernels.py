"""Compiled (numba) kernels for the hot loops: flow sampling, effort, collisions, one step.

Every kernel takes the world as ONE named structure ``w`` (``World.arrays``, a
``WorldArrays`` NamedTuple) so that the environment, the learners and the planners share one
implementation of SPEC section 1:

- ``w.vort`` (m, 6): [x, y, 1/delta^2, gamma/(2 pi), drift_u, drift_v] per Lamb vortex (m may
  be 0); at time t a vortex is centred at (x + drift_u t, y + drift_v t);
- ``w.grid`` (T, 2, ny, nx): u/v snapshots of a gridded field, land as 0 (shape (1, 2, 1, 1)
  when absent) at the increasing ``w.gtimes`` (T,) s; linear in time between snapshots and
  clamped to the first/last outside them;
- ``w.ggeom``: [x0, y0, dx, dy] of that grid, or, when its rows are uneven (a geographic field's
  native latitude rows), [x0, y0, dx, 0, b0, db, nb, y_0 .. y_ny-1, j_0 .. j_nb-1]: the rows'
  northings and, for buckets ``db`` m tall from ``b0``, the last row at or below each bucket's
  start (``GriddedField.kernel_geometry``);
- ``w.obst`` (ny, nx) bool and ``w.ogeom`` (3,) [x0, y0, cell]: the obstacle raster;
- ``w.params`` (P_COUNT,): the scalars indexed by the ``P_*`` constants below;
- ``w.dirs`` (n_actions, 3): the action table, [cos theta, sin theta, ground speed m/s] per action
  (``Vessel.actions``: heading ``a % 16`` at the ``a // 16``-th speed; 16 rows with one speed);
- ``w.params[P_KY0:]``: [y0, dy, k...] after the scalars: the frame's scale factor ``k(y)``
  (frame metres per ground metre) every ``dy`` m of northing from ``y0``; ``[0, 1, 1.0]`` on
  metric fields. Steps, goal distances and durations are ground metres (``scale_at``,
  ``ground_length``). It rides in ``params`` because a larger ``w`` slowed every kernel call
  by ~13 % (measured: two more arrays in ``WorldArrays``, nothing else changed).

Times are absolute field seconds (``P_T0`` is the field's first time, the default departure);
a step taken at step index ``t`` of an episode that departed at ``t0`` starts at
``t0 + t * dt``.

Speed: the kernels that allocate nothing are compiled without numba's reference counting
(``NO_REFCOUNT``). Each array a compiled function takes out of ``w`` (or receives) is otherwise
an atomic incref/decref pair that numba's pruning removes only in straight-line code; in the
step's loops they were over half of its time. A vortex's ``expm1`` is computed inline
(``expm1_neg``), so its terms overlap instead of waiting on a libm call.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

P_XMIN, P_XMAX, P_YMIN, P_YMAX = 0, 1, 2, 3
P_GX, P_GY, P_GOAL_RADIUS = 4, 5, 6
P_SPEED, P_STEP, P_KAPPA, P_BETA = 7, 8, 9, 10
P_VFM, P_MAX_STEPS, P_LAMBDA, P_COLLISION_SAMPLES = 11, 12, 13, 14
P_T0 = 15
P_MAX_TW2, P_N_SPEEDS = 16, 17  # the through-water limit squared ((m/s)^2; NO_LIMIT2 without one), speeds to choose from
P_COUNT = 18
P_KY0, P_KDY, P_KTABLE = 18, 19, 20  # the k(y) table's origin, spacing and first entry, after the scalars
NO_LIMIT2 = 1e300

# numba's (private) option for compiling without reference counting; kernels that allocate nothing use it.
NO_REFCOUNT: dict[str, Any] = {"_nrt": False}

EXPM1_SATURATED = 40.0  # expm1(-a) == -1.0 exactly for a >= this (a vortex's far field)
EFFORT_SAMPLES = 8  # midpoint rule along every segment (SPEC 1: at least 8)

REWARD_ENERGY = 0
REWARD_LAN = 1

# Lan et al. constants (paper Table I, SPEC 1).
LAN_R_TER = 100.0
LAN_R_OBS = -100.0
LAN_LAMBDA_DIS = 5.0
LAN_LAMBDA_C = 1.0
LAN_SIGMA = 0.1


# expm1(-a) of a Lamb vortex, compiled inline: the libm call was half of an env step. Cody-Waite
# reduction a = k ln2 - r, |r| <= ln2/2, then expm1(-a) = 2^-k expm1(r) + (2^-k - 1) (fdlibm's
# identity) with expm1(r) from its Taylor series to r^13; within 1 ulp of libm over [0, 40].
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_POW2_NEG = 2.0 ** -np.arange(64.0)
_C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10, _C11, _C12, _C13 = (1.0 / math.factorial(n) for n in range(2, 14))


@njit(cache=True, nogil=True, fastmath={"contract"})
def expm1_neg(a):  # type: ignore[no-untyped-def]
    """``expm1(-a)`` for ``0 <= a < EXPM1_SATURATED``; only FMA contraction, as reassociation would undo the reduction.

    The polynomial is evaluated by Estrin's scheme: a short dependency chain, so the vortices' terms overlap.
    """
    kk = int(a * _INV_LN2 + 0.5)
    kf = float(kk)
    r = (kf * _LN2_HI - a) + kf * _LN2_LO
    r2 = r * r
    r4 = r2 * r2
    s0 = (_C2 + _C3 * r) + (_C4 + _C5 * r) * r2
    s1 = (_C6 + _C7 * r) + (_C8 + _C9 * r) * r2
    s2 = (_C10 + _C11 * r) + (_C12 + _C13 * r) * r2
    p = s0 + r4 * (s1 + r4 * s2)
    scale = _POW2_NEG[kk]
    return scale * (r + r2 * p) + (scale - 1.0)


@njit(cache=True, nogil=True, inline="always")
def time_bracket(times, t):  # type: ignore[no-untyped-def]
    """(i, w): the flow at ``t`` is ``(1 - w) * snapshot[i] + w * snapshot[i + 1]`` (w = 0: snapshot i only)."""
    n = times.shape[0]
    if n == 1 or t <= times[0]:
        return 0, 0.0
    if t >= times[n - 1]:
        return n - 1, 0.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if times[mid] <= t:
            lo = mid
        else:
            hi = mid
    return lo, (t - times[lo]) / (times[lo + 1] - times[lo])


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _cell(ggeom, nx, ny, x, y):  # type: ignore[no-untyped-def]
    """(i0, j0, tx, ty): the grid cell of (x, y) and the fractions across it, clamped to the grid's edge.

    Uneven rows (``ggeom[3] == 0``: the data's own latitude rows, so sampling is bilinear on the
    native grid, no resampled copy) are found through the buckets: no bucket is taller than the
    closest two rows, so a point's row is its bucket's row or the next (bisection doubled the cost
    of sampling)."""
    fx = min(max((x - ggeom[0]) / ggeom[2], 0.0), nx - 1.0)
    i0 = min(int(fx), nx - 2)
    if ggeom[3] > 0.0:
        fy = min(max((y - ggeom[1]) / ggeom[3], 0.0), ny - 1.0)
        j0 = min(int(fy), ny - 2)
        return i0, j0, fx - i0, fy - j0
    if y <= ggeom[7]:
        return i0, 0, fx - i0, 0.0
    if y >= ggeom[6 + ny]:
        return i0, ny - 2, fx - i0, 1.0
    b = min(int((y - ggeom[4]) / ggeom[5]), int(ggeom[6]) - 1)
    j = int(ggeom[7 + ny + b])
    if j < ny - 2 and ggeom[8 + j] <= y:
        j += 1
    return i0, j, fx - i0, (y - ggeom[7 + j]) / (ggeom[8 + j] - ggeom[7 + j])


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _bilinear(grid, s, i0, j0, tx, ty):  # type: ignore[no-untyped-def]
    """u/v of snapshot ``s`` in cell (i0, j0) at fractions (tx, ty) (``_cell``)."""
    w00 = (1.0 - tx) * (1.0 - ty)
    w10 = tx * (1.0 - ty)
    w01 = (1.0 - tx) * ty
    w11 = tx * ty
    g = grid[s]
    u = g[0, j0, i0] * w00 + g[0, j0, i0 + 1] * w10 + g[0, j0 + 1, i0] * w01 + g[0, j0 + 1, i0 + 1] * w11
    v = g[1, j0, i0] * w00 + g[1, j0, i0 + 1] * w10 + g[1, j0 + 1, i0] * w01 + g[1, j0 + 1, i0 + 1] * w11
    return u, v


@njit(cache=True, nogil=True, inline="always")
def next_bracket(times, s, t):  # type: ignore[no-untyped-def]
    """``time_bracket(times, t)`` given ``s``, the bracket of an earlier time: a segment's samples walk forward
    from their first one's (a search per sample was a sixth of a planner edge's cost)."""
    n = times.shape[0]
    if n == 1 or t <= times[0]:
        return 0, 0.0
    if t >= times[n - 1]:
        return n - 1, 0.0
    while times[s + 1] <= t:
        s += 1
    return s, (t - times[s]) / (times[s + 1] - times[s])


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def flow_in(w, x, y, t, s, wt):  # type: ignore[no-untyped-def]
    """Flow velocity (u, v) m/s at one point and time ``t`` s, whose snapshot bracket is (s, wt) (``time_bracket``)."""
    u = 0.0
    v = 0.0
    vort = w.vort
    for i in range(vort.shape[0]):
        dx = x - (vort[i, 0] + vort[i, 4] * t)
        dy = y - (vort[i, 1] + vort[i, 5] * t)
        r2 = dx * dx + dy * dy
        if r2 > 0.0:
            a = r2 * vort[i, 2]
            e = expm1_neg(a) if a < EXPM1_SATURATED else -1.0
            f = -vort[i, 3] * e / r2
            u -= f * dy
            v += f * dx
    grid = w.grid
    if grid.shape[2] > 1 and grid.shape[3] > 1:
        i0, j0, tx, ty = _cell(w.ggeom, grid.shape[3], grid.shape[2], x, y)
        gu, gv = _bilinear(grid, s, i0, j0, tx, ty)
        if wt > 0.0:
            hu, hv = _bilinear(grid, s + 1, i0, j0, tx, ty)
            gu = gu + wt * (hu - gu)
            gv = gv + wt * (hv - gv)
        u += gu
        v += gv
    return u, v


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def flow_at(w, x, y, t):  # type: ignore[no-untyped-def]
    """Flow velocity (u, v) m/s at one point and time ``t`` s."""
    s, wt = time_bracket(w.gtimes, t)
    return flow_in(w, x, y, t, s, wt)


@njit(cache=True, nogil=True, inline="always")
def scale_at(params, y):  # type: ignore[no-untyped-def]
    """``k(y)``: linear in the table, clamped to its ends; a one-entry table is that constant."""
    n = params.shape[0] - P_KTABLE
    if n == 1:
        return params[P_KTABLE]
    f = min(max((y - params[P_KY0]) / params[P_KDY], 0.0), n - 1.0)
    i = min(int(f), n - 2)
    return params[P_KTABLE + i] + (f - i) * (params[P_KTABLE + i + 1] - params[P_KTABLE + i])


@njit(cache=True, nogil=True, inline="always")
def ground_length(w, y0, y1, length):  # type: ignore[no-untyped-def]
    """Ground metres of a frame segment ``length`` m long from northing ``y0`` to ``y1``: the midpoint rule over ``1 / k``."""
    params = w.params
    if params.shape[0] == P_KTABLE + 1:
        return length / params[P_KTABLE]
    acc = 0.0
    for i in range(EFFORT_SAMPLES):
        acc += 1.0 / scale_at(params, y0 + (i + 0.5) / EFFORT_SAMPLES * (y1 - y0))
    return length * acc / EFFORT_SAMPLES


@njit(cache=True, nogil=True, inline="always")
def point_blocked(w, x, y):  # type: ignore[no-untyped-def]
    """Outside the workspace or in a blocked raster cell."""
    params = w.params
    obst = w.obst
    ogeom = w.ogeom
    if x < params[P_XMIN] or x > params[P_XMAX] or y < params[P_YMIN] or y > params[P_YMAX]:
        return True
    i = int((x - ogeom[0]) / ogeom[2])
    j = int((y - ogeom[1]) / ogeom[2])
    i = min(max(i, 0), obst.shape[1] - 1)
    j = min(max(j, 0), obst.shape[0] - 1)
    return obst[j, i]


@njit(cache=True, nogil=True, **NO_REFCOUNT)
def segment_blocked(w, x0, y0, x1, y1, n_samples):  # type: ignore[no-untyped-def]
    """Whether any of ``n_samples`` evenly spaced points after (x0, y0) up to (x1, y1) is blocked."""
    for k in range(1, n_samples + 1):
        t = k / n_samples
        if point_blocked(w, x0 + t * (x1 - x0), y0 + t * (y1 - y0)):
            return True
    return False


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def segment_cost(w, x0, y0, x1, y1, t0, speed):  # type: ignore[no-untyped-def]
    """(effort, peak): ``kappa * integral ||v_still||^beta dt`` along a straight segment at ground ``speed``
    leaving at ``t0`` s, and the largest ``||v_still||^2`` among its samples (the through-water need, squared).

    Midpoint rule with ``EFFORT_SAMPLES`` samples, each at its own time; ``v_net`` has the
    speed along the segment (the frame's direction is the true heading: it is conformal) and the
    segment takes its ground length over the speed.
    """
    params = w.params
    dx = x1 - x0
    dy = y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    if length == 0.0:
        return 0.0, 0.0
    beta = params[P_BETA]
    hx = dx / length * speed
    hy = dy / length * speed
    acc = 0.0
    peak = 0.0
    duration = ground_length(w, y0, y1, length) / speed
    s, wt = time_bracket(w.gtimes, t0)
    for k in range(EFFORT_SAMPLES):
        t = (k + 0.5) / EFFORT_SAMPLES
        s, wt = next_bracket(w.gtimes, s, t0 + t * duration)
        u, v = flow_in(w, x0 + t * dx, y0 + t * dy, t0 + t * duration, s, wt)
        sx = hx - u
        sy = hy - v
        n2 = sx * sx + sy * sy
        peak = max(peak, n2)
        acc += n2 if beta == 2.0 else n2 ** (0.5 * beta)
    return params[P_KAPPA] * acc * duration / EFFORT_SAMPLES, peak


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def segment_effort_at(w, x0, y0, x1, y1, t0, speed):  # type: ignore[no-untyped-def]
    """``segment_cost``'s effort alone. Its own loop, not a call of ``segment_cost``: the peak's reduction
    beside the sum changes how the compiler reassociates the sum, and the efforts of a vessel without
    a through-water limit stay bit for bit as they were before the limit existed (tests pin them)."""
    params = w.params
    dx = x1 - x0
    dy = y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    if length == 0.0:
        return 0.0
    beta = params[P_BETA]
    hx = dx / length * speed
    hy = dy / length * speed
    acc = 0.0
    duration = ground_length(w, y0, y1, length) / speed
    s, wt = time_bracket(w.gtimes, t0)
    for k in range(EFFORT_SAMPLES):
        t = (k + 0.5) / EFFORT_SAMPLES
        s, wt = next_bracket(w.gtimes, s, t0 + t * duration)
        u, v = flow_in(w, x0 + t * dx, y0 + t * dy, t0 + t * duration, s, wt)
        sx = hx - u
        sy = hy - v
        n2 = sx * sx + sy * sy
        acc += n2 if beta == 2.0 else n2 ** (0.5 * beta)
    return params[P_KAPPA] * acc * duration / EFFORT_SAMPLES


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def segment_effort(w, x0, y0, x1, y1, t0):  # type: ignore[no-untyped-def]
    """``segment_effort_at`` the vessel's ``speed``."""
    return segment_effort_at(w, x0, y0, x1, y1, t0, w.params[P_SPEED])


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def feasible_effort(w, x0, y0, x1, y1, t0, speed):  # type: ignore[no-untyped-def]
    """The segment's effort at ground ``speed``, or -1.0 when a sample needs more than the through-water limit."""
    if w.params[P_MAX_TW2] == NO_LIMIT2:
        return segment_effort_at(w, x0, y0, x1, y1, t0, speed)
    effort, peak = segment_cost(w, x0, y0, x1, y1, t0, speed)
    return effort if peak <= w.params[P_MAX_TW2] else -1.0


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def segment_quadratic(w, x0, y0, x1, y1, speed, duration, sa, sb, span):  # type: ignore[no-untyped-def]
    """``segment_cost``'s integrand on a gridded field (no vortices, beta 2) as a quadratic in the departure,
    for departures whose samples all lie between snapshots ``sa`` and ``sb`` (``span`` s apart; ``sa == sb``,
    ``span`` 0: a constant snapshot, before or after the data). With ``w0`` the departure's fraction of the
    interval, the sum of ``||v_still||^2`` over the samples is ``a + w0 * (b + w0 * c)``: the flow at a sample
    is ``A + (w0 + c_k) (B - A)``, A and B the snapshots' bilinear values there, c_k its offset in the interval.

    Returns (a, b, c, hi, lo): ``hi`` bounds every sample's ``||v_still||^2`` from above over the fractions the
    interval allows (each is convex in ``w0``, so its largest is at an end), ``lo`` is the largest of their
    minima (a sample always needs at least that)."""
    grid = w.grid
    ggeom = w.ggeom
    dx = x1 - x0
    dy = y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    hx = dx / length * speed
    hy = dy / length * speed
    first = 0.5 / EFFORT_SAMPLES * duration / span if span > 0.0 else 0.0
    last = (EFFORT_SAMPLES - 0.5) / EFFORT_SAMPLES * duration / span if span > 0.0 else 0.0
    w_lo = -first  # the fractions w0 for which every sample stays in the interval
    w_hi = 1.0 - last if span > 0.0 else 0.0
    a = 0.0
    b = 0.0
    c = 0.0
    hi = 0.0
    lo = 0.0
    for k in range(EFFORT_SAMPLES):
        t = (k + 0.5) / EFFORT_SAMPLES
        i0, j0, tx, ty = _cell(ggeom, grid.shape[3], grid.shape[2], x0 + t * dx, y0 + t * dy)
        au, av = _bilinear(grid, sa, i0, j0, tx, ty)
        px = hx - au
        py = hy - av
        qx = 0.0
        qy = 0.0
        ck = 0.0
        if sb != sa:
            bu, bv = _bilinear(grid, sb, i0, j0, tx, ty)
            qx = bu - au
            qy = bv - av
            ck = t * duration / span
        rx = px - ck * qx
        ry = py - ck * qy
        q2 = qx * qx + qy * qy
        rq = rx * qx + ry * qy
        a += rx * rx + ry * ry
        b -= 2.0 * rq
        c += q2
        for wk in (w_lo, w_hi):
            ex = rx - wk * qx
            ey = ry - wk * qy
            hi = max(hi, ex * ex + ey * ey)
        wm = min(max(rq / q2, w_lo), w_hi) if q2 > 0.0 else 0.0
        ex = rx - wm * qx
        ey = ry - wm * qy
        lo = max(lo, ex * ex + ey * ey)
    return a, b, c, hi, lo


N_DIRS = 16  # headings per speed in the action table ``w.dirs``


@njit(cache=True, nogil=True, **NO_REFCOUNT)
def cheapest_leg(w, x0, y0, x1, y1, t0):  # type: ignore[no-untyped-def]
    """(effort, speed index): the least effort of the segment among the vessel's speeds whose through-water
    need stays within the limit (the first such speed on ties); (-1.0, -1) when no speed is feasible."""
    best = -1.0
    best_i = -1
    for i in range(int(w.params[P_N_SPEEDS])):
        e = feasible_effort(w, x0, y0, x1, y1, t0, w.dirs[i * N_DIRS, 2])
        if e >= 0.0 and (best_i < 0 or e < best):
            best = e
            best_i = i
    return best, best_i


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def hold_effort_at(w, x, y, t0, speed):  # type: ignore[no-untyped-def]
    """Effort of a blocked step at ground ``speed`` from ``t0``: holding position against the flow for that
    step's ``dt`` (flow at mid-step)."""
    params = w.params
    u, v = flow_at(w, x, y, t0 + 0.5 * params[P_STEP] / speed)
    n2 = u * u + v * v
    beta = params[P_BETA]
    power = n2 if beta == 2.0 else n2 ** (0.5 * beta)
    return params[P_KAPPA] * power * params[P_STEP] / speed


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def hold_effort(w, x, y, t0):  # type: ignore[no-untyped-def]
    """``hold_effort_at`` the vessel's ``speed``."""
    return hold_effort_at(w, x, y, t0, w.params[P_SPEED])


@njit(cache=True, nogil=True, inline="always")
def action_seconds(w, action):  # type: ignore[no-untyped-def]
    """Seconds of a step with ``action`` (``step_length`` ground metres at its speed)."""
    return w.params[P_STEP] / w.dirs[action, 2]


@njit(cache=True, nogil=True, inline="always")
def step_start(params, t0, t, elapsed):  # type: ignore[no-untyped-def]
    """Field time at which step ``t`` of a voyage that departed at ``t0`` starts, ``elapsed`` s after departure:
    ``t0 + t * dt`` with one speed (bit for bit as before speeds existed), ``t0 + elapsed`` with several."""
    if params[P_N_SPEEDS] == 1.0:
        return t0 + t * (params[P_STEP] / params[P_SPEED])
    return t0 + elapsed


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def env_step_at(w, x, y, action, t, now, reward_kind):  # type: ignore[no-untyped-def]
    """One vessel step from (x, y) with ``action`` (a heading and a speed: ``w.dirs``) at step index
    ``t`` (0-based) starting at field time ``now`` s (``step_start``).

    A step that would cross an obstacle, leave the workspace or need more than the through-water
    limit is blocked: the vessel holds its position for the step's duration.
    Returns (x', y', reward, effort, blocked, reached, done).
    """
    params = w.params
    dirs = w.dirs
    step = params[P_STEP]
    speed = dirs[action, 2]
    dt = step / speed
    # ``step`` ground metres are ``step * k`` frame metres, k at the step's midpoint.
    k_mid = scale_at(params, y + 0.5 * step * scale_at(params, y) * dirs[action, 1])
    nx_ = x + step * k_mid * dirs[action, 0]
    ny_ = y + step * k_mid * dirs[action, 1]
    blocked = segment_blocked(w, x, y, nx_, ny_, int(params[P_COLLISION_SAMPLES]))
    effort = 0.0
    if not blocked:
        effort = feasible_effort(w, x, y, nx_, ny_, now, speed)
        blocked = effort < 0.0
    if blocked:
        nx_ = x
        ny_ = y
        effort = hold_effort_at(w, x, y, now, speed)
    gdx = nx_ - params[P_GX]
    gdy = ny_ - params[P_GY]
    dist = math.sqrt(gdx * gdx + gdy * gdy) / scale_at(params, 0.5 * (ny_ + params[P_GY]))
    reached = dist <= params[P_GOAL_RADIUS]
    done = reached or (t + 1 >= params[P_MAX_STEPS])
    if reward_kind == REWARD_ENERGY:
        reward = -effort
        if blocked:
            vfm2 = 2.0 * params[P_VFM]
            beta = params[P_BETA]
            reward -= params[P_KAPPA] * (vfm2 * vfm2 if beta == 2.0 else vfm2**beta) * dt
        if done and not reached:
            reward -= params[P_LAMBDA] * dist
    else:
        reward = -LAN_LAMBDA_C * LAN_LAMBDA_DIS * dist + LAN_SIGMA * t
        if reached:
            reward += LAN_R_TER
        if blocked:
            reward += LAN_R_OBS
        if done:
            reward -= LAN_LAMBDA_DIS * dist
    return nx_, ny_, reward, effort, blocked, reached, done


@njit(cache=True, nogil=True, fastmath=True, **NO_REFCOUNT)
def env_step(w, x, y, action, t, t0, reward_kind):  # type: ignore[no-untyped-def]
    """``env_step_at`` for step index ``t`` of an episode that departed at ``t0`` s, when the vessel
    has one speed (the step starts at ``t0 + t * dt``); a vessel that chooses speeds keeps its own clock."""
    return env_step_at(w, x, y, action, t, step_start(w.params, t0, t, 0.0), reward_kind)


@njit(cache=True, nogil=True, **NO_REFCOUNT)
def vec_step(
    w,
    xy,
    actions,
    t,
    t0,
    elapsed,
    reward_kind,
    out_xy,
    out_reward,
    out_effort,
    out_blocked,
    out_reached,
    out_done,
):  # type: ignore[no-untyped-def]
    """``env_step_at`` for every vessel (leading axis), writing into the ``out_*`` arrays; ``elapsed`` (s since
    each vessel departed) grows by each step's duration."""
    params = w.params
    for n in range(xy.shape[0]):
        now = step_start(params, t0[n], t[n], elapsed[n])
        r = env_step_at(w, xy[n, 0], xy[n, 1], actions[n], t[n], now, reward_kind)
        elapsed[n] += action_seconds(w, actions[n])
        out_xy[n, 0] = r[0]
        out_xy[n, 1] = r[1]
        out_reward[n] = r[2]
        out_effort[n] = r[3]
        out_blocked[n] = r[4]
        out_reached[n] = r[5]
        out_done[n] = r[6]


@njit(cache=True, nogil=True, **NO_REFCOUNT)
def polyline_effort(w, points, t0, speeds):  # type: ignore[no-untyped-def]
    """Sum of ``segment_effort_at`` over consecutive points (k, 2), leaving the first at ``t0`` s, leg i at ground ``speeds[i]``."""
    total = 0.0
    now = t0
    for k in range(points.shape[0] - 1):
        x0 = points[k, 0]
        y0 = points[k, 1]
        x1 = points[k + 1, 0]
        y1 = points[k + 1, 1]
        total += segment_effort_at(w, x0, y0, x1, y1, now, speeds[k])
        now += ground_length(w, y0, y1, math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)) / speeds[k]
    return total


@njit(cache=True, nogil=True, inline="always")
def leg_seconds(w, x0, y0, x1, y1, speed):  # type: ignore[no-untyped-def]
    """Seconds of one step of a trace at ground ``speed``: a step's ``dt`` for a blocked step (the vessel stayed
    put), else the leg's ground length over the speed (a learned step's ``step_length`` ground metres take ``dt``)."""
    if x0 == x1 and y0 == y1:
        return w.params[P_STEP] / speed
    return ground_length(w, y0, y1, math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)) / speed


@njit(cache=True, nogil=True)
def point_times(w, points, t0, speeds):  # type: ignore[no-untyped-def]
    """Field time (s) at each point of a polyline (k, 2) leaving its first point at ``t0`` s, leg i at ground
    ``speeds[i]`` (``leg_seconds``): the clock of a planned route, which has no clock of its own until it is flown."""
    out = np.empty(points.shape[0])
    now = t0
    for k in range(points.shape[0]):
        out[k] = now
        if k + 1 < points.shape[0]:
            now += leg_seconds(w, points[k, 0], points[k, 1], points[k + 1, 0], points[k + 1, 1], speeds[k])
    return out


@njit(cache=True, nogil=True)
def step_efforts(w, points, times, speeds):  # type: ignore[no-untyped-def]
    """Effort of each step of a route (k, 2) whose point i is reached at field time ``times[i]`` s, step i at
    ground ``speeds[i]``: ``segment_effort_at`` for a move, ``hold_effort_at`` for a blocked step (the vessel
    stayed put for that step's ``dt``), exactly as ``env_step_at`` charges them."""
    out = np.empty(max(points.shape[0] - 1, 0))
    for k in range(points.shape[0] - 1):
        x0, y0, x1, y1 = points[k, 0], points[k, 1], points[k + 1, 0], points[k + 1, 1]
        if x0 == x1 and y0 == y1:
            out[k] = hold_effort_at(w, x0, y0, times[k], speeds[k])
        else:
            out[k] = segment_effort_at(w, x0, y0, x1, y1, times[k], speeds[k])
    return out


@njit(cache=True, nogil=True)
def step_needs(w, points, times, speeds):  # type: ignore[no-untyped-def]
    """Through-water speed (m/s) each step of a route (k, 2) on the clock ``times`` (k,) s needs: the largest
    ``||v_still||`` among its effort samples; a blocked step holds against the flow (``||v_f||`` at mid-step)."""
    out = np.empty(max(points.shape[0] - 1, 0))
    step = w.params[P_STEP]
    for k in range(points.shape[0] - 1):
        x0, y0, x1, y1 = points[k, 0], points[k, 1], points[k + 1, 0], points[k + 1, 1]
        if x0 == x1 and y0 == y1:
            u, v = flow_at(w, x0, y0, times[k] + 0.5 * step / speeds[k])
            out[k] = math.sqrt(u * u + v * v)
        else:
            out[k] = math.sqrt(segment_cost(w, x0, y0, x1, y1, times[k], speeds[k])[1])
    return out


@njit(cache=True, nogil=True, inline="always")
def grid_cell(params, nxc, nyc, x, y):  # type: ignore[no-untyped-def]
    """Flat index ``j * nxc + i`` of the (nyc, nxc) state grid over the workspace (tabular methods)."""
    i = int((x - params[P_XMIN]) / (params[P_XMAX] - params[P_XMIN]) * nxc)
    j = int((y - params[P_YMIN]) / (params[P_YMAX] - params[P_YMIN]) * nyc)
    i = min(max(i, 0), nxc - 1)
    j = min(max(j, 0), nyc - 1)
    return j * nxc + i


class TimeBins(NamedTuple):
    """The time axis of a tabular state: ``size`` bins of ``width`` s from ``origin`` s (1 bin: no time axis)."""

    origin: float
    width: float
    size: int


NO_TIME_BINS = TimeBins(0.0, 1.0, 1)


@njit(cache=True, nogil=True, inline="always")
def state_index(params, bins, nxc, nyc, x, y, now):  # type: ignore[no-untyped-def]
    """Flat tabular state ``bin * nyc * nxc + cell`` of a vessel at (x, y) at field time ``now`` s; ``bins`` a ``TimeBins``."""
    cell = grid_cell(params, nxc, nyc, x, y)
    if bins.size == 1:
        return cell
    b = int((now - bins.origin) / bins.width)
    b = min(max(b, 0), bins.size - 1)
    return b * nxc * nyc + cell


# --- a small deterministic RNG (xorshift64*) so compiled loops are reproducible by seed ---


@njit(cache=True, nogil=True, inline="always")
def rng_next(state):  # type: ignore[no-untyped-def]
    """Uniform float in [0, 1); ``state`` is a uint64 array of length 1."""
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    return float((x * np.uint64(2685821657736338717)) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True, **NO_REFCOUNT)
def sample_start(w, state):  # type: ignore[no-untyped-def]
    """A uniformly random free position at least one step (and the goal radius) from the goal."""
    params = w.params
    min_dist = max(params[P_STEP], params[P_GOAL_RADIUS])
    for _ in range(100_000):
        x = params[P_XMIN] + rng_next(state) * (params[P_XMAX] - params[P_XMIN])
        y = params[P_YMIN] + rng_next(state) * (params[P_YMAX] - params[P_YMIN])
        if point_blocked(w, x, y):
            continue
        if math.hypot(x - params[P_GX], y - params[P_GY]) <= min_dist:
            continue
        return x, y
    return params[P_XMIN], params[P_YMIN]


def seed_state(seed: int) -> np.ndarray:
    """A non-zero xorshift state derived from ``seed`` (splitmix64 of the seed)."""
    z = (int(seed) + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    z ^= z >> 31
    return np.array([z or 1], dtype=np.uint64)
