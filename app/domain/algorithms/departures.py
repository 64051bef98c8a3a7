"""The best departure in a window: the time-dependent planner's route from each start at each departure.

An operator asks *when* to launch: every ``every`` s from the window's start to its end, the
least-effort route from each start (arriving by ``arrive_by`` when given, a bound inside the
search), then per start the cheapest departure that arrives (``best``) and the latest one that
still meets the deadline (``latest``).

The departures are independent searches on one lattice, so they run in parallel: the lattice
(``TimedPlanner``: free nodes, goal links) is built once and shared with every worker, and the
searches a worker runs share its planner's edge collision tests and edge-effort cache (each edge's
effort in the snapshot interval it was last costed in: ``timed._edge_effort``). Here a pool of
processes (``run_pool``: the CLI, and the service without Ray); the service sends the same task,
``route_departure``, to Ray when it runs one (app/adapters/ray_sweeps.py).
"""

from __future__ import annotations

import math
import os
import pickle
import re
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from app.domain.algorithms.cancel import CancelFlag
from app.domain.algorithms.timed import TimedPlanner
from app.domain.data_span import check_window_in_data
from app.domain.errors import InvalidInput
from app.domain.fields.base import FloatArray
from app.domain.navigation.paths import PathResult
from app.domain.routes.route import build_route

MAX_DEPARTURES = 200
"""Departures one sweep may plan: each is a full time-dependent search per start."""
MAX_SWEEP_ROUTES = 2000
"""Departures x starts one sweep may plan."""

_DURATION = re.compile(
    r"^P(?:(\d+(?:\.\d+)?)W)?(?:(\d+(?:\.\d+)?)D)?(?:T(?:(\d+(?:\.\d+)?)H)?(?:(\d+(?:\.\d+)?)M)?(?:(\d+(?:\.\d+)?)S)?)?$"
)


def parse_every(value: Any, field: str = "every") -> float:
    """A step between departures: an ISO-8601 duration (``PT6H``, ``P1D``, ``P1DT12H``) or a number of seconds (> 0)."""
    if isinstance(value, bool):
        raise InvalidInput(field, "must be an ISO-8601 duration (PT6H, P1D) or seconds")
    if isinstance(value, (int, float)):
        seconds = float(value)
    elif isinstance(value, str):
        text = value.strip().upper()
        match = _DURATION.match(text)
        if match and text not in ("P", "PT") and not text.endswith("T"):
            weeks, days, hours, minutes, secs = (float(g) if g else 0.0 for g in match.groups())
            seconds = (((weeks * 7 + days) * 24 + hours) * 60 + minutes) * 60 + secs
        else:
            try:
                seconds = float(text)
            except ValueError:
                raise InvalidInput(field, f"must be an ISO-8601 duration (PT6H, P1D) or seconds, got {value!r}") from None
    else:
        raise InvalidInput(field, "must be an ISO-8601 duration (PT6H, P1D) or seconds")
    if not math.isfinite(seconds) or seconds <= 0:
        raise InvalidInput(field, "must be a positive duration")
    return seconds


def departure_times(window: tuple[float, float], every: float, max_departures: int = MAX_DEPARTURES) -> list[float]:
    """``window[0]``, then every ``every`` s up to ``window[1]`` (included when the step lands on it)."""
    lo, hi = window
    count = math.floor((hi - lo) / every * (1 + 1e-12) + 1e-9) + 1
    if count > max_departures:
        raise InvalidInput(
            "every", f"gives {count} departures in the window; at most {max_departures}: use a longer step or a shorter window"
        )
    return [lo + i * every for i in range(count)]


@dataclass(frozen=True)
class SweepRequest:
    """What a sweep plans: ``starts`` (n, 2) m at each of ``departures`` s, arriving by ``arrive_by`` s."""

    starts: FloatArray
    departures: tuple[float, ...]
    arrive_by: float | None = None


def check_sweep(
    planner: TimedPlanner,
    starts: FloatArray,
    window: tuple[float, float],
    every: float,
    arrive_by: float | None = None,
    max_departures: int = MAX_DEPARTURES,
    max_routes: int = MAX_SWEEP_ROUTES,
) -> SweepRequest:
    """The sweep's departures, the window inside the data (errors name ``window``, ``every``, ``arrive_by``)."""
    span = check_window_in_data(window, planner.world.flow, "window")
    assert span is not None
    departures = departure_times(span, every, max_departures)
    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    if len(departures) * len(starts) > max_routes:
        raise InvalidInput(
            "window",
            f"{len(departures)} departures x {len(starts)} starts is over {max_routes} routes: a longer step, a shorter window or fewer starts",
        )
    if arrive_by is not None and not (math.isfinite(arrive_by) and arrive_by > span[0]):
        raise InvalidInput("arrive_by", "must be after the window's start")
    return SweepRequest(starts, tuple(departures), arrive_by)


def route_departure(planner: TimedPlanner, starts: FloatArray, departure: float, arrive_by: float | None) -> list[PathResult]:
    """One task of a sweep: every start's least-effort route leaving at ``departure`` (s)."""
    return [planner.route(s, departure, arrive_by=arrive_by) for s in np.atleast_2d(starts)]


_SHARED: TimedPlanner | None = None
"""The planner of a pool worker, installed once per process (inherited on fork, unpickled once on spawn)."""


def _install(planner: TimedPlanner) -> None:
    global _SHARED
    _SHARED = planner


