"""Size caps on what one request may ask for, checked before any expensive work.

Polygon validation is quadratic in a polygon's vertices and a tabular Q-table grows with its
grid, so an unbounded request could hold a worker or the API for minutes or exhaust memory.
Each cap is a setting (``FLOWROUTE_MAX_*``) and a request past one is answered 422 naming the
field.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import numpy as np

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.tabular import TabularConfig
from app.domain.algorithms.training import Algorithm, Config, make_config
from app.domain.errors import InvalidInput
from app.settings import Settings


def _is_position(value: Any) -> bool:
    """Any non-empty list of numbers counts (a position with extra elements is refused later, but
    counted here first, so no ring escapes the caps)."""
    return isinstance(value, list | tuple) and len(value) >= 1 and all(isinstance(c, int | float) for c in value)


def _rings(value: Any, where: str) -> list[tuple[str, int]]:
    """(name, vertex count) of every ring (a list of positions) anywhere inside ``value``."""
    if isinstance(value, dict):
        return [ring for key, item in value.items() for ring in _rings(item, f"{where}.{key}")]
    if not isinstance(value, list | tuple) or not value:
        return []
    if all(_is_position(p) for p in value):
        return [(where, len(value))]
    return [ring for i, item in enumerate(value) for ring in _rings(item, f"{where}[{i}]")]


def check_obstacles(settings: Settings, obstacles: Any, where: str = "obstacles") -> None:
    """Meter polygons or GeoJSON: at most ``max_polygon_vertices`` per ring, ``max_obstacle_vertices`` in all."""
    total = 0
    for name, count in _rings(obstacles, where):
        if count > settings.max_polygon_vertices:
            raise InvalidInput(
                name, f"a polygon has at most {settings.max_polygon_vertices} vertices (FLOWROUTE_MAX_POLYGON_VERTICES), got {count}"
            )
        total += count
    if total > settings.max_obstacle_vertices:
        raise InvalidInput(
            where, f"at most {settings.max_obstacle_vertices} vertices in all (FLOWROUTE_MAX_OBSTACLE_VERTICES), got {total}"
        )


FLOAT_BYTES = 4
"""Networks, replay buffers and rollouts are float32 tensors."""
N_ACTIONS = 16
N_INPUTS = 3
"""A network's inputs: the position and, on a time-varying field, the time (the larger case)."""
ENV_BYTES = 512
"""One vessel's state in a batched environment: position, clock, return, RNG (numpy, generous)."""
MAX_THREADS = 256
"""Torch intra-op threads one run may ask for: more than any worker host has cores."""


def network_weights(width: int, layers: int) -> int:
    """Parameters of the largest Q-network of that shape: dueling head, LayerNorm after every hidden layer."""
    return (N_INPUTS + 1) * width + (layers - 1) * (width + 1) * width + (width + 1) * (N_ACTIONS + 1) + 2 * layers * width


