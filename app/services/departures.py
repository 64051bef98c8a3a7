"""``POST /v1/fields/{id}/departures``: the best departure in a window, planned in parallel.

The lattice is built once here and every departure is one task: on Ray when this process runs
it (the embedded worker starts it for its first job, or RAY_ADDRESS joined a cluster: its CPUs are
the service's compute), otherwise on this process's pool of spawned workers, kept warm between
requests (the API process has threads running, so it must not fork). A request does not start Ray itself: a local Ray takes seconds to
start and can fail to on a shared host, and a route query should not wait on either. The request is
refused up front (422 naming ``window`` or ``every``) when its departures would pass the
service's work limit.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

from sqlalchemy.orm import Session

from app.domain.algorithms.cancel import CancelFlag
from app.domain.algorithms.departures import SweepRequest, check_sweep, default_workers, parse_every, run_on_executor, sweep_answer
from app.domain.algorithms.timed import TimedPlanner
from app.domain.algorithms.work import timed_search_work
from app.domain.errors import InvalidInput
from app.domain.experiments import parse_departure
from app.domain.fields.base import FlowField
from app.schemas.departures import DeparturesRequest
from app.services.plan_work import LIMIT
from app.services.problems import check_starts, metric_points, resolve_field, resolve_problem
from app.services.sources import geo_frame
from app.settings import Settings

log = logging.getLogger("flowroute.api")


def _window(raw: Any, flow: FlowField) -> tuple[float, float]:
    lo, hi = (parse_departure(v, flow, "window") for v in raw)
    if hi < lo:
        raise InvalidInput("window", "must be [start, end] with start <= end")
    return lo, hi


def check_sweep_work(limit: int, planner: TimedPlanner, request: SweepRequest) -> None:
    """Refuse a sweep whose searches (departures x starts) would pass ``limit`` work units, saying how many departures fit."""
    search = timed_search_work(planner.world).work
    n_dep, n_starts = len(request.departures), len(request.starts)
    if search * n_dep * n_starts <= limit:
        return
    fits = limit // max(1, search * n_starts)
    raise InvalidInput(
        "every" if fits >= 1 else "window",
        f"{n_dep} departures x {n_starts} starts would need {search * n_dep * n_starts:.3g} units of work, over the limit of "
        f"{limit:.3g} ({LIMIT}); "
        + (
            f"at most {fits} departures fit: a longer step or a shorter window"
            if fits >= 1
            else "fewer starts or a longer vessel.step_length"
        ),
    )


def run_departures(planner: TimedPlanner, request: SweepRequest, cancel: CancelFlag | None = None) -> list[list[Any]]:
    """Every departure's routes: Ray tasks when this process runs Ray, else a spawned process pool."""
    import ray

    on_ray = ray.is_initialized()
    log.info(
        "departures: %d departures x %d starts on %s", len(request.departures), len(request.starts), "ray" if on_ray else "a process pool"
    )
    if on_ray:
        from app.adapters.ray_sweeps import run_on_ray

        return run_on_ray(planner, request, cancel)
    return run_on_executor(sweep_pool(), planner, request, cancel)


_POOL: ProcessPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def sweep_pool() -> ProcessPoolExecutor:
    """The process's pool of sweep workers, started on the first sweep and kept (its workers stay imported and
    compiled); spawned, not forked: the API process has threads running."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ProcessPoolExecutor(default_workers(), mp_context=get_context("spawn"))
        return _POOL


def field_departures(
    session: Session, settings: Settings, field_id: str, body: DeparturesRequest, cancel: CancelFlag | None = None
) -> dict[str, Any]:
    """The sweep's answer (``app.domain.algorithms.departures.sweep_answer``) on a stored field."""
    problem = resolve_problem(session, resolve_field(session, field_id, None), body)  # its read ends before computing
    flow = problem.flow
    geo = geo_frame(flow)
    starts, where = metric_points(geo, body.starts, body.starts_lonlat, "starts", many=True)
    check_starts(problem.world, starts, settings.max_starts, where, geo)
    every = parse_every(body.every)
    arrive_by = None if body.arrive_by is None else parse_departure(body.arrive_by, flow, "arrive_by", in_data=False)
    planner = TimedPlanner(problem.world)
    request = check_sweep(planner, starts, _window(body.window, flow), every, arrive_by)
    check_sweep_work(settings.max_plan_work, planner, request)
    return sweep_answer(run_departures(planner, request, cancel), request, planner)
