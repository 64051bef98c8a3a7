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
    """A flow field over a workspace, possibly changing in time.

    ``velocity`` samples many positions in one call: ``points`` (n, 2) m -> (n, 2) m/s at
    time ``t`` s (the first time by default). ``times`` are the field's reference times (its
    snapshots; the first is the default departure), ``end_time`` the last time with data
    (inf for a static or analytic field), ``snapshot(t)`` the field frozen at ``t``.
    """

    @property
    def bounds(self) -> Bounds: ...

    @property
    def times(self) -> FloatArray | None: ...

    @property
    def end_time(self) -> float: ...

    @property
    def is_static(self) -> bool: ...

    def snapshot(self, t: float) -> FlowField: ...

    def velocity(self, points: FloatArray, t: float = ...) -> FloatArray: ...


def is_geographic_flow(field: FlowField) -> bool:
    """Whether ``field`` is geographic data (lon/lat through its ``geo`` frame), not a metric field."""
    return getattr(field, "geo", None) is not None


def start_time(field: FlowField) -> float:
    """The field's first time: the default departure."""
    times = field.times
    return 0.0 if times is None else float(times[0])


def max_flow_speed(field: FlowField, resolution: float | None = None) -> float:
    """``V_fm``: the largest flow speed over the workspace, sampled on a fine grid at every snapshot time.

    The default resolution is 1/400 of the shorter side (0.25 m on the paper's 120 x 100 m),
    fine enough that a Lamb vortex core (delta of a few meters) is resolved. A gridded field answers
    exactly and at once from its nodes (``max_speed``): sampling each of 10,000 snapshots in Python
    held an upload's thread for minutes.
    """
    exact = getattr(field, "max_speed", None)
    if callable(exact) and resolution is None:
        return float(exact())
    b = field.bounds
    step = resolution if resolution is not None else b.shorter_side / 400.0
    xs = np.arange(b.x_min, b.x_max + step / 2, step)
    ys = np.arange(b.y_min, b.y_max + step / 2, step)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    times = field.times if field.times is not None else np.zeros(1)
    best = 0.0
    for t in times:
        speeds = np.hypot(*field.velocity(points, float(t)).T)
        if np.isfinite(speeds).any():
            best = max(best, float(np.nanmax(speeds)))
    return best
