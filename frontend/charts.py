"""Chart arithmetic: round axis ticks, learning curves on one episode axis with seed bands (uPlot needs one x),
and the clickable bar chart the scene draws (the departures)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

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


@dataclass(frozen=True)
class BarChart:
    """A bar chart lying in the scene's map plane: one slot per value along x, values up along y.

    viser's panel charts (uPlot) take no clicks, but the scene does: a chart drawn in it maps a
    click's point back to its bar (``bar_at``). ``x0, y0`` is the lower-left corner, in scene units;
    a NaN value has no bar (a departure with no route). Bars rise from ``floor`` (at the chart's
    bottom) to ``BAR_TOP`` of the height for the largest value, leaving room above for the title.
    """

    x0: float
    y0: float
    width: float
    height: float
    values: tuple[float, ...]

    BAR_TOP = 0.8
    BAR_FILL = 0.7
    """Of the slot's width; the click still takes the whole slot."""

    @property
    def slot(self) -> float:
        return self.width / max(len(self.values), 1)

    @property
    def top(self) -> float:
        """The value drawn at ``BAR_TOP`` of the height: the largest finite one."""
        finite = [v for v in self.values if math.isfinite(v)]
        return max(finite, default=0.0) or 1.0

    @property
    def floor(self) -> float:
        """The value at the chart's bottom: 0, or below the smallest by half the spread when they all lie
        close together (departures' efforts often differ by a few percent; from 0 the bars would look alike)."""
        finite = [v for v in self.values if math.isfinite(v)]
        lo = min(finite, default=0.0)
        return max(0.0, lo - 0.5 * (self.top - lo)) if lo > 0.5 * self.top else 0.0

    def bar_height(self, k: int) -> float:
        """Scene units of bar ``k`` (0 without a bar)."""
        v = self.values[k]
        if not math.isfinite(v):
            return 0.0
        return self.height * self.BAR_TOP * max(v - self.floor, 0.0) / (self.top - self.floor)

    def bar_center(self, k: int) -> tuple[float, float]:
        """The middle of bar ``k`` (of its slot's lower part where it has no bar): where to click it."""
        return self.x0 + (k + 0.5) * self.slot, self.y0 + max(self.bar_height(k), 0.2 * self.height) / 2

    def bar_at(self, x: float, y: float) -> int | None:
        """The slot under a point of the plane (scene units), or None outside the chart."""
        if not (self.x0 <= x < self.x0 + self.width and self.y0 <= y <= self.y0 + self.height) or not self.values:
            return None
        return min(int((x - self.x0) / self.slot), len(self.values) - 1)

    def image(self, colors: Sequence[tuple[int, int, int]], px_per_unit: float = 4.0) -> NDArray[np.uint8]:
        """(rows, cols, 4) RGBA of the chart: a light ground, the axis lines, bar ``k`` in ``colors[k]``.

        Row 0 is the chart's bottom, as ``speed_image`` (viser's ``add_image`` puts row 0 at the bottom).
        """
        cols, rows = max(8, round(self.width * px_per_unit)), max(8, round(self.height * px_per_unit))
        out = np.full((rows, cols, 4), 255, dtype=np.uint8)
        out[..., :3] = 245
        out[:2, :, :3] = out[:, :2, :3] = 60  # the axes: bottom and left
        slot_px = cols / max(len(self.values), 1)
        for k, rgb in enumerate(colors):
            top = round(self.bar_height(k) / self.height * rows)
            left = round((k + 0.5 - self.BAR_FILL / 2) * slot_px)
            right = max(left + 1, round((k + 0.5 + self.BAR_FILL / 2) * slot_px))
            out[2 : 2 + top, left:right, :3] = rgb
        return out
