"""Route queries: a trained policy's paths (with effort_ratio against the planner), the planner's
own routes, and zero-shot evaluations on a perturbed field.

A succeeded job never changes, and greedy rollouts and planner routes are deterministic, so
everything here is cached in memory: the job's world and policy, one planner per navigation
problem, and each start's finished route.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from app.domain.algorithms.cancel import CancelFlag
from app.domain.algorithms.planner import Planner
from app.domain.algorithms.policy import AnyPolicy, policy_from_bytes
from app.domain.algorithms.strategies import ALL, ALL_ORDER, Strategy, plan_routes, scored_plan
from app.domain.algorithms.work import strategy_work
from app.domain.errors import InvalidInput
from app.domain.experiments import Scenario, attach_effort_ratios, parse_departure, perturb_vortex
from app.domain.fields.lamb import LambField
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.world import World
from app.domain.routes import Route, build_route
from app.domain.routes.provenance import provenance
from app.schemas.fields import PlanRequest
from app.services import heap
from app.services.cache import BuildOnceLRU
from app.services.errors import Conflict
from app.services.fields import flow_of, get_field
from app.services.jobs import get_job
from app.services.limits import check_route_points
from app.services.plan_work import check_build_work, check_strategy_work
from app.services.problems import check_starts, metric_points, resolve_field, resolve_problem, world_for
from app.services.sources import geo_frame
from app.services.worlds import WorldSpec
from app.settings import Settings
from app.storage.blobs import get_blob
from app.storage.models import FieldRecord, JobRecord, JobStatus
from app.storage.unit_of_work import read

RESULT_CACHE_SIZE = 50_000
POINT_BYTES = 200
"""Estimated memory of one cached route point: numpy coordinates, the JSON-ready lists and lon/lat."""
Start = tuple[float, float]


PLANNER_CACHE_BYTES = 256 * 1024 * 1024
"""Memory for built planners: a fine step's search keeps about 7 MB, so a count alone (``cache_size``) let 64 of them hold 450 MB."""


def planner_bytes(planner: Planner) -> int:
    """Estimated memory of a built planner: its search keeps 13 bytes a lattice node (cost, successor, free)."""
    return 1000 + 13 * planner.nx * planner.ny


def path_bytes(path: PathResult | Route) -> int:
    """Estimated memory of a cached route (its points dominate)."""
    return 1000 + POINT_BYTES * len(path.points)


@dataclass(frozen=True)
class JobContext:
    """What routing a succeeded job needs, loaded once."""

    job_id: str
    algorithm: str
    field_id: str
    spec: WorldSpec
    world: World
    policy: AnyPolicy
    geo: GeoFrame | None
    default_starts: tuple[Start, ...]
    source: dict[str, Any]
    """The field's source, as ``provenance`` states it (``field_source``)."""


def planner_key(field_id: str, spec: WorldSpec) -> tuple[Any, ...]:
    """The navigation problem on a stored field: a job's routes and ``/plan`` on the same inputs share its planner."""
    return ("field", field_id, spec)


def field_source(field: FieldRecord) -> dict[str, Any]:
    """A stored field's source for ``provenance``: its name and spec (a file's sha256, a CMEMS dataset id and version
    with the snapshot's key, or the analytic parameters), without the default starts."""
    return {"name": field.name, **{key: value for key, value in field.spec.items() if key != "starts"}}


def world_spec_of(job: JobRecord) -> WorldSpec:
    return WorldSpec(
        goal=(float(job.goal[0]), float(job.goal[1])),
        obstacles=tuple(tuple((float(x), float(y)) for x, y in p) for p in job.obstacles),
        speed=float(job.vessel["speed"]),
        step_length=float(job.vessel["step_length"]),
        goal_radius=job.goal_radius,
        max_steps=job.max_steps,
        speeds=tuple(float(v) for v in job.vessel.get("speeds") or ()),
        max_through_water=None if job.vessel.get("max_through_water") is None else float(job.vessel["max_through_water"]),
    )


