"""A navigation problem: field + obstacles + goal + vessel, and its compiled-kernel arrays."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray, FlowField, max_flow_speed, start_time
from app.domain.fields.gridded import GriddedField
from app.domain.fields.lamb import LambField
from app.domain.navigation import kernels as k
from app.domain.navigation.obstacles import ObstacleMap, Polygon
from app.domain.navigation.vessel import Actions, Vessel, headings

DEFAULT_MAX_STEPS = 200
DEFAULT_LAMBDA = 5.0


class WorldArrays(NamedTuple):
    """The world as the compiled kernels see it, one argument (see ``kernels`` for each array)."""

    vort: FloatArray
    grid: FloatArray
    gtimes: FloatArray
    ggeom: FloatArray
    obst: np.ndarray
    ogeom: FloatArray
    params: FloatArray
    dirs: FloatArray


class Legs(NamedTuple):
    """What each step of a route costs and when it runs, made once by whatever made the route (the
    rollout from its own steps, a planner from its polyline) and handed to the route value."""

    effort: FloatArray
    """m^2/s of each step (k - 1,)."""
    time: FloatArray
    """s after departure at each point (k,): the clock ``effort`` ran on."""
    need: FloatArray
    """Through-water speed (m/s) each step (k - 1,) needs."""

    @property
    def max_need(self) -> float:
        """The largest through-water speed (m/s) any step needs (0 for a route of no steps)."""
        return float(self.need.max()) if self.need.size else 0.0


def obstacle_cell(bounds: Bounds, vessel: Vessel, flow: FlowField) -> float:
    """Raster cell: a tenth of a step, and no coarser than a gridded field's spacing."""
    cell = vessel.step_length / 10.0
    if isinstance(flow, GriddedField):
        cell = min(cell, *flow.spacing)
    # Keep the raster within ~4 M cells on very large regions.
    cell = max(cell, math.sqrt(bounds.width * bounds.height / 4e6))
    return cell


