"""What every flow field offers: a workspace and vectorised velocity sampling."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from app.domain.errors import InvalidInput

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned workspace in the local metric frame (m, x east, y north)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def __post_init__(self) -> None:
        values = (self.x_min, self.x_max, self.y_min, self.y_max)
        if not all(math.isfinite(v) for v in values):
            raise InvalidInput("bounds", "every bound must be a finite number")
        if self.x_max <= self.x_min or self.y_max <= self.y_min:
            raise InvalidInput("bounds", "x_max must exceed x_min and y_max must exceed y_min")

    @property
    def width(self) -> float:
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        return self.y_max - self.y_min

    @property
    def shorter_side(self) -> float:
        return min(self.width, self.height)

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        """Which of ``points`` (n, 2) m lie inside the workspace (edges included)."""
        p = np.atleast_2d(points)
        return (p[:, 0] >= self.x_min) & (p[:, 0] <= self.x_max) & (p[:, 1] >= self.y_min) & (p[:, 1] <= self.y_max)

    def as_array(self) -> FloatArray:
        return np.array([self.x_min, self.x_max, self.y_min, self.y_max], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        return {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}


class FlowField(Protocol):
    """A static flow field over a workspace.

    ``velocity`` samples many positions in one call: ``points`` (n, 2) m -> (n, 2) m/s.
    ``land`` is a boolean raster aligned with ``grid_x``/``grid_y`` (True = no water) or None.
    """

    @property
    def bounds(self) -> Bounds: ...

    def velocity(self, points: FloatArray) -> FloatArray: ...


def max_flow_speed(field: FlowField, resolution: float | None = None) -> float:
    """``V_fm``: the largest flow speed over the workspace, sampled on a fine grid.

    The default resolution is 1/400 of the shorter side (0.25 m on the paper's 120 x 100 m),
    fine enough that a Lamb vortex core (delta of a few meters) is resolved.
    """
    b = field.bounds
    step = resolution if resolution is not None else b.shorter_side / 400.0
    xs = np.arange(b.x_min, b.x_max + step / 2, step)
    ys = np.arange(b.y_min, b.y_max + step / 2, step)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    speeds = np.hypot(*field.velocity(points).T)
    return float(np.nanmax(speeds)) if np.isfinite(speeds).any() else 0.0
