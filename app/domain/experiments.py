"""Scenarios (the JSON of ``shared/scenarios``), the zero-shot perturbation, seed statistics."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from app.domain.data_span import check_in_data
from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray, FlowField, is_geographic_flow, start_time
from app.domain.fields.lamb import LambField, Vortex
from app.domain.geo import resolve_geographic_keys
from app.domain.navigation.defaults import ProblemDefaults, problem_defaults
from app.domain.navigation.obstacles import Polygon, validate_polygon
from app.domain.navigation.paths import PathResult
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import DEFAULT_MAX_STEPS, World


@dataclass(frozen=True)
class Scenario:
    """A field, obstacles, a goal and evaluation starts, in the local metric frame (m)."""

    name: str
    flow: FlowField
    goal: tuple[float, float]
    starts: FloatArray
    vessel: Vessel
    polygons: tuple[Polygon, ...] = ()
    goal_radius: float | None = None
    max_steps: int = DEFAULT_MAX_STEPS
    defaults: ProblemDefaults | None = None
    """What the problem gets where the scenario is silent (episodes, tabular grid): see ``navigation.defaults``."""
    departure: float = 0.0
    """Field time (s; UNIX s on geographic fields) the routes leave at: ``parse_scenario`` resolves an absent one
    to the field's first time, once (an analytic field's first time is 0)."""

    @cached_property
    def world(self) -> World:
        return World(self.flow, self.goal, self.vessel, self.polygons, self.goal_radius, self.max_steps)


def _number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InvalidInput(field, "must be a finite number")
    return float(value)


def _point(value: Any, field: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise InvalidInput(field, "must be an [x, y] pair")
    return _number(value[0], field), _number(value[1], field)


def parse_departure(value: Any, flow: FlowField, field: str = "departure", in_data: bool = True) -> float:
    """A departure: an ISO time on geographic fields (-> UNIX s), seconds on metric ones; with ``in_data``
    refused outside the data's span (``data_span``: what an answer may stand on)."""
    if is_geographic_flow(flow):
        if not isinstance(value, str):
            raise InvalidInput(field, "must be an ISO-8601 time on a geographic field, e.g. 2024-01-02T00:00:00Z")
        from app.domain.fields.netcdf import parse_time, unix_seconds

        t = unix_seconds(parse_time(value, field))
    else:
        t = _number(value, field)
    return check_in_data(t, flow, field) if in_data else t


