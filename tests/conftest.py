"""Shared fixtures: small worlds with known answers, and the paper's scenarios."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.domain.fields import Bounds, GriddedField
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"


DEFAULT_BOUNDS = Bounds(0, 40, 0, 30)


def uniform_field(
    u: float, v: float, bounds: Bounds = DEFAULT_BOUNDS, spacing: float = 1.0, corner_speed: float | None = None
) -> GriddedField:
    """A gridded field with the same current everywhere (optionally one faster corner node).

    The fast corner raises ``V_fm`` and with it the blocked-step penalty ``(2 V_fm)^2 dt``: in a
    weak uniform current hugging a wall would otherwise be the cheapest thing to do.
    """
    x = np.arange(bounds.x_min, bounds.x_max + spacing / 2, spacing)
    y = np.arange(bounds.y_min, bounds.y_max + spacing / 2, spacing)
    uu = np.full((y.size, x.size), u)
    if corner_speed is not None:
        uu[-1, 0] = corner_speed
    return GriddedField(x, y, uu, np.full((y.size, x.size), v))


@pytest.fixture
def exp1_path() -> Path:
    return SCENARIOS / "paper-exp1.json"


@pytest.fixture
def exp2_path() -> Path:
    return SCENARIOS / "paper-exp2.json"


@pytest.fixture
def corridor_world() -> World:
    """A 30 x 12 m corridor with a gentle eastward current and a wall leaving a gap at the top."""
    field = uniform_field(0.2, 0.0, Bounds(0, 30, 0, 12), corner_speed=0.9)
    wall = np.array([[14.0, -1.0], [16.0, -1.0], [16.0, 8.0], [14.0, 8.0]])
    return World(field, (27.0, 3.0), Vessel(speed=1.0, step_length=1.5), (wall,), max_steps=60)


@pytest.fixture
def channel_world() -> World:
    """A straight 36 x 6 m channel with a 0.2 m/s following current: goal at the far end."""
    field = uniform_field(0.2, 0.0, Bounds(0, 36, 0, 6), corner_speed=0.9)
    return World(field, (33.0, 3.0), Vessel(speed=1.0, step_length=1.5), max_steps=60)
