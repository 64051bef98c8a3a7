"""Superposed viscous Lamb vortices, paper eq. (9), in exact closed form."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray


@dataclass(frozen=True)
class Vortex:
    """One Lamb vortex: centre (x, y) m, core radius ``delta`` m, strength ``gamma`` m^2/s."""

    x: float
    y: float
    delta: float
    gamma: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.delta, self.gamma)):
            raise InvalidInput("vortices", "x, y, delta and gamma must be finite numbers")
        if self.delta <= 0:
            raise InvalidInput("vortices.delta", "must be positive")


def lamb_velocity(vortices: FloatArray, points: FloatArray) -> FloatArray:
    """Velocity (n, 2) m/s of vortices (m, 4) [x, y, delta, gamma] at points (n, 2) m.

    u = -gamma (y - yi) / (2 pi r^2) (1 - exp(-r^2 / delta^2)), v likewise with +(x - xi).
    At a centre the limit is zero.
    """
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    out = np.zeros_like(p)
    for xi, yi, delta, gamma in vortices:
        dx = p[:, 0] - xi
        dy = p[:, 1] - yi
        r2 = dx * dx + dy * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = np.where(r2 > 0, gamma * -np.expm1(-r2 / (delta * delta)) / (2 * np.pi * r2), 0.0)
        out[:, 0] -= factor * dy
        out[:, 1] += factor * dx
    return out


@dataclass(frozen=True)
class LambField:
    """An analytic field: the sum of Lamb vortices over a rectangular workspace."""

    bounds: Bounds
    vortices: tuple[Vortex, ...]

    @property
    def vortex_array(self) -> FloatArray:
        """(m, 4) [x, y, delta, gamma]."""
        return np.array([[v.x, v.y, v.delta, v.gamma] for v in self.vortices], dtype=np.float64).reshape(-1, 4)

    def velocity(self, points: FloatArray) -> FloatArray:
        return lamb_velocity(self.vortex_array, points)
