"""Size caps on what one request may ask for, checked before any expensive work.

Polygon validation is quadratic in a polygon's vertices and a tabular Q-table grows with its
grid, so an unbounded request could hold a worker or the API for minutes or exhaust memory.
Each cap is a setting (``FLOWROUTE_MAX_*``) and a request past one is answered 422 naming the
field.
"""

from __future__ import annotations

from typing import Any

from app.domain.algorithms.tabular import TabularConfig
from app.domain.errors import InvalidInput
from app.settings import Settings


def _is_position(value: Any) -> bool:
    return isinstance(value, list | tuple) and 2 <= len(value) <= 3 and all(isinstance(c, int | float) for c in value)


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
