"""A departure sweep's tasks on Ray, for ``app.services.departures`` when its process runs Ray: one task per departure.

The planner (its lattice built once by the service) goes to Ray's object store once, pickled: each
task unpickles its own writable copy (the search fills the planner's edge cache as it goes).
"""

from __future__ import annotations

import pickle
from typing import Any

import ray

from app.domain.algorithms.cancel import CancelFlag
from app.domain.algorithms.departures import SweepRequest, prepare, route_departure
from app.domain.algorithms.timed import TimedPlanner
from app.domain.fields.base import FloatArray
from app.domain.navigation.paths import PathResult

POLL_SECONDS = 0.2


@ray.remote(max_retries=0)
def _departure_task(planner_bytes: bytes, starts: FloatArray, departure: float, arrive_by: float | None) -> list[PathResult]:
    planner: TimedPlanner = pickle.loads(planner_bytes)
    return route_departure(planner, starts, departure, arrive_by)


def run_on_ray(planner: TimedPlanner, request: SweepRequest, cancel: CancelFlag | None = None) -> list[list[Any]]:
    """Every departure's routes as Ray tasks; ``Cancelled`` (and the tasks cancelled) once ``cancel`` is set."""
    prepare(planner, request)
    shared = ray.put(pickle.dumps(planner))
    refs = [_departure_task.remote(shared, request.starts, d, request.arrive_by) for d in request.departures]
    pending = list(refs)
    while pending:
        if cancel is not None and cancel.is_set:
            for ref in pending:
                ray.cancel(ref, force=True)
            cancel.check()
        _, pending = ray.wait(pending, num_returns=len(pending), timeout=POLL_SECONDS)
    return list(ray.get(refs))
