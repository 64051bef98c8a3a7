"""The timed planner's shared edge-effort cache (``timed._edge_effort``) against an independent integral.

The cache keeps, per lattice edge and speed, the effort of its last snapshot interval as a quadratic in the
departure; a sweep's searches (departures and starts) share it. Here the same SPEC 1 integral is written
again in numpy (bilinear on the grid's own, uneven rows; linear in time, clamped; 8 midpoint samples each at
its own time), and the cached efforts must match it, and the direct kernel, to rounding; the through-water
decisions must be the direct kernel's; searches with and without the cache must give the same routes.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from app.domain.algorithms.timed import _SPLIT, CACHE_SLOT_BYTES, TimedConfig, TimedPlanner, _edge_effort, _interval
from app.domain.fields.gridded import GriddedField
from app.domain.navigation import kernels as k
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

X = np.arange(0.0, 30_001.0, 3000.0)
Y = np.cumsum(np.r_[0.0, np.linspace(2500.0, 3500.0, 10)])  # uneven rows, as a geographic field's native latitudes


def snapshot_times(f: GriddedField) -> np.ndarray:
    assert f.times is not None
    return np.asarray(f.times)


def field(t_base: float, step: float, n: int = 6) -> GriddedField:
    """Eddy-like currents up to about 0.64 m/s that turn from snapshot to snapshot."""
    gx, gy = np.meshgrid(X, Y)
    times = np.asarray(t_base + step * np.arange(n), dtype=np.float64)
    u = np.stack([0.5 * np.sin(gy / 6000.0 + 0.7 * i) * np.cos(gx / 9000.0) for i in range(n)])
    v = np.stack([0.4 * np.cos(gx / 5000.0 - 0.5 * i) * np.sin(gy / 8000.0 + 0.3 * i) for i in range(n)])
    return GriddedField(X, Y, u, v, times=times)


def flow_ref(f: GriddedField, px: float, py: float, t0: float, dt: float) -> tuple[float, float]:
    """At ``t0 + dt``: bilinear in x and in the rows, linear in time between snapshots, the end snapshots outside
    them. The time's fraction of its interval is ``((t0 - T_s) + dt) / (T_s+1 - T_s)``: the sum ``t0 + dt`` of a
    UNIX time and a few hours rounds to 2.4e-7 s, which moves the flow by up to 1e-12 of its change."""
    times = snapshot_times(f)
    t = t0 + dt
    fx = min(max((px - X[0]) / (X[1] - X[0]), 0.0), X.size - 1.0)
    i = min(int(fx), X.size - 2)
    tx = fx - i
    j = int(np.clip(np.searchsorted(Y, py, side="right") - 1, 0, Y.size - 2))
    ty = float(np.clip((py - Y[j]) / (Y[j + 1] - Y[j]), 0.0, 1.0))
    if t <= times[0] or times.size == 1:
        s, wt = 0, 0.0
    elif t >= times[-1]:
        s, wt = times.size - 2, 1.0
    else:
        s = int(np.searchsorted(times, t, side="right") - 1)
        wt = ((t0 - times[s]) + dt) / (times[s + 1] - times[s])
    out = []
    for comp in (f.u, f.v):
        g = np.asarray(comp, dtype=np.float64)

        def at(snap: int, g: np.ndarray = g) -> float:
            c = g[snap]
            return float(
                c[j, i] * (1 - tx) * (1 - ty) + c[j, i + 1] * tx * (1 - ty) + c[j + 1, i] * (1 - tx) * ty + c[j + 1, i + 1] * tx * ty
            )

        a = at(s)
        out.append(a + wt * (at(s + 1) - a))
    return out[0], out[1]


def effort_ref(f: GriddedField, kappa: float, p0: np.ndarray, p1: np.ndarray, t0: float, speed: float) -> tuple[float, float]:
    """(effort, largest ||v_still||^2) of a straight leg at ground ``speed`` leaving at ``t0`` (metric frame)."""
    d = p1 - p0
    length = float(np.hypot(*d))
    duration = length / speed
    heading = d / length * speed
    acc = 0.0
    peak = 0.0
    for m in range(8):
        frac = (m + 0.5) / 8
        px, py = p0 + frac * d
        u, v = flow_ref(f, float(px), float(py), t0, frac * duration)
        n2 = (heading[0] - u) ** 2 + (heading[1] - v) ** 2
        acc += n2
        peak = max(peak, n2)
    return kappa * acc * duration / 8, peak


def world(f: GriddedField, **vessel: object) -> World:
    return World(f, (27_000.0, 26_000.0), Vessel(step_length=3000.0, **vessel))  # type: ignore[arg-type]


@pytest.mark.parametrize(("t_base", "step"), [(0.0, 3600.0), (1.7e9, 86_400.0)])
def test_cached_efforts_are_the_integral_and_the_direct_kernels(t_base: float, step: float) -> None:
    f = field(t_base, step)
    cap = 1.3
    w = world(f, speed=1.0, speeds=(0.8, 1.0, 1.3), max_through_water=cap)
    planner = TimedPlanner(w)
    cache = planner.effort_cache()
    n_speeds = 3
    assert cache[0].shape == (len(planner.edges) * n_speeds,)
    a = w.arrays
    rng = np.random.default_rng(7)
    h, nx, ny = planner.cell, planner.nx, planner.ny
    times = snapshot_times(f)
    span = times[-1] - times[0]
    n_edges = 4000
    i = rng.integers(3, nx - 3, n_edges)
    j = rng.integers(3, ny - 3, n_edges)
    o = rng.integers(0, len(planner.offsets), n_edges)
    si = rng.integers(0, n_speeds, n_edges)
    # Departures before, inside and after the data; each edge is costed twice in one interval (fill, then reuse).
    t0 = times[0] + rng.uniform(-0.2, 1.2, n_edges) * span
    checked = 0
    served = 0
    for e in range(n_edges):
        p0 = np.array([X[0] + i[e] * h, Y[0] + j[e] * h])
        p1 = p0 + planner.offsets[o[e]] * h
        speed = float(a.dirs[si[e] * k.N_DIRS, 2])
        slot = ((j[e] * nx + i[e]) * len(planner.offsets) + o[e]) * n_speeds + si[e]
        for t in (t0[e], t0[e] + rng.uniform(0, 0.02) * step):
            cached = _edge_effort(a, cache, slot, p0[0], p0[1], p1[0], p1[1], t, speed)
            direct = k.feasible_effort(a, p0[0], p0[1], p1[0], p1[1], t, speed)
            ref, peak = effort_ref(f, 1.0, p0, p1, t, speed)
            assert (cached < 0) == (direct < 0)  # the direct kernel's through-water decision, always
            if abs(peak / cap**2 - 1) > 1e-9:
                assert (cached < 0) == (peak > cap**2)
            if cached >= 0:
                # A leg whose samples straddle a snapshot, or one near the limit, is costed directly (exactly the
                # kernel's); the others from the cache, to rounding: 1e-13 of the integrand's scale (its effort at
                # the top relative speed), and 1e-12 of the value unless the leg rides the current at almost its
                # own speed (a tiny effort). The direct kernel is within 1e-12 of the scale: it rounds each
                # sample's UNIX time (flow_ref's docstring).
                scale = np.hypot(*(p1 - p0)) / speed * (speed + 0.65) ** 2
                state = cache[0][slot] & 3
                if _interval(a.gtimes, t, np.hypot(*(p1 - p0)) / speed) == _SPLIT or state == 3:
                    assert cached == direct
                else:
                    assert abs(cached - ref) <= 1e-13 * scale
                    if ref > 0.01 * scale:
                        assert cached == pytest.approx(ref, rel=1e-12)
                    served += 1
                assert abs(cached - direct) <= 1e-12 * scale
                checked += 1
    assert checked > 3000 and served > 0.5 * checked
    states = cache[0][cache[0] != 0] & 3
    assert set(np.unique(states)) == {1, 2, 3}  # feasible, infeasible and near-the-limit slots all exercised


def test_searches_sharing_the_cache_give_the_direct_routes() -> None:
    f = field(1.7e9, 3600.0, n=8)
    for vessel in ({"speed": 1.0}, {"speed": 1.2, "speeds": (0.7, 1.2), "max_through_water": 1.25}):
        w = world(f, **vessel)
        shared = TimedPlanner(w)  # one planner, so its cache carries over from search to search
        direct = TimedPlanner(w, TimedConfig(effort_cache_bytes=0))
        assert direct.effort_cache()[0].size == 0
        for departure in snapshot_times(f)[0] + np.array([-1800.0, 0.0, 5400.0, 9000.0, 30_000.0]):
            for start in ([2000.0, 2500.0], [25_000.0, 3000.0], [3000.0, 24_000.0]):
                a = shared.route(np.array(start), departure)
                b = direct.route(np.array(start), departure)
                assert a.reached and b.reached
                np.testing.assert_array_equal(a.points, b.points)
                assert a.effort == pytest.approx(b.effort, rel=1e-12)
                assert a.time == b.time


def test_the_cache_is_bounded_and_stays_with_its_process() -> None:
    w = world(field(0.0, 3600.0), speed=1.0)
    planner = TimedPlanner(w)
    slots = len(planner.edges)
    assert planner.effort_cache()[0].size == slots
    assert TimedPlanner(w, TimedConfig(effort_cache_bytes=slots * CACHE_SLOT_BYTES - 1)).effort_cache()[0].size == 0
    planner.route(np.array([2000.0, 2500.0]), 0.0)
    blob = pickle.dumps(planner)
    assert len(blob) < slots * CACHE_SLOT_BYTES / 4  # a sweep's workers get the lattice, not the cache
    again = pickle.loads(blob)
    assert again.route(np.array([2000.0, 2500.0]), 0.0).effort == planner.route(np.array([2000.0, 2500.0]), 0.0).effort


def test_a_sweep_on_a_spawned_pool_is_the_sequential_sweep() -> None:
    """The service's path (``run_on_executor``): the planner goes pickled, without its cache, to spawned workers."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from app.domain.algorithms.departures import check_sweep, run_on_executor, run_sequential

    f = field(1.7e9, 3600.0, n=8)
    w = world(f, speed=1.0, max_through_water=1.5)
    planner = TimedPlanner(w)
    t0 = snapshot_times(f)[0]
    request = check_sweep(planner, np.array([[2000.0, 2500.0], [25_000.0, 3000.0]]), (t0, t0 + 4 * 3600.0), 3600.0)
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        pooled = run_on_executor(pool, TimedPlanner(w), request)
    for a_row, b_row in zip(run_sequential(planner, request), pooled, strict=True):
        for a, b in zip(a_row, b_row, strict=True):
            np.testing.assert_array_equal(a.points, b.points)
            assert a.effort == b.effort