def parse_scenario(data: Any, base_dir: Path = Path(".")) -> Scenario:
    """Validate a scenario document; every error names the offending field."""
    if not isinstance(data, dict):
        raise InvalidInput("scenario", "must be a JSON object")
    name = str(data.get("name", "scenario"))
    data = resolve_geographic_keys(data)
    if "field" in data:
        spec = data["field"]
        if not isinstance(spec, dict) or "netcdf" not in spec:
            raise InvalidInput("scenario.field", 'unsupported field; known: {"netcdf": FILE, "bbox": [...], "time": ...}')
        from app.domain.fields.netcdf import scenario_field  # xarray loads only for real-data scenarios

        flow: FlowField = scenario_field(spec, base_dir)
    else:
        raw_bounds = data.get("bounds")
        if not isinstance(raw_bounds, dict):
            raise InvalidInput("scenario.bounds", "missing: needs x_min, x_max, y_min, y_max")
        try:
            bounds = Bounds(*(_number(raw_bounds.get(key), f"scenario.bounds.{key}") for key in ("x_min", "x_max", "y_min", "y_max")))
        except InvalidInput as exc:
            raise InvalidInput(exc.field if exc.field.startswith("scenario") else "scenario.bounds", exc.reason) from None
        raw_vortices = data.get("vortices")
        if not isinstance(raw_vortices, list):
            raise InvalidInput("scenario.vortices", "missing: a list of {x, y, delta, gamma}")
        vortices = []
        for i, v in enumerate(raw_vortices):
            if not isinstance(v, dict):
                raise InvalidInput(f"scenario.vortices[{i}]", "must be an object {x, y, delta, gamma}")
            values = [_number(v.get(key), f"scenario.vortices[{i}].{key}") for key in ("x", "y", "delta", "gamma")]
            if values[2] <= 0:
                raise InvalidInput(f"scenario.vortices[{i}].delta", "must be positive")
            drift = _point(v["drift"], f"scenario.vortices[{i}].drift") if "drift" in v else (0.0, 0.0)
            vortices.append(Vortex(values[0], values[1], values[2], values[3], drift[0], drift[1]))
        flow = LambField(bounds, tuple(vortices))
    raw_obstacles = data.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise InvalidInput("scenario.obstacles", "must be a list of polygons")
    polygons = tuple(validate_polygon(f"scenario.obstacles[{i}]", p) for i, p in enumerate(raw_obstacles))
    vessel_spec = data.get("vessel", {}) or {}
    if not isinstance(vessel_spec, dict):
        raise InvalidInput("scenario.vessel", "must be an object {speed, step_length}")
    raw_speeds = vessel_spec.get("speeds")
    if raw_speeds is not None and (not isinstance(raw_speeds, list) or not raw_speeds):
        raise InvalidInput("scenario.vessel.speeds", "must be a non-empty list of ground speeds (m/s)")
    speeds = tuple(_number(v, f"scenario.vessel.speeds[{i}]") for i, v in enumerate(raw_speeds or ()))
    speed = _number(vessel_spec.get("speed", max(speeds) if speeds else 1.0), "scenario.vessel.speed")
    raw_limit = vessel_spec.get("max_through_water")
    limit = None if raw_limit is None else _number(raw_limit, "scenario.vessel.max_through_water")
    given_step = vessel_spec.get("step_length")
    defaults = problem_defaults(flow, None if given_step is None else _number(given_step, "scenario.vessel.step_length"))
    step = defaults.step_length
    try:
        vessel = Vessel(speed=speed, step_length=step, speeds=speeds, max_through_water=limit)
    except InvalidInput as exc:
        raise InvalidInput(f"scenario.{exc.field}", exc.reason) from None
    if "goal" not in data:
        raise InvalidInput("scenario.goal", "missing: an [x, y] pair")
    goal = _point(data["goal"], "scenario.goal")
    raw_starts = data.get("starts", [])
    if not isinstance(raw_starts, list):
        raise InvalidInput("scenario.starts", "must be a list of [x, y] pairs")
    starts = np.array([_point(s, f"scenario.starts[{i}]") for i, s in enumerate(raw_starts)], dtype=np.float64).reshape(-1, 2)
    goal_radius = data.get("goal_radius")
    max_steps = data.get("max_steps", defaults.max_steps)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise InvalidInput("scenario.max_steps", "must be a positive integer")
    departure = start_time(flow) if data.get("departure") is None else parse_departure(data["departure"], flow, "scenario.departure")
    scenario = Scenario(
        name,
        flow,
        goal,
        starts,
        vessel,
        polygons,
        None if goal_radius is None else _number(goal_radius, "scenario.goal_radius"),
        max_steps,
        defaults,
        departure,
    )
    try:
        world = scenario.world
    except InvalidInput as exc:
        raise InvalidInput(f"scenario.{exc.field}", exc.reason) from None
    world.check_all_free("scenario.starts", starts)
    return scenario


