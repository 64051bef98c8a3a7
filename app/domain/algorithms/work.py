"""What a route strategy will cost, estimated before any lattice is allocated or searched.

One unit is one collision sample of the static planner's build (lattice nodes x edges x samples
per edge), the unit the service's ``max_plan_work`` has always counted. On a field that changes
in time a strategy is made of

- static builds: ``static`` plans once on the departure's snapshot, ``replan`` once a
  ``replan_every`` of the voyage (every start shares each one: a backward search answers all);
- time-dependent searches: one forward search per start (``timed`` itself, and the
  ``effort_ratio`` yardstick of the other two). A search expands at most ``front`` labels a node,
  each relaxing every heading at every speed; one relaxation costs about ``RELAXATION_COST``
  collision samples (about 3 x, measured: see below). Its label store is bounded by
  ``TimedConfig.max_labels``: it is expected to hold ``LABELS_PER_NODE`` labels a node.

Measured on the Exp 1 box (120 x 100 m, two vortices, one drifting 0.5 m/s), steps 2-3 m, on two
loaded cores: a static build cost 105-184 ns a unit and a timed search 300-470 ns per (node x
heading x front); the search stored 18.4-18.5 labels a node (2.4 expanded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.domain.algorithms.planner import Planner, PlannerConfig, choose_lattice, lattice_offsets
from app.domain.algorithms.strategies import DEFAULT_REPLAN_EVERY, Strategy, replan_count
from app.domain.algorithms.timed import LABEL_BYTES, TimedConfig
from app.domain.navigation.world import World

RELAXATION_COST = 3
"""Collision samples one timed relaxation costs (an effort integral at its own time, dominance tests)."""
LABELS_PER_NODE = 24
"""Labels a time-dependent search is expected to store per lattice node (18.4-18.5 measured; see the module)."""


def speed_count(world: World) -> int:
    """Ground speeds the vessel chooses from per leg (1 without a ``speeds`` list): each multiplies the edges costed."""
    return len(getattr(world.vessel, "speed_set", None) or (world.vessel.speed,))


def build_work(planner: Planner) -> int:
    """One static build: lattice nodes x edges per node x collision samples per edge (x speeds)."""
    mean_edge = planner.cell * float(np.mean(np.hypot(planner.offsets[:, 0], planner.offsets[:, 1])))
    samples = max(1, math.ceil(mean_edge / planner.world.collision_spacing))
    return planner.nx * planner.ny * len(planner.offsets) * samples * speed_count(planner.world)


@dataclass(frozen=True)
class TimedSearchWork:
    """One time-dependent search from one start: its work and the labels it is expected to store."""

    nx: int
    ny: int
    work: int
    labels: int
    label_bound: int

    @property
    def label_megabytes(self) -> float:
        return self.labels * LABEL_BYTES / 1e6


def timed_search_work(world: World, config: TimedConfig | None = None) -> TimedSearchWork:
    """Nodes x headings x ``front`` labels x speeds relaxations (``RELAXATION_COST`` each), without building the lattice."""
    config = config or TimedConfig()
    _, lattice = choose_lattice(world, config.lattice_config)
    nx, ny = lattice.nx, lattice.ny
    headings = len(lattice_offsets(config.reach))
    speeds = speed_count(world)
    return TimedSearchWork(
        nx, ny, nx * ny * headings * config.front * speeds * RELAXATION_COST, nx * ny * LABELS_PER_NODE * speeds, config.max_labels
    )


@dataclass(frozen=True)
class StrategyWork:
    """A strategy's work for ``starts`` starts: ``builds`` static builds and ``starts`` timed searches."""

    strategy: Strategy
    starts: int
    build: int
    builds: int
    search: TimedSearchWork
    replan_every: float
    route_bound_m: float
    """The longest route the re-plan count allows for (the box's perimeter on the ground)."""

    @property
    def total(self) -> int:
        return self.builds * self.build + self.starts * self.search.work


def strategy_work(
    world: World,
    starts: int,
    strategy: Strategy,
    replan_every: float = DEFAULT_REPLAN_EVERY,
    planner_config: PlannerConfig | None = None,
    timed_config: TimedConfig | None = None,
) -> StrategyWork:
    """The work of ``plan_routes(world, starts, strategy)`` on a time-varying field (all three strategies
    run the timed yardstick per start; ``static`` adds one build, ``replan`` one per re-plan)."""
    build = build_work(Planner(world, planner_config))  # cheap: the lattice is only sized here
    count, bound = replan_count(world, replan_every)
    builds = {Strategy.TIMED: 0, Strategy.STATIC: 1, Strategy.REPLAN: count}[strategy]
    return StrategyWork(strategy, starts, build, builds, timed_search_work(world, timed_config), replan_every, bound)