def _pool_task(starts: FloatArray, departure: float, arrive_by: float | None) -> list[PathResult]:
    assert _SHARED is not None, "a sweep worker without its planner"
    return route_departure(_SHARED, starts, departure, arrive_by)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def run_sequential(planner: TimedPlanner, request: SweepRequest) -> list[list[PathResult]]:
    """Every departure's routes (``[departure][start]``) in this process, one after another."""
    return [route_departure(planner, request.starts, d, request.arrive_by) for d in request.departures]


def run_pool(
    planner: TimedPlanner, request: SweepRequest, workers: int | None = None, start_method: str = "fork", cancel: CancelFlag | None = None
) -> list[list[PathResult]]:
    """Every departure's routes on a pool of processes that share ``planner``'s lattice: each worker gets it once
    (``fork``: copy-on-write with the compiled kernels, for single-threaded callers such as the CLI; ``spawn``:
    pickled once per worker, for a process with other threads running, where a fork may copy a held lock).
    ``Cancelled`` once ``cancel`` is set (departures not started are dropped; running ones finish)."""
    n_starts = len(request.starts)
    n = min(workers or default_workers(), len(request.departures) * n_starts)
    if n <= 1:
        return run_sequential(planner, request)
    prepare(planner, request)
    with ProcessPoolExecutor(n, mp_context=get_context(start_method), initializer=_install, initargs=(planner,)) as pool:
        # One task per (departure, start): searches differ in length, and 11 departures on 2 workers left one idle
        # for most of a departure at the end; the longest starts' go first, so the short ones fill the end.
        futures = {
            (j, i): pool.submit(_pool_task, request.starts[i : i + 1], d, request.arrive_by)
            for i in longest_first(planner, request.starts)
            for j, d in enumerate(request.departures)
        }
        while wait(futures.values(), timeout=0.2).not_done:
            if cancel is not None and cancel.is_set:
                pool.shutdown(wait=False, cancel_futures=True)
                cancel.check()
        return [[futures[j, i].result()[0] for i in range(n_starts)] for j in range(len(request.departures))]


def longest_first(planner: TimedPlanner, starts: FloatArray) -> list[int]:
    """The starts' indices, the longest search first by its A* bound on the effort left at the start's lattice
    node (then the distance to the goal: the bound is zero on analytic fields)."""
    floor = planner.effort_to_go()
    a = planner.arrays
    i = np.clip(np.rint((starts[:, 0] - a.x0) / a.h).astype(np.int64), 0, a.nx - 1)
    j = np.clip(np.rint((starts[:, 1] - a.y0) / a.h).astype(np.int64), 0, a.ny - 1)
    bound = floor[j * a.nx + i]
    bound = np.where(np.isfinite(bound), bound, 0.0)
    distance = np.hypot(*(starts - np.asarray(planner.world.goal, dtype=np.float64)).T)
    return sorted(range(len(starts)), key=lambda n: (-bound[n], -distance[n]))


def prepare(planner: TimedPlanner, request: SweepRequest) -> None:
    """What every departure's search shares, made once before the planner goes to the workers: the A* bound on
    the effort left and the deadline's time-to-go bound."""
    planner.effort_to_go()
    if request.arrive_by is not None:
        planner.time_to_go()


def _blob_task(planner_bytes: bytes, starts: FloatArray, departure: float, arrive_by: float | None) -> list[PathResult]:
    """A task of a long-lived pool: the planner comes pickled (once per request, unpickled per task in milliseconds)."""
    return route_departure(pickle.loads(planner_bytes), starts, departure, arrive_by)


def run_on_executor(
    executor: Executor, planner: TimedPlanner, request: SweepRequest, cancel: CancelFlag | None = None
) -> list[list[PathResult]]:
    """Every departure's routes on a long-lived pool (the service's, whose workers stay warm: imported and
    compiled once); the lattice is built once here and sent pickled. ``Cancelled`` once ``cancel`` is set
    (departures not started are dropped)."""
    prepare(planner, request)
    blob = pickle.dumps(planner)
    futures = [executor.submit(_blob_task, blob, request.starts, d, request.arrive_by) for d in request.departures]
    while wait(futures, timeout=0.2).not_done:
        if cancel is not None and cancel.is_set:
            for f in futures:
                f.cancel()
            cancel.check()
    return [f.result() for f in futures]


def _arrives(path: PathResult, arrive_by: float | None) -> bool:
    return bool(path.reached) and (arrive_by is None or path.arrival <= arrive_by + 1e-6)


def sweep_entry(path: PathResult, planner: TimedPlanner) -> dict[str, Any]:
    """One (start, departure) of the answer: the route value's object (``Route.public``), as ``/plan`` shows it."""
    return build_route(path, planner.world, planned=True, strategy="timed").public


def sweep_answer(routes: Sequence[Sequence[PathResult]], request: SweepRequest, planner: TimedPlanner) -> dict[str, Any]:
    """``{"departures": [...], "best": [...], "latest": [...]}``: every (start, departure) in start-then-departure
    order; per start (aligned with the starts, ``null`` where none arrives) the least-effort departure that
    arrives (by ``arrive_by``), and the latest one that still arrives by ``arrive_by`` (``latest`` is empty without it)."""
    departures: list[dict[str, Any]] = []
    best: list[dict[str, Any] | None] = []
    latest: list[dict[str, Any] | None] = []
    for i in range(len(request.starts)):
        column = [routes[j][i] for j in range(len(request.departures))]
        entries = [sweep_entry(p, planner) for p in column]
        departures.extend(entries)
        arriving = [j for j, p in enumerate(column) if _arrives(p, request.arrive_by)]
        best.append(entries[min(arriving, key=lambda j: (column[j].effort, j))] if arriving else None)
        if request.arrive_by is not None:
            latest.append(entries[max(arriving)] if arriving else None)
    return {"departures": departures, "best": best, "latest": latest}
