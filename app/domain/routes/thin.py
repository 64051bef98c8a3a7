"""Waypoints for a chart plotter: a route's points thinned where it runs straight, with the effort
that costs measured, not guessed.

A planned or rolled-out route has a point every step (hundreds); an ECDIS wants waypoints where
the course changes. Douglas-Peucker in the frame (conformal, so straight there is a constant
course to within the leg) drops the points within ``tolerance`` of the chord, never a chord that
crosses land or an obstacle. The thinned polyline is sailed from the same departure reaching each
waypoint at the full route's time there (the ETAs an RTZ schedule states), and its effort integrated
through time like any route's; the tolerance halves until that effort is within ``bound``
(relative) of the full route's, else every point is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.domain.fields.base import FloatArray
from app.domain.navigation.world import World

EFFORT_BOUND = 0.005
"""Largest relative effort error thinning may cost (0.5 %)."""
TRIES = 8
"""Tolerances tried, each half the last, from one vessel step down."""


@dataclass(frozen=True)
class Thinned:
    """Which points of the route are waypoints, and what sailing only between them costs."""

    keep: NDArray[np.int64]
    """Indices into the route's points, first and last included, increasing."""
    effort: float
    """m^2/s: effort of the thinned polyline (same departure and speed)."""
    full_effort: float
    """m^2/s: effort of the route as planned (every point)."""
    bound: float
    """The relative error this thinning was held to."""
    tolerance_m: float
    """Largest distance (frame m) of a dropped point from its chord; 0 when nothing was dropped."""

    @property
    def error(self) -> float:
        """|effort - full_effort| / full_effort (0 for a route without effort)."""
        return abs(self.effort - self.full_effort) / self.full_effort if self.full_effort > 0 else 0.0


def douglas_peucker(points: FloatArray, tolerance: float, world: World) -> NDArray[np.int64]:
    """Indices of ``points`` (k, 2) m kept by Douglas-Peucker at ``tolerance`` m, splitting any chord the world blocks."""
    n = len(points)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = points[i], points[j]
        chord = b - a
        length = float(np.hypot(*chord))
        inner = points[i + 1 : j] - a
        cross = np.abs(chord[0] * inner[:, 1] - chord[1] * inner[:, 0])
        distance = cross / length if length > 0 else np.hypot(inner[:, 0], inner[:, 1])
        m = int(np.argmax(distance))
        if distance[m] > tolerance or world.segment_blocked(a, b):
            keep[i + 1 + m] = True
            stack += [(i, i + 1 + m), (i + 1 + m, j)]
    return np.flatnonzero(keep).astype(np.int64)


def leg_speeds(points: FloatArray, point_time: FloatArray, keep: NDArray[np.int64], world: World) -> FloatArray:
    """Ground speed of each thinned leg that reaches its waypoint at the route's own time there (the vessel's
    speed on a leg that does not move)."""
    ground = world.ground_lengths(points[keep])
    seconds = np.diff(point_time[keep])
    moving = (ground > 0) & (seconds > 0)
    return np.where(moving, ground / np.where(moving, seconds, 1.0), world.vessel.speed)


def thin_route(
    points: FloatArray, point_time: FloatArray, full_effort: float, departure: float, world: World, bound: float = EFFORT_BOUND
) -> Thinned:
    """The fewest waypoints (by halving Douglas-Peucker tolerances) whose route, sailed to reach each waypoint
    at the full route's time there, costs within ``bound`` of ``full_effort``; every point when none does."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    clock = np.asarray(point_time, dtype=np.float64)
    every = np.arange(len(p), dtype=np.int64)
    if len(p) <= 2:
        return Thinned(every, full_effort, full_effort, bound, 0.0)
    tolerance = world.vessel.step_length
    for _ in range(TRIES):
        keep = douglas_peucker(p, tolerance, world)
        effort = world.polyline_effort(p[keep], departure, leg_speeds(p, clock, keep, world))
        if abs(effort - full_effort) <= bound * full_effort:
            return Thinned(keep, effort, full_effort, bound, tolerance)
        tolerance /= 2
    return Thinned(every, full_effort, full_effort, bound, 0.0)
