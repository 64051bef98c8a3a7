"""Size caps on what one request may ask for, checked before any expensive work.

Polygon validation is quadratic in a polygon's vertices and a tabular Q-table grows with its
grid, so an unbounded request could hold a worker or the API for minutes or exhaust memory.
Each cap is a setting (``FLOWROUTE_MAX_*``) and a request past one is answered 422 naming the
field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.tabular import TabularConfig
from app.domain.errors import InvalidInput
from app.settings import Settings


def _is_position(value: Any) -> bool:
    """Any non-empty list of numbers counts (a position with extra elements is refused later, but
    counted here first, so no ring escapes the caps)."""
    return isinstance(value, list | tuple) and len(value) >= 1 and all(isinstance(c, int | float) for c in value)


def _rings(value: Any, where: str) -> list[tuple[str, int]]:
    """(name, vertex count) of every ring (a list of positions) anywhere inside ``value``."""
    if isinstance(value, dict):
        return [ring for key, item in value.items() for ring in _rings(item, f"{where}.{key}")]
    if not isinstance(value, list | tuple) or not value:
        return []
    if all(_is_position(p) for p in value):
        return [(where, len(value))]
    return [ring for i, item in enumerate(value) for ring in _rings(item, f"{where}[{i}]")]


def check_obstacles(settings: Settings, obstacles: Any, where: str = "obstacles") -> None:
    """Meter polygons or GeoJSON: at most ``max_polygon_vertices`` per ring, ``max_obstacle_vertices`` in all."""
    total = 0
    for name, count in _rings(obstacles, where):
        if count > settings.max_polygon_vertices:
            raise InvalidInput(
                name, f"a polygon has at most {settings.max_polygon_vertices} vertices (FLOWROUTE_MAX_POLYGON_VERTICES), got {count}"
            )
        total += count
    if total > settings.max_obstacle_vertices:
        raise InvalidInput(
            where, f"at most {settings.max_obstacle_vertices} vertices in all (FLOWROUTE_MAX_OBSTACLE_VERTICES), got {total}"
        )


def check_state_grid(settings: Settings, hyperparameters: dict[str, Any]) -> None:
    """The tabular state grid ``grid_x * grid_y`` within ``max_grid_cells`` (the Q-table is 16 floats a cell)."""
    default = TabularConfig()
    nx, ny = hyperparameters.get("grid_x", default.grid_x), hyperparameters.get("grid_y", default.grid_y)
    if not all(isinstance(n, int) and not isinstance(n, bool) for n in (nx, ny)):
        return  # the algorithm's own config check names the malformed value
    if nx * ny > settings.max_grid_cells:
        raise InvalidInput(
            "hyperparameters.grid_x", f"grid_x * grid_y is {nx * ny}; at most {settings.max_grid_cells} cells (FLOWROUTE_MAX_GRID_CELLS)"
        )


def planner_work(planner: Planner) -> int:
    """Estimated cost of a planner build: lattice nodes x edges per node x collision samples per edge."""
    mean_edge = planner.cell * float(np.mean(np.hypot(planner.offsets[:, 0], planner.offsets[:, 1])))
    samples = max(1, math.ceil(mean_edge / planner.world.collision_spacing))
    return planner.nx * planner.ny * len(planner.offsets) * samples


def check_planner_work(limit: int, planner: Planner) -> None:
    """Refuse a planner whose build would hold a core for long (a tiny ``vessel.step_length`` on a large field)."""
    work = planner_work(planner)
    if work > limit:
        step = planner.world.vessel.step_length
        needed = f"{work:.3g}" if work < 10**300 else "over 1e300"  # a float cannot hold it: 1e-300 m steps
        raise InvalidInput(
            "vessel.step_length",
            f"{step:g} m is too fine for this field: the planner would need {needed} collision samples, "
            f"over the limit of {limit:.3g} (FLOWROUTE_MAX_PLAN_WORK); use a longer step",
        )


def check_route_points(limit: int, starts: int, max_steps: int) -> None:
    """An answer holds up to starts x max_steps points: bound it before rolling out."""
    if starts * max_steps > limit:
        raise InvalidInput(
            "max_steps",
            f"{starts} starts x max_steps {max_steps} = {starts * max_steps} route points, over the limit of {limit} "
            "(FLOWROUTE_MAX_ROUTE_POINTS); ask for fewer starts or fewer steps",
        )


def check_field_samples(limit: int, bounds: Any) -> None:
    """The speed scan samples 400 points per shorter side: elongated bounds (1e5 x 1 m) would need
    billions; refuse them before anything is allocated."""
    width, height = float(bounds["x_max"]) - float(bounds["x_min"]), float(bounds["y_max"]) - float(bounds["y_min"])
    if not (math.isfinite(width) and math.isfinite(height)):
        raise InvalidInput("bounds", "the workspace's width and height must be finite numbers (m)")
    if width <= 0 or height <= 0:
        return  # the field's own check names it
    step = min(width, height) / 400.0
    samples = (width / step + 1) * (height / step + 1)
    if samples > limit:
        raise InvalidInput(
            "bounds",
            f"{width:g} x {height:g} m is too elongated: {samples:.3g} samples, over the limit of {limit:.3g} "
            "(FLOWROUTE_MAX_FIELD_SAMPLES); keep the sides within a ratio of about 25",
        )
