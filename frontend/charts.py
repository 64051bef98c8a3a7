"""Chart arithmetic: round axis ticks, and learning curves on one episode axis with seed bands (uPlot needs one x)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from frontend.mapframe import FloatArray


def nice_ticks(lo: float, hi: float, target: int = 5) -> list[float]:
    """Round tick values (1, 2, 2.5, 5 x 10^k steps) covering [lo, hi] with about ``target`` ticks."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw * 0.999)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return [round(k * step, 12) for k in range(first, last + 1)]


def shared_episode_axis(episodes: Sequence[Sequence[float]], points: int = 300) -> FloatArray:
    """One x for every curve of a chart (uPlot needs one): the episodes that all of them cover.

    A NaN anywhere in a series breaks uPlot's y range (the chart draws only its x axis), so the
    axis starts at the latest first episode and ends at the earliest last one.
    """
    spans = [(float(e[0]), float(e[-1])) for e in episodes if len(e)]
    if not spans:
        return np.zeros(1)
    first, last = max(s[0] for s in spans), min(s[1] for s in spans)
    return np.linspace(first, last, points) if last > first else np.array([first])


def resample_curve(episodes: Any, values: Any, grid: FloatArray) -> FloatArray:
    """A learning curve on a shared episode axis (see ``shared_episode_axis``); NaN outside its own range."""
    e = np.asarray(episodes, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if e.size == 0:
        return np.full(grid.shape, np.nan)
    return np.interp(grid, e, y, left=np.nan, right=np.nan)


def seed_band(curves: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(mean, mean - std, mean + std) across seeds at each episode, ignoring curves that ended."""
    stack = np.vstack(curves)
    counts = np.sum(np.isfinite(stack), axis=0)
    safe = np.where(counts > 0, counts, 1)
    mean = np.where(counts > 0, np.nansum(stack, axis=0) / safe, np.nan)
    var = np.where(counts > 0, np.nansum((stack - mean) ** 2, axis=0) / safe, np.nan)
    std = np.sqrt(var)
    return mean, mean - std, mean + std
