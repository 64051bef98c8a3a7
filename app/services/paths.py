"""Route queries: a trained policy's paths (with effort_ratio against the planner), the planner's
own routes, and zero-shot evaluations on a perturbed field.

A succeeded job never changes, and greedy rollouts and planner routes are deterministic, so
everything here is cached in memory: the job's world and policy, one planner per navigation
problem, and each start's finished route.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.policy import AnyPolicy, policy_from_bytes
from app.domain.errors import InvalidInput
from app.domain.experiments import Scenario, attach_effort_ratios, perturb_vortex
from app.domain.fields.lamb import LambField
from app.domain.fields.projection import GeoFrame
from app.domain.geo import xy_to_lonlat
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.world import World
from app.schemas.fields import PlanRequest
from app.services.cache import BuildOnceLRU
from app.services.errors import Conflict
from app.services.fields import flow_of, get_field
from app.services.jobs import get_job
from app.services.problems import check_starts, metric_points, resolve_problem, world_for
from app.services.sources import geo_frame
from app.services.worlds import WorldSpec
from app.storage.blobs import get_blob
from app.storage.models import JobRecord, JobStatus

RESULT_CACHE_SIZE = 50_000
Start = tuple[float, float]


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


def planner_key(field_id: str, spec: WorldSpec) -> tuple[Any, ...]:
    """The navigation problem on a stored field: a job's routes and ``/plan`` on the same inputs share its planner."""
    return ("field", field_id, spec)


def world_spec_of(job: JobRecord) -> WorldSpec:
    return WorldSpec(
        goal=(float(job.goal[0]), float(job.goal[1])),
        obstacles=tuple(tuple((float(x), float(y)) for x, y in p) for p in job.obstacles),
        speed=float(job.vessel["speed"]),
        step_length=float(job.vessel["step_length"]),
        goal_radius=job.goal_radius,
        max_steps=job.max_steps,
    )


def with_lonlat(path: dict[str, Any], geo: GeoFrame | None) -> dict[str, Any]:
    """Add ``lonlat`` (every point) and ``start_lonlat`` on a geographic field."""
    if geo is not None and path["points"]:
        path["lonlat"] = np.round(xy_to_lonlat(geo, np.asarray(path["points"], dtype=np.float64)), 6).tolist()
        path["start_lonlat"] = np.round(xy_to_lonlat(geo, np.asarray([path["start"]], dtype=np.float64))[0], 6).tolist()
    return path


class RouteService:
    """Per-process caches and the three route use-cases."""

    def __init__(self, sessions: sessionmaker[Session], cache_size: int, max_starts: int) -> None:
        self.sessions = sessions
        """Opened only to load a job's context: a warm query never touches the database."""
        self.max_starts = max_starts
        self._jobs: BuildOnceLRU[JobContext] = BuildOnceLRU(cache_size)
        self._planners: BuildOnceLRU[Planner] = BuildOnceLRU(cache_size)
        self._planned: BuildOnceLRU[PathResult] = BuildOnceLRU(RESULT_CACHE_SIZE)
        self._rolled: BuildOnceLRU[dict[str, Any]] = BuildOnceLRU(RESULT_CACHE_SIZE)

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
                policy = policy_from_bytes(get_blob(session, job.policy_blob_id))
            return JobContext(job.id, job.algorithm, field.id, spec, world_for(field.id, flow, spec), policy, geo_frame(flow), starts)

        return self._jobs.get(job_id, build)

    def is_warm(self, job_id: str) -> bool:
        """Whether ``job_paths`` would only compute routes: the job's context and its planner are loaded."""
        ctx = self._jobs.peek(job_id)
        return ctx is not None and self._planners.peek(planner_key(ctx.field_id, ctx.spec)) is not None

    def _planner(self, key: Any, world: World) -> Planner:
        """One planner per navigation problem, its search built once (concurrent requests wait for it)."""
        return self._planners.get(key, lambda: Planner(world).prepare())

    def _planned_routes(self, key: Any, world: World, starts: list[Start]) -> list[PathResult]:
        missing = [s for s in dict.fromkeys(starts) if self._planned.peek((key, s)) is None]
        if missing:
            for start, path in zip(missing, self._planner(key, world).routes(np.array(missing)), strict=True):
                self._planned.put((key, start), path)
        return [self._lookup(self._planned, (key, s)) for s in starts]

    @staticmethod
    def _lookup(cache: BuildOnceLRU[Any], key: Any) -> Any:
        value = cache.peek(key)
        assert value is not None, "evicted between put and get: RESULT_CACHE_SIZE too small for one request"
        return value

    def _policy_routes(
        self, key: Any, planner_key: Any, world: World, policy: AnyPolicy, geo: GeoFrame | None, starts: list[Start]
    ) -> list[dict[str, Any]]:
        missing = [s for s in dict.fromkeys(starts) if self._rolled.peek((key, s)) is None]
        if missing:
            paths = attach_effort_ratios(rollout(world, policy, np.array(missing)), self._planned_routes(planner_key, world, missing))
            for start, path in zip(missing, paths, strict=True):
                self._rolled.put((key, start), with_lonlat(path.to_dict(), geo))
        return [self._lookup(self._rolled, (key, s)) for s in starts]

    def job_paths(self, job_id: str, starts: Any, starts_lonlat: Any = None) -> tuple[list[dict[str, Any]], str]:
        """Greedy routes of the job's policy from each start (m, or lon/lat), with effort_ratio vs the planner,
        and the job's algorithm."""
        ctx = self.job_context(job_id)
        starts, where = metric_points(ctx.geo, starts, starts_lonlat, "starts", many=True)
        check_starts(ctx.world, starts, self.max_starts, where)
        points = [(float(x), float(y)) for x, y in starts]
        return self._policy_routes(("job", ctx.job_id), planner_key(ctx.field_id, ctx.spec), ctx.world, ctx.policy, ctx.geo, points), ctx.algorithm

    def field_plan(self, session: Session, field_id: str, body: PlanRequest) -> list[dict[str, Any]]:
        """The planner's minimum-effort routes (effort_ratio 1) on a stored field."""
        problem = resolve_problem(session, get_field(session, field_id), body)
        session.close()  # end the read before computing: on SQLite a transaction holds the database lock
        geo = geo_frame(problem.flow)
        starts, where = metric_points(geo, body.starts, body.starts_lonlat, "starts", many=True)
        check_starts(problem.world, starts, self.max_starts, where)
        points = [(float(x), float(y)) for x, y in starts]
        routes = self._planned_routes(planner_key(field_id, problem.spec), problem.world, points)
        return [with_lonlat(p.to_dict(), geo) for p in routes]

    def evaluate(
        self, job_id: str, move_vortex: int, percent: float, starts: list[Start] | None
    ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Zero-shot: the job's frozen policy on its field with vortex ``move_vortex`` moved by ``percent`` %."""
        ctx = self.job_context(job_id)
        if starts is None:
            if not ctx.default_starts:
                raise InvalidInput("starts", "required: the job's field has no default starts")
            starts = list(ctx.default_starts)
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
        check_starts(world, starts, self.max_starts)
        points = [(float(x), float(y)) for x, y in starts]
        paths = self._policy_routes(("eval", ctx.job_id, move_vortex, float(percent)), key, world, ctx.policy, ctx.geo, points)
        field = {
            "source": "lamb",
            "bounds": moved.bounds.to_dict(),
            "vortices": [{"x": v.x, "y": v.y, "delta": v.delta, "gamma": v.gamma} for v in moved.vortices],
        }
        return paths, field