def parse_arrive_by(value: Any, flow: Any, strategy: Strategy) -> float | None:
    """``arrive_by`` as field seconds (ISO on geographic fields, s on metric ones; it may lie past the data); it needs ``timed``."""
    if value is None:
        return None
    if strategy is not Strategy.TIMED:
        raise InvalidInput("arrive_by", "needs strategy timed (the time-dependent search meets the deadline)")
    return parse_departure(value, flow, "arrive_by", in_data=False)


def route_public(path: PathResult, world: World, planned: bool = False, strategy: str | None = None) -> Route:
    """A route as ``PathPublic`` (app/schemas/paths.py) says, as the one route value (``app.domain.routes``)."""
    return build_route(path, world, planned, strategy)


class RouteService:
    """Per-process caches and the three route use-cases."""

    def __init__(self, sessions: sessionmaker[Session], settings: Settings) -> None:
        self.sessions = sessions
        """Opened only to load a job's context: a warm query never touches the database."""
        self.max_starts = settings.max_starts
        self.max_plan_work = settings.max_plan_work
        self.max_route_points = settings.max_route_points
        self._jobs: BuildOnceLRU[JobContext] = BuildOnceLRU(settings.cache_size)
        self._planners: BuildOnceLRU[Planner] = BuildOnceLRU(settings.cache_size, planner_bytes, PLANNER_CACHE_BYTES)
        half = settings.route_cache_bytes // 2
        self._planned: BuildOnceLRU[PathResult] = BuildOnceLRU(RESULT_CACHE_SIZE, path_bytes, half)
        self._rolled: BuildOnceLRU[Route] = BuildOnceLRU(RESULT_CACHE_SIZE, path_bytes, half)

    def job_context(self, job_id: str) -> JobContext:
        """The routing context of a succeeded job (404 unknown, 409 not succeeded)."""
        cached = self._jobs.peek(job_id)
        if cached is not None:
            return cached

        def build() -> JobContext:
            with self.sessions() as session:
                job = get_job(session, job_id)
                if job.status != JobStatus.SUCCEEDED.value or job.policy_blob_id is None:
                    raise Conflict(f"job {job_id} is {job.status}; paths need a succeeded job")
                field = get_field(session, job.field_id)
                flow = flow_of(session, field)
                spec = world_spec_of(job)
                starts = tuple((float(x), float(y)) for x, y in field.spec.get("starts", []))
                with read(session):
                    data = get_blob(session, job.policy_blob_id)
                try:
                    policy = policy_from_bytes(data)
                except (InvalidInput, zipfile.BadZipFile, EOFError, TypeError, IndexError) as exc:
                    # A damaged blob: the job cannot answer, the request was fine.
                    raise Conflict(f"job {job_id}'s stored policy cannot be read ({type(exc).__name__}); train it again") from None
            return JobContext(job.id, job.algorithm, field.id, spec, world_for(field.id, flow, spec), policy, geo_frame(flow), starts, field_source(field))

        return self._jobs.get(job_id, build)

    def job_provenance(self, job_id: str, request: Any) -> dict[str, Any]:
        """The ``provenance`` of an answer about the job's routes for ``request``."""
        ctx = self.job_context(job_id)
        return provenance(ctx.field_id, ctx.source, ctx.world.flow, request)

    def plan_provenance(self, session: Session, field_id: str, request: Any) -> dict[str, Any]:
        """The ``provenance`` of a ``/plan`` answer on a stored field for ``request``."""
        field = get_field(session, field_id)
        return provenance(field.id, field_source(field), flow_of(session, field), request)

    def is_warm(self, job_id: str, starts: int, inline_points: int) -> bool:
        """Whether ``job_paths`` would only compute at most ``inline_points`` route points: the job's
        context and its planner are loaded, and starts x max_steps is small."""
        ctx = self._jobs.peek(job_id)
        return (
            ctx is not None
            and starts * ctx.spec.max_steps <= inline_points
            and self._planners.peek(planner_key(ctx.field_id, ctx.spec)) is not None
        )

    def _planner(self, key: Any, world: World) -> Planner:
        """One planner per navigation problem, its search built once (concurrent requests wait for it),
        refused up front when its estimated build cost is over ``max_plan_work``."""

        def build() -> Planner:
            planner = Planner(world)
            check_build_work(self.max_plan_work, planner)
            planner.prepare()
            heap.trim()  # the search's queues and node arrays are free now; its result stays cached
            return planner

        return self._planners.get(key, build)

    def _planned_routes(
        self,
        key: Any,
        world: World,
        starts: list[Start],
        departure: float,
        strategy: Strategy = Strategy.TIMED,
        cancel: CancelFlag | None = None,
        knobs: tuple[str, str] = ("starts", "vessel.speed"),
        arrive_by: float | None = None,
        reference: list[PathResult] | None = None,
    ) -> list[PathResult]:
        """The reference routes (``timed``, or another strategy) for a departure; a static field's come from one cached search.
        On a time-varying field the missing routes' work is estimated first (``knobs``: the starts' key and what
        a ``replan``'s re-plan count is refused naming), and ``cancel`` stops it. With ``arrive_by`` (s) the
        time-dependent search meets that deadline, on a static field too (time matters to a deadline)."""
        t0 = world.check_departure(departure)
        one_search = world.flow.is_static and arrive_by is None
        if not one_search:
            key = (key, strategy.value, t0, arrive_by)
        check_route_points(self.max_route_points, len(starts), world.max_steps)
        missing = [s for s in dict.fromkeys(starts) if self._planned.peek((key, s)) is None]
        if missing:
            if one_search:
                routes = self._planner(key, world).routes(np.array(missing))
            else:
                check_strategy_work(self.max_plan_work, strategy_work(world, len(missing), strategy), *knobs)
                refs = None if reference is None else [reference[starts.index(m)] for m in missing]
                routes = plan_routes(world, np.array(missing), strategy, t0, cancel, arrive_by, refs)
            for start, path in zip(missing, routes, strict=True):
                self._planned.put((key, start), path)
        paths = [self._lookup(self._planned, (key, s)) for s in starts]
        return [scored_plan(world, replace(p), t0) if one_search else p for p in paths]

    @staticmethod
    def _lookup(cache: BuildOnceLRU[Any], key: Any) -> Any:
        value = cache.peek(key)
        assert value is not None, "evicted between put and get: RESULT_CACHE_SIZE too small for one request"
        return value

    def _policy_routes(
        self,
        key: Any,
        planner_key: Any,
        world: World,
        policy: AnyPolicy,
        starts: list[Start],
        departure: float,
        strategy: Strategy = Strategy.TIMED,
        cancel: CancelFlag | None = None,
        starts_key: str = "starts",
        arrive_by: float | None = None,
    ) -> list[Route]:
        check_route_points(self.max_route_points, len(starts), world.max_steps)
        key = (key, departure, strategy.value, arrive_by)
        missing = [s for s in dict.fromkeys(starts) if self._rolled.peek((key, s)) is None]
        if missing:
            rolled = rollout(world, policy, np.array(missing), departure)
            reference = self._planned_routes(planner_key, world, missing, departure, strategy, cancel, (starts_key, "strategy"), arrive_by)
            paths = attach_effort_ratios(rolled, reference)
            for start, path in zip(missing, paths, strict=True):
                path.arrive_by = arrive_by
                self._rolled.put((key, start), route_public(path, world))
        return [self._lookup(self._rolled, (key, s)) for s in starts]

    def job_paths(
        self,
        job_id: str,
        starts: Any,
        starts_lonlat: Any = None,
        departure: Any = None,
        strategy: str = Strategy.TIMED.value,
        cancel: CancelFlag | None = None,
        arrive_by: Any = None,
    ) -> tuple[list[Route], str]:
        """Greedy routes of the job's policy from each start (m, or lon/lat) leaving at ``departure``, with
        effort_ratio vs the ``strategy`` planner's route (the time-dependent one by default), and the job's algorithm."""
        reference = Strategy.parse(strategy)
        ctx = self.job_context(job_id)
        starts, where = metric_points(ctx.geo, starts, starts_lonlat, "starts", many=True)
        check_starts(ctx.world, starts, self.max_starts, where, ctx.geo)
        points = [(float(x), float(y)) for x, y in starts]
        t0 = ctx.world.start_time if departure is None else parse_departure(departure, ctx.world.flow)  # resolved here, once
        deadline = parse_arrive_by(arrive_by, ctx.world.flow, reference)
        pkey = planner_key(ctx.field_id, ctx.spec)
        routes = self._policy_routes(("job", ctx.job_id), pkey, ctx.world, ctx.policy, points, t0, reference, cancel, where, deadline)
        return routes, ctx.algorithm

    def field_plan(self, session: Session, field_id: str, body: PlanRequest, cancel: CancelFlag | None = None) -> list[Route]:
        """The planner's minimum-effort routes (effort_ratio 1) on a stored field."""
        problem = resolve_problem(session, resolve_field(session, field_id, None), body)  # its read ends before computing
        geo = geo_frame(problem.flow)
        starts, where = metric_points(geo, body.starts, body.starts_lonlat, "starts", many=True)
        check_starts(problem.world, starts, self.max_starts, where, geo)
        points = [(float(x), float(y)) for x, y in starts]
        t0 = problem.world.start_time if body.departure is None else parse_departure(body.departure, problem.flow)  # resolved here, once
        pkey = planner_key(field_id, problem.spec)
        if body.strategy == ALL:  # one timed search: static's and replan's effort_ratio yardstick, and timed's answer
            if body.arrive_by is not None:
                raise InvalidInput("arrive_by", "needs strategy timed (the time-dependent search meets the deadline)")
            timed = self._planned_routes(pkey, problem.world, points, t0, Strategy.TIMED, cancel, (where, "vessel.speed"))
            return [
                route_public(p, problem.world, planned=True, strategy=s.value)
                for s in ALL_ORDER
                for p in (timed if s is Strategy.TIMED else self._planned_routes(pkey, problem.world, points, t0, s, cancel, (where, "vessel.speed"), None, timed))
            ]
        strategy = Strategy.parse(body.strategy)
        deadline = parse_arrive_by(body.arrive_by, problem.flow, strategy)
        routes = self._planned_routes(pkey, problem.world, points, t0, strategy, cancel, (where, "vessel.speed"), deadline)
        return [route_public(p, problem.world, planned=True, strategy=body.strategy) for p in routes]

    def evaluate(
        self, job_id: str, move_vortex: int, percent: float, starts: Any, starts_lonlat: Any = None, cancel: CancelFlag | None = None
    ) -> tuple[list[Route], dict[str, Any]]:
        """Zero-shot: the job's frozen policy on its field with vortex ``move_vortex`` moved by ``percent`` %
        (from ``starts`` m, ``starts_lonlat``, or the field's default starts)."""
        ctx = self.job_context(job_id)
        where = "starts"
        if starts is None and starts_lonlat is None:
            if not ctx.default_starts:
                raise InvalidInput("starts", "required: the job's field has no default starts")
            starts = list(ctx.default_starts)
        else:
            starts, where = metric_points(ctx.geo, starts, starts_lonlat, "starts", many=True)
        base = ctx.world
        scenario = Scenario(
            "evaluation",
            base.flow,
            base.goal,
            np.array(starts, dtype=np.float64),
            base.vessel,
            base.polygons,
            base.goal_radius,
            base.max_steps,
        )
        moved = perturb_vortex(scenario, move_vortex, percent).flow
        assert isinstance(moved, LambField)
        key = ("perturbed", ctx.field_id, ctx.spec, move_vortex, float(percent))
        world = world_for(f"{ctx.field_id}:v{move_vortex}:{float(percent)!r}", moved, ctx.spec)
        check_starts(world, starts, self.max_starts, where, ctx.geo)
        points = [(float(x), float(y)) for x, y in starts]
        paths = self._policy_routes(("eval", ctx.job_id, move_vortex, float(percent)), key, world, ctx.policy, points, world.start_time, Strategy.TIMED, cancel, where)
        field = {
            "source": "lamb",
            "bounds": moved.bounds.to_dict(),
            "vortices": [
                {"x": v.x, "y": v.y, "delta": v.delta, "gamma": v.gamma, **({"drift": [v.drift_u, v.drift_v]} if v.drift_u or v.drift_v else {})}
                for v in moved.vortices
            ],
        }
        return paths, field