def load_scenario(path: Path) -> Scenario:
    """Read and validate a scenario file."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise InvalidInput("scenario", f"cannot read {path}: {exc.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInput("scenario", f"{path} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return parse_scenario(data, Path(path).parent)


def perturb_vortex(scenario: Scenario, vortex: int, percent: float) -> Scenario:
    """Exp 3/4: move vortex ``vortex`` (1-based) away from the others' centroid by ``percent`` %.

    The shift is ``percent / 100`` times the vortex's distance to the centroid of the other
    vortices, along the line from that centroid through the vortex (paper IV-B).
    """
    flow = scenario.flow
    if not isinstance(flow, LambField):
        raise InvalidInput("move_vortex", "only vortex fields can be perturbed")
    if not 1 <= vortex <= len(flow.vortices):
        raise InvalidInput("move_vortex", f"must be between 1 and {len(flow.vortices)}")
    if not math.isfinite(percent):
        raise InvalidInput("percent", "must be a finite number")
    moved = flow.vortices[vortex - 1]
    others = [v for i, v in enumerate(flow.vortices) if i != vortex - 1]
    if others:
        cx = float(np.mean([v.x for v in others]))
        cy = float(np.mean([v.y for v in others]))
    else:
        cx, cy = moved.x, moved.y
    f = percent / 100.0
    new = replace(moved, x=moved.x + f * (moved.x - cx), y=moved.y + f * (moved.y - cy))
    vortices = tuple(new if i == vortex - 1 else v for i, v in enumerate(flow.vortices))
    return replace(scenario, flow=LambField(flow.bounds, vortices))


@dataclass(frozen=True)
class SeedStatistics:
    """Mean, standard deviation and 95 % confidence interval of converged returns over seeds.

    ``per_seed`` are the per-seed converged returns (mean of the last ``fraction`` of episodes);
    the interval is Student-t over seeds. ``episode_mean``/``episode_std`` pool the converged
    episodes of all seeds, like the paper's section IV-A.
    """

    n_seeds: int
    mean: float
    std: float
    ci_low: float
    ci_high: float
    episode_mean: float
    episode_std: float
    per_seed: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_seeds": self.n_seeds,
            "mean": self.mean,
            "std": self.std,
            "ci95": [self.ci_low, self.ci_high],
            "episode_mean": self.episode_mean,
            "episode_std": self.episode_std,
            "per_seed": list(self.per_seed),
        }


def converged_window(returns: FloatArray, fraction: float = 0.1) -> FloatArray:
    """The last ``fraction`` of episodes (at least one), taken as converged."""
    n = max(1, round(len(returns) * fraction))
    return np.asarray(returns[-n:], dtype=np.float64)


def mean_ci95(values: Any) -> tuple[float, float, float, float]:
    """(mean, sample std, 95 % Student-t interval low, high) of per-seed values; a single seed has a zero-width interval."""
    v = np.asarray(values, dtype=np.float64).ravel()
    n = v.size
    mean = float(v.mean())
    std = float(v.std(ddof=1)) if n > 1 else 0.0
    from scipy import stats  # here, not at the top: scipy.stats costs every CLI process ~2 s of import

    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else 0.0
    return mean, std, mean - half, mean + half


def seed_statistics(returns_per_seed: list[FloatArray], fraction: float = 0.1) -> SeedStatistics:
    """Statistics of the converged return over seeds (each entry: one seed's episode returns)."""
    if not returns_per_seed:
        raise InvalidInput("seeds", "need at least one seed")
    windows = [converged_window(r, fraction) for r in returns_per_seed]
    per_seed = np.array([w.mean() for w in windows])
    n = per_seed.size
    mean, std, low, high = mean_ci95(per_seed)
    pooled = np.concatenate(windows)
    return SeedStatistics(
        n, mean, std, low, high, float(pooled.mean()), float(pooled.std()), tuple(float(v) for v in per_seed)
    )


def attach_effort_ratios(paths: list[PathResult], reference: list[PathResult]) -> list[PathResult]:
    """Set ``effort_ratio = effort / planner effort`` start by start; None where undefined, and for a route
    that did not arrive (its effort stops short of the goal, so a ratio would flatter or mislead)."""
    for path, ref in zip(paths, reference, strict=True):
        path.effort_ratio = path.effort / ref.effort if path.reached and ref.reached and ref.effort > 0 else None
    return paths
