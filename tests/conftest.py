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


def uniform_field(u: float, v: float, bounds: Bounds = Bounds(0, 40, 0, 30), spacing: float = 1.0) -> GriddedField:
    """A gridded field with the same current everywhere."""
    x = np.arange(bounds.x_min, bounds.x_max + spacing / 2, spacing)
    y = np.arange(bounds.y_min, bounds.y_max + spacing / 2, spacing)
    return GriddedField(x, y, np.full((y.size, x.size), u), np.full((y.size, x.size), v))


@pytest.fixture
def exp1_path() -> Path:
    return SCENARIOS / "paper-exp1.json"


@pytest.fixture
def exp2_path() -> Path:
    return SCENARIOS / "paper-exp2.json"


@pytest.fixture
def corridor_world() -> World:
    """A 30 x 12 m still-water corridor with a wall in the middle leaving a gap at the top."""
    field = uniform_field(0.0, 0.0, Bounds(0, 30, 0, 12))
    wall = np.array([[14.0, -1.0], [16.0, -1.0], [16.0, 8.0], [14.0, 8.0]])
    return World(field, (27.0, 3.0), Vessel(speed=1.0, step_length=1.5), (wall,), max_steps=100)
