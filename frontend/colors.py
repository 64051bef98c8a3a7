"""The viewer's colours: the route palette, the speed colour map (viridis) and the fixed layer colours."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib import colormaps
from numpy.typing import NDArray

from frontend.mapframe import FieldGrid

ColorArray = NDArray[np.uint8]

LAND_RGB = (150, 126, 92)
OBSTACLE_RGB = (120, 120, 130)
ARROW_RGB = (20, 20, 20)
PLANNER_RGB = (255, 255, 255)
VESSEL_RIM_RGB = (10, 10, 10)
COLORMAP = "viridis"


def colormap_rgb(values: Any, name: str = COLORMAP) -> ColorArray:
    """Values in [0, 1] (any shape) -> uint8 RGB with a trailing axis of 3."""
    rgba = colormaps[name](np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0))
    return (np.asarray(rgba)[..., :3] * 255.0 + 0.5).astype(np.uint8)


def speed_image(grid: FieldGrid, vmax: float | None = None, land_rgb: tuple[int, int, int] = LAND_RGB) -> ColorArray:
    """(ny, nx, 4) RGBA of the flow speed over ``[0, vmax]`` (default ``V_fm``); land painted opaque.

    Row i is y[i] (south first): viser's ``add_image`` puts row 0 at the bottom of a plane
    that is looked at from above, so no flip is needed for a north-up map.
    """
    top = float(vmax if vmax is not None else grid.v_fm) or 1.0
    speed = grid.speed
    land = np.isnan(speed)
    rgb = colormap_rgb(np.nan_to_num(speed, nan=0.0) / top)
    rgb[land] = land_rgb
    alpha = np.full((*speed.shape, 1), 255, dtype=np.uint8)
    return np.concatenate([rgb, alpha], axis=-1)


ROUTE_PALETTE: dict[tuple[str, str], tuple[int, int, int]] = {
    ("qlearning", "energy"): (230, 57, 70),
    ("qlearning", "lan"): (255, 105, 180),
    ("sarsa", "energy"): (255, 140, 0),
    ("sarsa", "lan"): (150, 75, 20),
    ("dqn", "energy"): (0, 150, 255),
    ("dqn", "lan"): (0, 235, 235),
    ("dueling_dqn", "energy"): (200, 60, 220),
    ("dueling_dqn", "lan"): (120, 90, 255),
    ("pqn", "energy"): (40, 200, 120),
    ("pqn", "lan"): (170, 220, 60),
    ("planner", ""): PLANNER_RGB,
}


def route_color(algorithm: str, reward: str = "") -> tuple[int, int, int]:
    """One colour per (algorithm, reward); each baseline (lan) colour is its own hue, not a pale copy of the energy one."""
    key = (algorithm, "" if algorithm == "planner" else reward)
    if key in ROUTE_PALETTE:
        return ROUTE_PALETTE[key]
    h = sum(ord(c) * (i + 1) for i, c in enumerate(f"{algorithm}/{reward}"))  # stable, unlike hash()
    return tuple(int(c) for c in colormap_rgb((h % 97) / 96.0, "hsv").ravel())  # type: ignore[return-value]