@dataclass(frozen=True)
class World:
    """Everything a vessel's episode depends on (SPEC 1)."""

    flow: FlowField
    goal: tuple[float, float]
    vessel: Vessel
    polygons: tuple[Polygon, ...] = ()
    goal_radius: float | None = None
    max_steps: int = DEFAULT_MAX_STEPS
    goal_lambda: float = DEFAULT_LAMBDA
    obstacles: ObstacleMap = field(init=False)

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise InvalidInput("max_steps", "must be at least 1")
        radius = self.vessel.step_length if self.goal_radius is None else self.goal_radius
        if not math.isfinite(radius) or radius <= 0:
            raise InvalidInput("goal_radius", "must be a positive finite number")
        object.__setattr__(self, "goal_radius", float(radius))
        land = self.flow if isinstance(self.flow, GriddedField) else None
        cell = obstacle_cell(self.bounds, self.vessel, self.flow)
        object.__setattr__(self, "obstacles", ObstacleMap.build(self.bounds, cell, self.polygons, land))
        self.check_free("goal", np.asarray(self.goal, dtype=np.float64))

    @property
    def bounds(self) -> Bounds:
        return self.flow.bounds

    @property
    def actions(self) -> Actions:
        """Each action index's heading and ground speed (headings x speeds): every learner and planner reads this."""
        return self.vessel.actions

    @property
    def n_actions(self) -> int:
        return self.vessel.n_actions

    @property
    def start_time(self) -> float:
        """The field's first time (s): the default departure."""
        return start_time(self.flow)

    @staticmethod
    def check_departure(departure: float) -> float:
        """A departure s as the domain takes it: a number, resolved at the edge (a request's, a scenario's,
        the CLI's, or the field's first time, ``start_time``), and finite."""
        if not math.isfinite(departure):
            raise InvalidInput("departure", "must be a finite time")
        return float(departure)

    def beyond_data(self, departure: float, duration: float) -> float:
        """Seconds of a voyage from ``departure`` lasting ``duration`` s that run past the field's last time."""
        return max(0.0, departure + duration - max(self.flow.end_time, departure))

    def snapshot(self, t: float) -> World:
        """This world with its field frozen at ``t`` s (what a planner on one forecast snapshot sees)."""
        if self.flow.is_static:
            return self
        return World(self.flow.snapshot(t), self.goal, self.vessel, self.polygons, self.goal_radius, self.max_steps, self.goal_lambda)

    @property
    def radius(self) -> float:
        assert self.goal_radius is not None
        return self.goal_radius

    @cached_property
    def v_fm(self) -> float:
        """Largest flow speed over the workspace (m/s)."""
        return max_flow_speed(self.flow)

    @cached_property
    def scale_table(self) -> tuple[FloatArray, FloatArray]:
        """The frame's scale factor ``k(y)`` and its geometry [y0, dy], as the kernels take it (after the
        scalars in ``params``): a table over the workspace's northings on a geographic field, the constant 1 on a metric one."""
        geo = getattr(self.flow, "geo", None)
        if geo is None:
            return np.ones(1), np.array([0.0, 1.0])
        return geo.scale_table(self.bounds.y_min, self.bounds.y_max)  # type: ignore[no-any-return]

    @property
    def scale_range(self) -> tuple[float, float]:
        """The least and largest ``k`` over the workspace: a ground metre is ``k`` frame metres."""
        table = self.scale_table[0]
        return float(table.min()), float(table.max())

    @property
    def collision_spacing(self) -> float:
        """Frame metres between collision samples along any segment: <= step/10 on the ground and <= the raster cell (SPEC 1)."""
        return min(self.obstacles.cell, self.vessel.step_length * self.scale_range[0] / 10)

    @property
    def collision_samples(self) -> int:
        """Samples per step: spacing <= step/10 and <= the raster cell (SPEC 1) for the longest step in the frame."""
        return max(10, math.ceil(self.vessel.step_length * self.scale_range[1] / self.obstacles.cell))

    def ground_lengths(self, points: FloatArray) -> FloatArray:
        """Ground metres of each leg of a polyline (k, 2) of frame metres (the kernels' midpoint rule over ``1 / k``)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        frame = np.hypot(*np.diff(p, axis=0).T)
        kscale, kgeom = self.scale_table
        if kscale.size == 1:
            return np.asarray(frame / kscale[0])
        t = (np.arange(k.EFFORT_SAMPLES) + 0.5) / k.EFFORT_SAMPLES
        ys = p[:-1, 1:2] + t[None, :] * np.diff(p[:, 1])[:, None]
        scale = np.interp(ys, kgeom[0] + kgeom[1] * np.arange(kscale.size), kscale)
        return np.asarray(frame * (1.0 / scale).mean(axis=1))

    def check_free(self, name: str, point: FloatArray) -> None:
        """Raise ``InvalidInput`` unless ``point`` (2,) is finite, inside and not blocked."""
        p = np.asarray(point, dtype=np.float64).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise InvalidInput(name, "must be a finite [x, y] pair")
        if not self.bounds.contains(p[None])[0]:
            raise InvalidInput(name, f"({p[0]:g}, {p[1]:g}) is outside the workspace")
        if self.obstacles.is_blocked(p[None])[0]:
            raise InvalidInput(name, f"({p[0]:g}, {p[1]:g}) is inside an obstacle or on land")

    def check_all_free(self, name: str, points: FloatArray) -> None:
        """``check_free`` of every point (n, 2) in one vectorised pass; the error names ``name[i]``, the first bad one."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        finite = np.asarray(np.isfinite(p).all(axis=1), dtype=np.bool_)
        bad = ~finite | ~self.bounds.contains(p) | self.obstacles.is_blocked(np.where(finite[:, None], p, 0.0))
        if bad.any():
            i = int(np.argmax(bad))
            self.check_free(f"{name}[{i}]", p[i])

    @cached_property
    def arrays(self) -> WorldArrays:
        b = self.bounds
        if isinstance(self.flow, LambField):
            va = self.flow.vortex_array
            vort = np.column_stack([va[:, 0], va[:, 1], 1.0 / va[:, 2] ** 2, va[:, 3] / (2 * np.pi), self.flow.drift_array])
            grid = np.zeros((1, 2, 1, 1))
            gtimes = np.zeros(1)
            ggeom = np.array([0.0, 0.0, 1.0, 1.0])
        elif isinstance(self.flow, GriddedField):
            vort = np.zeros((0, 6))
            grid = np.ascontiguousarray(self.flow.water_uv)
            gtimes = self.flow.time_axis
            ggeom = self.flow.kernel_geometry
        else:
            raise TypeError(f"no compiled kernel for {type(self.flow).__name__}")
        params = np.zeros(k.P_COUNT)
        params[[k.P_XMIN, k.P_XMAX, k.P_YMIN, k.P_YMAX]] = b.as_array()
        params[k.P_GX], params[k.P_GY] = self.goal
        params[k.P_GOAL_RADIUS] = self.radius
        params[k.P_SPEED] = self.vessel.speed
        params[k.P_STEP] = self.vessel.step_length
        params[k.P_KAPPA] = self.vessel.kappa
        params[k.P_BETA] = self.vessel.beta
        params[k.P_VFM] = self.v_fm
        params[k.P_MAX_STEPS] = self.max_steps
        params[k.P_LAMBDA] = self.goal_lambda
        params[k.P_COLLISION_SAMPLES] = self.collision_samples
        params[k.P_T0] = self.start_time
        limit = self.vessel.max_through_water
        params[k.P_MAX_TW2] = k.NO_LIMIT2 if limit is None else limit * limit
        params[k.P_N_SPEEDS] = len(self.vessel.speed_set)
        act = self.actions
        dirs = np.column_stack([headings()[act.heading], act.speed])
        return WorldArrays(
            np.ascontiguousarray(vort, dtype=np.float64),
            grid.astype(np.float64),
            np.ascontiguousarray(gtimes, dtype=np.float64),
            ggeom.astype(np.float64),
            np.ascontiguousarray(self.obstacles.blocked),
            self.obstacles.geometry,
            np.concatenate([params, self.scale_table[1], self.scale_table[0]]),
            np.ascontiguousarray(dirs),
        )

    def leg_speeds(self, points: FloatArray, speeds: FloatArray | None = None) -> FloatArray:
        """Ground speed (k - 1,) of each leg of a route's points (k, 2): ``speeds``, or the vessel's ``speed`` on every leg."""
        n = max(np.asarray(points).reshape(-1, 2).shape[0] - 1, 0)
        if speeds is None:
            return np.full(n, self.vessel.speed)
        out = np.ascontiguousarray(speeds, dtype=np.float64).reshape(-1)
        if out.shape[0] != n:
            raise ValueError(f"{out.shape[0]} leg speeds for {n} legs")
        return out

    def polyline_effort(self, points: FloatArray, departure: float, speeds: FloatArray | None = None) -> float:
        """Effort of following ``points`` (k, 2) m from ``departure`` s, leg i at ``speeds[i]`` (default the vessel's
        speed): the SPEC 1 integral through time."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        return float(k.polyline_effort(self.arrays, p, float(departure), self.leg_speeds(p, speeds)))

    def legs(self, points: FloatArray, departure: float, speeds: FloatArray | None = None) -> Legs:
        """A planned polyline's ``Legs`` (k, 2) m leaving at ``departure`` s, leg i at ``speeds[i]`` (default the
        vessel's speed): each leg takes its ground length over its speed. Made once, by the planner that drew it."""
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        v = self.leg_speeds(p, speeds)
        times = np.asarray(k.point_times(self.arrays, p, float(departure), v))
        return Legs(np.asarray(k.step_efforts(self.arrays, p, times, v)), times - departure, self.step_needs(p, times, v))

    def step_needs(self, points: FloatArray, times: FloatArray, speeds: FloatArray) -> FloatArray:
        """Through-water speed (k - 1,) m/s each step of a route (k, 2) m needs, its points reached at field
        ``times`` (k,) s (the route's own clock) and step i at ground ``speeds[i]``."""
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return np.asarray(k.step_needs(self.arrays, p, np.ascontiguousarray(times, dtype=np.float64), np.ascontiguousarray(speeds, dtype=np.float64)))

    def segment_blocked(self, a_xy: FloatArray, b_xy: FloatArray) -> bool:
        """Dense collision test of one segment (spacing no coarser than the raster)."""
        length = float(np.hypot(*(np.asarray(b_xy) - np.asarray(a_xy))))
        n = max(1, math.ceil(length / self.collision_spacing))
        return bool(k.segment_blocked(self.arrays, a_xy[0], a_xy[1], b_xy[0], b_xy[1], n))
