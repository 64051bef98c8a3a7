"""A navigation problem as stored with a job (``WorldSpec``) and the domain ``World`` it builds.

Pure (no database): the workers' Ray tasks build their world from the same spec.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.domain.fields.base import FlowField
from app.domain.navigation.defaults import problem_defaults
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import DEFAULT_MAX_STEPS, World


@dataclass(frozen=True)
class WorldSpec:
    """Goal (m), obstacle polygons (m), resolved vessel, goal radius and episode cap: hashable, a cache key."""

    goal: tuple[float, float]
    obstacles: tuple[tuple[tuple[float, float], ...], ...]
    speed: float
    step_length: float
    goal_radius: float | None = None
    max_steps: int = DEFAULT_MAX_STEPS
    speeds: tuple[float, ...] = ()
    max_through_water: float | None = None

    @classmethod
    def create(
        cls,
        flow: FlowField,
        goal: Any,
        polygons: list[Any],
        vessel: dict[str, Any] | None,
        goal_radius: float | None,
        max_steps: int | None,
    ) -> WorldSpec:
        """Resolve the step and ``max_steps`` defaults against the field (``navigation.defaults``)."""
        vessel = vessel or {}
        speeds = tuple(float(v) for v in vessel.get("speeds") or ())
        speed = vessel.get("speed")
        speed = max(speeds) if speed is None and speeds else speed
        limit = vessel.get("max_through_water")
        step = vessel.get("step_length")
        defaults = problem_defaults(flow, None if step is None else float(step))
        return cls(
            goal=(float(goal[0]), float(goal[1])),
            obstacles=tuple(tuple((float(x), float(y)) for x, y in np.asarray(p)) for p in polygons),
            speed=1.0 if speed is None else float(speed),
            step_length=defaults.step_length,
            goal_radius=None if goal_radius is None else float(goal_radius),
            max_steps=defaults.max_steps if max_steps is None else int(max_steps),
            speeds=speeds,
            max_through_water=None if limit is None else float(limit),
        )

    @property
    def vessel(self) -> Vessel:
        return Vessel(speed=self.speed, step_length=self.step_length, speeds=self.speeds, max_through_water=self.max_through_water)

    def vessel_dict(self) -> dict[str, Any]:
        """The vessel as a job stores it: ``speeds`` and ``max_through_water`` only when set (older jobs have neither)."""
        out: dict[str, Any] = {"speed": self.speed, "step_length": self.step_length}
        if self.speeds:
            out["speeds"] = list(self.speeds)
        if self.max_through_water is not None:
            out["max_through_water"] = self.max_through_water
        return out

    def obstacles_list(self) -> list[list[list[float]]]:
        return [[[x, y] for x, y in p] for p in self.obstacles]

    def build(self, flow: FlowField) -> World:
        """The domain world; raises ``InvalidInput`` naming ``goal``, ``vessel.*`` or ``goal_radius``."""
        polygons = tuple(np.asarray(p, dtype=np.float64) for p in self.obstacles)
        return World(flow, self.goal, self.vessel, polygons, self.goal_radius, self.max_steps)
