"""Compiled (numba) kernels for the hot loops: flow sampling, effort, collisions, one step.

Every kernel takes the world as plain arrays (see ``World.arrays``) so that the environment,
the tabular learners and the planner share one implementation of SPEC section 1:

- ``vort`` (m, 4): [x, y, 1/delta^2, gamma/(2 pi)] per Lamb vortex (m may be 0);
- ``grid`` (2, ny, nx): u/v of a gridded field, land as 0 (shape (2, 1, 1) when absent);
- ``ggeom`` (4,): [x0, y0, dx, dy] of that grid;
- ``obst`` (ny, nx) bool and ``ogeom`` (3,) [x0, y0, cell]: the obstacle raster;
- ``params`` (P_COUNT,): the scalars indexed by the ``P_*`` constants below;
- ``dirs`` (16, 2): unit heading vectors.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

P_XMIN, P_XMAX, P_YMIN, P_YMAX = 0, 1, 2, 3
P_GX, P_GY, P_GOAL_RADIUS = 4, 5, 6
P_SPEED, P_STEP, P_KAPPA, P_BETA = 7, 8, 9, 10
P_VFM, P_MAX_STEPS, P_LAMBDA, P_COLLISION_SAMPLES = 11, 12, 13, 14
P_COUNT = 15

EFFORT_SAMPLES = 8  # midpoint rule along every segment (SPEC 1: at least 8)

REWARD_ENERGY = 0
REWARD_LAN = 1

# Lan et al. constants (paper Table I, SPEC 1).
LAN_R_TER = 100.0
LAN_R_OBS = -100.0
LAN_LAMBDA_DIS = 5.0
LAN_LAMBDA_C = 1.0
LAN_SIGMA = 0.1


@njit(cache=True, fastmath=True, inline="always")
def flow_at(vort, grid, ggeom, x, y):  # type: ignore[no-untyped-def]
    """Flow velocity (u, v) m/s at one point."""
    u = 0.0
    v = 0.0
    for i in range(vort.shape[0]):
        dx = x - vort[i, 0]
        dy = y - vort[i, 1]
        r2 = dx * dx + dy * dy
        if r2 > 0.0:
            f = -vort[i, 3] * math.expm1(-r2 * vort[i, 2]) / r2
            u -= f * dy
            v += f * dx
    ny = grid.shape[1]
    nx = grid.shape[2]
    if nx > 1 and ny > 1:
        fx = (x - ggeom[0]) / ggeom[2]
        fy = (y - ggeom[1]) / ggeom[3]
        fx = min(max(fx, 0.0), nx - 1.0)
        fy = min(max(fy, 0.0), ny - 1.0)
        i0 = min(int(fx), nx - 2)
        j0 = min(int(fy), ny - 2)
        tx = fx - i0
        ty = fy - j0
        w00 = (1.0 - tx) * (1.0 - ty)
        w10 = tx * (1.0 - ty)
        w01 = (1.0 - tx) * ty
        w11 = tx * ty
        u += grid[0, j0, i0] * w00 + grid[0, j0, i0 + 1] * w10 + grid[0, j0 + 1, i0] * w01 + grid[0, j0 + 1, i0 + 1] * w11
        v += grid[1, j0, i0] * w00 + grid[1, j0, i0 + 1] * w10 + grid[1, j0 + 1, i0] * w01 + grid[1, j0 + 1, i0 + 1] * w11
    return u, v


@njit(cache=True, inline="always")
def point_blocked(obst, ogeom, params, x, y):  # type: ignore[no-untyped-def]
    """Outside the workspace or in a blocked raster cell."""
    if x < params[P_XMIN] or x > params[P_XMAX] or y < params[P_YMIN] or y > params[P_YMAX]:
        return True
    i = int((x - ogeom[0]) / ogeom[2])
    j = int((y - ogeom[1]) / ogeom[2])
    i = min(max(i, 0), obst.shape[1] - 1)
    j = min(max(j, 0), obst.shape[0] - 1)
    return obst[j, i]


@njit(cache=True)
def segment_blocked(obst, ogeom, params, x0, y0, x1, y1, n_samples):  # type: ignore[no-untyped-def]
    """Whether any of ``n_samples`` evenly spaced points after (x0, y0) up to (x1, y1) is blocked."""
    for k in range(1, n_samples + 1):
        t = k / n_samples
        if point_blocked(obst, ogeom, params, x0 + t * (x1 - x0), y0 + t * (y1 - y0)):
            return True
    return False


@njit(cache=True, fastmath=True)
def segment_effort(vort, grid, ggeom, params, x0, y0, x1, y1):  # type: ignore[no-untyped-def]
    """``kappa * integral ||v_still||^beta dt`` along a straight segment at ground speed.

    Midpoint rule with ``EFFORT_SAMPLES`` samples; ``v_net`` has the vessel's speed along the
    segment and the segment takes ``length / speed`` seconds.
    """
    dx = x1 - x0
    dy = y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    if length == 0.0:
        return 0.0
    speed = params[P_SPEED]
    beta = params[P_BETA]
    hx = dx / length * speed
    hy = dy / length * speed
    acc = 0.0
    for k in range(EFFORT_SAMPLES):
        t = (k + 0.5) / EFFORT_SAMPLES
        u, v = flow_at(vort, grid, ggeom, x0 + t * dx, y0 + t * dy)
        sx = hx - u
        sy = hy - v
        n2 = sx * sx + sy * sy
        acc += n2 if beta == 2.0 else n2 ** (0.5 * beta)
    return params[P_KAPPA] * acc * (length / speed) / EFFORT_SAMPLES


@njit(cache=True, fastmath=True)
def hold_effort(vort, grid, ggeom, params, x, y):  # type: ignore[no-untyped-def]
    """Effort of a blocked step: holding position against the flow for one ``dt``."""
    u, v = flow_at(vort, grid, ggeom, x, y)
    n2 = u * u + v * v
    beta = params[P_BETA]
    power = n2 if beta == 2.0 else n2 ** (0.5 * beta)
    return params[P_KAPPA] * power * params[P_STEP] / params[P_SPEED]


@njit(cache=True, fastmath=True)
def env_step(vort, grid, ggeom, obst, ogeom, params, dirs, x, y, action, t, reward_kind):  # type: ignore[no-untyped-def]
    """One vessel step from (x, y) with heading ``action`` at step index ``t`` (0-based).

    Returns (x', y', reward, effort, blocked, reached, done).
    """
    step = params[P_STEP]
    dt = step / params[P_SPEED]
    nx_ = x + step * dirs[action, 0]
    ny_ = y + step * dirs[action, 1]
    blocked = segment_blocked(obst, ogeom, params, x, y, nx_, ny_, int(params[P_COLLISION_SAMPLES]))
    if blocked:
        nx_ = x
        ny_ = y
        effort = hold_effort(vort, grid, ggeom, params, x, y)
    else:
        effort = segment_effort(vort, grid, ggeom, params, x, y, nx_, ny_)
    gdx = nx_ - params[P_GX]
    gdy = ny_ - params[P_GY]
    dist = math.sqrt(gdx * gdx + gdy * gdy)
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


@njit(cache=True)
def vec_step(
    vort,
    grid,
    ggeom,
    obst,
    ogeom,
    params,
    dirs,
    xy,
    actions,
    t,
    reward_kind,
    out_xy,
    out_reward,
    out_effort,
    out_blocked,
    out_reached,
    out_done,
):  # type: ignore[no-untyped-def]
    """``env_step`` for every vessel (leading axis), writing into the ``out_*`` arrays."""
    for n in range(xy.shape[0]):
        r = env_step(vort, grid, ggeom, obst, ogeom, params, dirs, xy[n, 0], xy[n, 1], actions[n], t[n], reward_kind)
        out_xy[n, 0] = r[0]
        out_xy[n, 1] = r[1]
        out_reward[n] = r[2]
        out_effort[n] = r[3]
        out_blocked[n] = r[4]
        out_reached[n] = r[5]
        out_done[n] = r[6]


@njit(cache=True)
def polyline_effort(vort, grid, ggeom, params, points):  # type: ignore[no-untyped-def]
    """Sum of ``segment_effort`` over consecutive points (k, 2)."""
    total = 0.0
    for k in range(points.shape[0] - 1):
        total += segment_effort(vort, grid, ggeom, params, points[k, 0], points[k, 1], points[k + 1, 0], points[k + 1, 1])
    return total


@njit(cache=True, inline="always")
def grid_cell(params, nxc, nyc, x, y):  # type: ignore[no-untyped-def]
    """Flat index ``j * nxc + i`` of the (nyc, nxc) state grid over the workspace (tabular methods)."""
    i = int((x - params[P_XMIN]) / (params[P_XMAX] - params[P_XMIN]) * nxc)
    j = int((y - params[P_YMIN]) / (params[P_YMAX] - params[P_YMIN]) * nyc)
    i = min(max(i, 0), nxc - 1)
    j = min(max(j, 0), nyc - 1)
    return j * nxc + i


# --- a small deterministic RNG (xorshift64*) so compiled loops are reproducible by seed ---


@njit(cache=True, inline="always")
def rng_next(state):  # type: ignore[no-untyped-def]
    """Uniform float in [0, 1); ``state`` is a uint64 array of length 1."""
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    return float((x * np.uint64(2685821657736338717)) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def sample_start(obst, ogeom, params, state):  # type: ignore[no-untyped-def]
    """A uniformly random free position at least one step (and the goal radius) from the goal."""
    min_dist = max(params[P_STEP], params[P_GOAL_RADIUS])
    for _ in range(100_000):
        x = params[P_XMIN] + rng_next(state) * (params[P_XMAX] - params[P_XMIN])
        y = params[P_YMIN] + rng_next(state) * (params[P_YMAX] - params[P_YMIN])
        if point_blocked(obst, ogeom, params, x, y):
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