def learner_bytes(config: Config) -> int:
    """Estimated memory of a learner's run (bytes), from its configuration alone (exact Python integers).

    Tabular: the Q-table, ``grid_x * grid_y * time_bins`` states x 16 float64. The DQN family:
    the network (weights, gradients, Adam's two moments and, for DQN, a target copy; for PQN the
    best greedy network's copy), the activations of its largest batch kept for the backward pass,
    the replay buffer (DQN, twice: a checkpoint copies it) or the rollout (PQN), and the vessels
    stepped together (PQN: its training vessels and its greedy evaluations' ``select_starts``).
    """
    if isinstance(config, TabularConfig):
        return config.grid_x * config.grid_y * config.time_bins * N_ACTIONS * 8
    width, layers, envs = int(config.hidden), int(config.n_hidden), int(config.num_envs)
    weights = network_weights(width, layers)
    buffer_size = int(getattr(config, "buffer_size", 0))
    rollout = int(getattr(config, "rollout_steps", 0)) * envs
    judged = int(getattr(config, "select_starts", 0))
    copies = 5 if buffer_size or judged else 4
    rows = max(int(getattr(config, "batch_size", 0)), envs, judged, rollout // max(1, int(getattr(config, "minibatches", 1))))
    envs += judged
    activations = 4 * rows * width * layers + 2 * rows * N_ACTIONS
    transitions = 2 * buffer_size + 2 * rollout  # each: 2 observations, action (int64), reward, done
    return FLOAT_BYTES * (copies * weights + activations) + transitions * (2 * N_INPUTS * FLOAT_BYTES + 16) + envs * ENV_BYTES


def check_learner_size(settings: Settings, algorithm: Algorithm, hyperparameters: dict[str, Any]) -> None:
    """Refuse at submission a learner that cannot fit (a 19 GB network, ``hidden: 1e308``, a Q-table
    that ``time_bins`` multiplies past the grid cap), naming the given key that costs the most:
    the one whose default would shrink the estimate the most."""
    config = make_config(algorithm, hyperparameters)
    threads = int(getattr(config, "threads", 0))
    if threads > MAX_THREADS:
        raise InvalidInput("hyperparameters.threads", f"at most {MAX_THREADS} threads, got {threads}")
    if isinstance(config, TabularConfig):
        states = config.grid_x * config.grid_y * config.time_bins
        if states > settings.max_grid_cells:
            key = "hyperparameters.time_bins" if "time_bins" in hyperparameters else "hyperparameters.grid_x"
            raise InvalidInput(
                key,
                f"grid_x * grid_y * time_bins is {config.grid_x} x {config.grid_y} x {config.time_bins} = {states} states; "
                f"at most {settings.max_grid_cells} (FLOWROUTE_MAX_GRID_CELLS); use fewer time_bins or a coarser grid_x / grid_y",
            )
    need = learner_bytes(config)
    if need <= settings.max_learner_bytes:
        return
    given = [key for key in hyperparameters if key in {f.name for f in fields(config)}]
    costliest = min(
        given, key=lambda key: learner_bytes(make_config(algorithm, {k: v for k, v in hyperparameters.items() if k != key})), default=None
    )
    raise InvalidInput(
        "hyperparameters" if costliest is None else f"hyperparameters.{costliest}",
        f"the {algorithm.value} learner would need about {_gib(need)} of memory, over the limit of "
        f"{_gib(settings.max_learner_bytes)} (FLOWROUTE_MAX_LEARNER_BYTES)" + ("" if costliest is None else f"; {costliest} costs the most"),
    )


def _gib(n: int) -> str:
    return f"{n / 2**30:.3g} GiB" if n < 2**1000 else "over 1e290 GiB"


def planner_work(planner: Planner) -> int:
    """Estimated cost of a planner build: lattice nodes x edges per node x collision samples per edge."""
    mean_edge = planner.cell * float(np.mean(np.hypot(planner.offsets[:, 0], planner.offsets[:, 1])))
    samples = max(1, math.ceil(mean_edge / planner.world.collision_spacing))
    return planner.nx * planner.ny * len(planner.offsets) * samples


def check_planner_work(limit: int, planner: Planner) -> None:
    """Refuse a planner whose build would hold a core for long (a tiny ``vessel.step_length`` on a large field)."""
    work = planner_work(planner)
    if work > limit:
        step = planner.world.vessel.step_length
        needed = f"{work:.3g}" if work < 10**300 else "over 1e300"  # a float cannot hold it: 1e-300 m steps
        raise InvalidInput(
            "vessel.step_length",
            f"{step:g} m is too fine for this field: the planner would need {needed} collision samples, "
            f"over the limit of {limit:.3g} (FLOWROUTE_MAX_PLAN_WORK); use a longer step",
        )


def check_route_points(limit: int, starts: int, max_steps: int) -> None:
    """An answer holds up to starts x max_steps points: bound it before rolling out."""
    if starts * max_steps > limit:
        raise InvalidInput(
            "max_steps",
            f"{starts} starts x max_steps {max_steps} = {starts * max_steps} route points, over the limit of {limit} "
            "(FLOWROUTE_MAX_ROUTE_POINTS); ask for fewer starts or fewer steps",
        )


def check_field_samples(limit: int, bounds: Any) -> None:
    """The speed scan samples 400 points per shorter side: elongated bounds (1e5 x 1 m) would need
    billions; refuse them before anything is allocated."""
    width, height = float(bounds["x_max"]) - float(bounds["x_min"]), float(bounds["y_max"]) - float(bounds["y_min"])
    if not (math.isfinite(width) and math.isfinite(height)):
        raise InvalidInput("bounds", "the workspace's width and height must be finite numbers (m)")
    if width <= 0 or height <= 0:
        return  # the field's own check names it
    step = min(width, height) / 400.0
    samples = (width / step + 1) * (height / step + 1)
    if samples > limit:
        raise InvalidInput(
            "bounds",
            f"{width:g} x {height:g} m is too elongated: {samples:.3g} samples, over the limit of {limit:.3g} "
            "(FLOWROUTE_MAX_FIELD_SAMPLES); keep the sides within a ratio of about 25",
        )
