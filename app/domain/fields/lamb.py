"""Superposed viscous Lamb vortices, paper eq. (9), in exact closed form.

A vortex may drift with a constant velocity (``drift_u``, ``drift_v`` m/s): at time t s its
centre is (x + drift_u t, y + drift_v t), a time-varying field with a closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray


@dataclass(frozen=True)
class Vortex:
    """One Lamb vortex: centre (x, y) m at t = 0, core radius ``delta`` m, strength ``gamma`` m^2/s, drift m/s."""

    x: float
    y: float
    delta: float
    gamma: float
    drift_u: float = 0.0
    drift_v: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.delta, self.gamma)):
            raise InvalidInput("vortices", "x, y, delta and gamma must be finite numbers")
        if not (math.isfinite(self.drift_u) and math.isfinite(self.drift_v)):
            raise InvalidInput("vortices.drift", "must be two finite numbers [u, v] m/s")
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
    """An analytic field: the sum of Lamb vortices over a rectangular workspace (times in s from 0)."""

    bounds: Bounds
    vortices: tuple[Vortex, ...]

    @property
    def vortex_array(self) -> FloatArray:
        """(m, 4) [x, y, delta, gamma] at t = 0."""
        return np.array([[v.x, v.y, v.delta, v.gamma] for v in self.vortices], dtype=np.float64).reshape(-1, 4)

    @property
    def drift_array(self) -> FloatArray:
        """(m, 2) [drift_u, drift_v] m/s."""
        return np.array([[v.drift_u, v.drift_v] for v in self.vortices], dtype=np.float64).reshape(-1, 2)

    @property
    def is_static(self) -> bool:
        return not any(v.drift_u or v.drift_v for v in self.vortices)

    @property
    def times(self) -> FloatArray:
        """The field's reference times: t = 0 (the closed form holds at every time, no data ends)."""
        return np.zeros(1)

    @property
    def end_time(self) -> float:
        return math.inf

    def snapshot(self, t: float) -> LambField:
        """The field frozen at ``t`` s: every vortex where it is then, no drift."""
        if self.is_static:
            return self
        return LambField(self.bounds, tuple(Vortex(v.x + v.drift_u * t, v.y + v.drift_v * t, v.delta, v.gamma) for v in self.vortices))

    def velocity(self, points: FloatArray, t: float = 0.0) -> FloatArray:
        va = self.vortex_array
        va[:, :2] += self.drift_array * t
        return lamb_velocity(va, points)
