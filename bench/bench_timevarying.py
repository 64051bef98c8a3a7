"""Time-varying currents: strategies through time, the learner against the timed planner, speeds.

    python -m bench.bench_timevarying                 # the whole table (about 10 minutes on 2 cores)
    python -m bench.bench_timevarying --episodes 2000 --seeds 1 --skip-region
    python -m bench.bench_timevarying --seeds 1 --skip-region --glorys-only   # the learners on GLORYS against timed (issue 20)

Scenarios: ``scenarios/drifting-vortices.json`` (closed-form drifting vortices) and
``scenarios/glorys-3day.json`` (../shared/data's GLORYS file, all three daily snapshots) at 1
and 2 m/s. Measures the effort of ``static``, ``replan`` and ``timed`` routes, all integrated
through time; the effort_ratio against ``timed`` of every ``LEARNERS`` configuration (the four
learners, tabular ones with and without time bins; the best that reaches every start in bold,
against the issue's 1.25); the planner's time per query; the tabular speed with and without
time; and ``timed`` on a synthetic 30-day, 1/4-degree, 10 x 10 degree region (4 starts).
``GLORYS_LEARNERS`` run the same table on glorys-3day at 1 m/s (issue 20: the best DQN-family
learner <= 1.10 against timed, every start reached, <= 5 min per seed). Learner rows carry wall
and CPU seconds per seed and the machine's load (``os.getloadavg``) when each seed finished.
Prints Markdown tables with the issue's targets.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from app.domain.algorithms.strategies import Strategy, StrategyPlanner
from app.domain.algorithms.timed import TimedPlanner
from app.domain.algorithms.training import Algorithm, default_episodes, train
from app.domain.experiments import Scenario, load_scenario
from app.domain.fields.gridded import GriddedField
from app.domain.navigation.defaults import PAPER_EPISODES
from app.domain.navigation.paths import rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
DAY = 86_400.0


def strategies(scenario: Scenario, replan_every: float) -> tuple[dict[str, list[float]], dict[str, float], list[float]]:
    """Effort per start of each strategy through time, seconds per query, and timed's beyond_data_s."""
    world = scenario.world
    t0 = scenario.departure
    efforts: dict[str, list[float]] = {}
    seconds: dict[str, float] = {}
    beyond: list[float] = []
    for strategy in Strategy:
        planner = StrategyPlanner(world, strategy, replan_every=replan_every)
        planner.route(scenario.starts[0], t0)  # compile and build once
        start = time.perf_counter()
        paths = planner.routes(scenario.starts, t0)
        seconds[strategy.value] = (time.perf_counter() - start) / len(paths)
        efforts[strategy.value] = [p.effort if p.reached else float("nan") for p in paths]
        if strategy is Strategy.TIMED:
            beyond = [p.beyond_data_s for p in paths]
    return efforts, seconds, beyond


@dataclass(frozen=True)
class Learner:
    """A learner configuration of the learner table; ``episodes`` None: the product's default (``default_episodes``)."""

    algorithm: Algorithm
    hyper: dict[str, Any]
    episodes: int | None = None

    def episodes_for(self, base: int) -> int:
        """Episodes per seed when the product's default is ``base`` (a fixed count scales with it, for quick runs)."""
        if self.episodes is None:
            return default_episodes(self.algorithm, base, self.hyper)
        return self.episodes * base // PAPER_EPISODES

    @property
    def name(self) -> str:
        bins = self.hyper.get("time_bins")
        return f"{self.algorithm.value}, " + ("time input" if bins is None else f"{bins} time bin{'s' * (bins != 1)}")


# The measured configuration first, then what the diagnosis tried (README, "Currents that change in time").
LEARNERS = [
    Learner(Algorithm.QLEARNING, {"time_bins": 8}, episodes=20_000),
    Learner(Algorithm.QLEARNING, {"time_bins": 1}),
    Learner(Algorithm.QLEARNING, {"time_bins": 3}),
    Learner(Algorithm.QLEARNING, {"time_bins": 8}),
    Learner(Algorithm.QLEARNING, {"time_bins": 1}, episodes=160_000),
    Learner(Algorithm.SARSA, {"time_bins": 8}),
    Learner(Algorithm.DQN, {"threads": 1}),
    Learner(Algorithm.DUELING_DQN, {"threads": 1}),
    Learner(Algorithm.PQN, {"threads": 1}),
]
# Issue 20 on the real data: the paper's best DQN beside PQN, and the tabular learner with time bins it measured.
GLORYS_LEARNERS = [
    Learner(Algorithm.QLEARNING, {"time_bins": 8}, episodes=20_000),
    Learner(Algorithm.DUELING_DQN, {"threads": 1}),
    Learner(Algorithm.PQN, {"threads": 1}),
]


def learner_run(job: tuple[Learner, int, int, list[float], str]) -> tuple[list[float | None], float, float, float]:
    """One seed of one learner on a scenario: effort_ratio against timed per start (None: not reached), wall and CPU s, load."""
    learner, episodes, seed, timed_efforts, name = job
    scenario = load_scenario(SCENARIOS / f"{name}.json")
    cpu = time.process_time()
    result = train(scenario.world, learner.algorithm, Reward.ENERGY, episodes, seed, learner.hyper)
    cpu = time.process_time() - cpu
    paths = rollout(scenario.world, result.policy, scenario.starts, scenario.departure)
    ratios = [p.effort / ref if p.reached else None for p, ref in zip(paths, timed_efforts, strict=True)]
    return ratios, result.wall_seconds, cpu, os.getloadavg()[0]


def learner_table(
    timed_efforts: list[float],
    base: int,
    seeds: int,
    jobs: int,
    name: str = "drifting-vortices",
    learners: list[Learner] = LEARNERS,
    target: float = 1.25,
) -> None:
    """Every ``learners`` row against timed on ``name``: mean effort_ratio over the reached seed-starts; the best row that reached every start in bold."""
    runs = [(learner, learner.episodes_for(base), seed, timed_efforts, name) for learner in learners for seed in range(seeds)]
    with ProcessPoolExecutor(max_workers=jobs) as pool:  # DQNs (the long runs) first
        order = sorted(range(len(runs)), key=lambda i: runs[i][0].algorithm.is_tabular)
        done = dict(zip(order, pool.map(learner_run, [runs[i] for i in order]), strict=True))
    rows = []
    for n, learner in enumerate(learners):
        results = [done[n * seeds + seed] for seed in range(seeds)]
        ratios = [r for res in results for r in res[0] if r is not None]
        seed_means = [statistics.mean(r for r in res[0] if r is not None) for res in results if any(r is not None for r in res[0])]
        secs = (statistics.mean(r[1] for r in results), statistics.mean(r[2] for r in results), statistics.mean(r[3] for r in results))
        rows.append((learner, statistics.mean(ratios) if ratios else float("nan"), seed_means, len(ratios), secs))
    total = len(timed_efforts) * seeds
    best = min(rows, key=lambda r: (r[3] < total, r[1] if r[3] else math.inf))  # every start reached first, then the lowest ratio
    print(f"## Learner against timed ({name}; target: the best learner <= {target} with every start reached; {seeds} seeds)")
    print()
    print("| learner | episodes per seed | mean effort_ratio vs timed | seed means | reached | train s per seed | CPU s per seed | load |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        learner, mean, seed_means, reached, (wall, cpu, load) = row
        episodes = f"{learner.episodes_for(base):,}" + (" (default)" if learner.episodes is None else "")
        cell = f"**{mean:.3f}** (best)" if row is best else f"{mean:.3f}"
        spread = f"{min(seed_means):.3f}-{max(seed_means):.3f}" if seed_means else "-"
        print(f"| {learner.name} | {episodes} | {cell} | {spread} | {reached}/{total} | {wall:.1f} | {cpu:.1f} | {load:.1f} |")
    met = best[1] <= target and best[3] == total
    print()
    print(f"Best: {best[0].name}, {best[1]:.3f}, {best[3]}/{total} reached: target {'met' if met else 'NOT met'}.")


def tabular_speed(world: World, episodes: int, time_bins: int, window: tuple[float, float] | None = None) -> float:
    """Q-learning env steps per second (compiled code warmed up first), median of 3."""
    hyper = {"time_bins": time_bins}
    train(world, Algorithm.QLEARNING, Reward.ENERGY, 200, 0, hyper, departure_window=window)
    sps = []
    for seed in range(3):
        r = train(world, Algorithm.QLEARNING, Reward.ENERGY, episodes, seed, hyper, departure_window=window)
        sps.append(r.log.env_steps / r.wall_seconds)
    return statistics.median(sps)


def synthetic_region(days: int = 30, seed: int = 0) -> World:
    """A 10 x 10 degree (1110 km) region at 1/4 degree (41 x 41 nodes), one snapshot a day, drifting eddies up to ~0.6 m/s."""
    rng = np.random.default_rng(seed)
    side = 1_110_000.0
    x = np.linspace(0.0, side, 41)
    gx, gy = np.meshgrid(x, x)
    centres = rng.uniform(0.1 * side, 0.9 * side, (12, 2))
    drift = rng.normal(0.0, 0.05, (12, 2))  # m/s
    radius = rng.uniform(60e3, 150e3, 12)
    strength = rng.choice([-1.0, 1.0], 12) * rng.uniform(0.3, 0.6, 12)
    u = np.zeros((days, 41, 41))
    v = np.zeros((days, 41, 41))
    times = np.arange(days, dtype=np.float64) * DAY
    for d, t in enumerate(times):
        for c, dr, r, s in zip(centres, drift, radius, strength, strict=True):
            cx, cy = c + dr * t
            dx, dy = gx - cx, gy - cy
            g = s * np.exp(-(dx * dx + dy * dy) / (2 * r * r)) * np.exp(0.5)
            u[d] -= g * dy / r
            v[d] += g * dx / r
    flow = GriddedField(x, x, u, v, times=times)
    return World(flow, (0.9 * side, 0.9 * side), Vessel(speed=1.0, step_length=0.03 * side))


def region_timing() -> tuple[float, float, list[bool]]:
    """Timed planner on the synthetic region: total seconds for 4 starts (after a warm-up), and the static planner's."""
    world = synthetic_region()
    starts = np.array([[100e3, 100e3], [150e3, 900e3], [900e3, 150e3], [500e3, 450e3]])
    planner = TimedPlanner(world)
    planner.route(starts[3], world.start_time)  # compile
    planner = TimedPlanner(world)
    start = time.perf_counter()
    paths = planner.routes(starts, world.start_time)
    timed_s = time.perf_counter() - start
    static = StrategyPlanner(world, Strategy.STATIC)
    start = time.perf_counter()
    static.routes(starts, world.start_time)
    return timed_s, time.perf_counter() - start, [p.reached for p in paths]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=20_000, help="base episodes per seed of the learner table (the product's default)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2, help="training processes of the learner table (one torch thread each)")
    parser.add_argument("--skip-region", action="store_true", help="skip the 30-day 10 x 10 degree timing")
    parser.add_argument("--glorys-only", action="store_true", help="only the learners on glorys-3day (1 m/s) against timed")
    args = parser.parse_args()

    drifting = load_scenario(SCENARIOS / "drifting-vortices.json")
    glorys = load_scenario(SCENARIOS / "glorys-3day.json")
    cases = [
        ("drifting-vortices (1 m/s)", drifting, 40.0),
        ("glorys-3day 1 m/s", glorys, DAY),
        ("glorys-3day 2 m/s", replace(glorys, vessel=replace(glorys.vessel, speed=2.0)), DAY),
    ]
    if args.glorys_only:
        efforts, _, _ = strategies(glorys, DAY)
        learner_table(efforts["timed"], args.episodes, args.seeds, args.jobs, "glorys-3day", GLORYS_LEARNERS, target=1.10)
        return
    print("## Strategies through time (effort per start; lower is better)")
    print()
    print("| scenario | static | replan | timed | timed <= others | s/query static, replan, timed | timed beyond_data_s |")
    print("|---|---|---|---|---|---|---|")
    timed_drifting: list[float] = []
    timed_glorys: list[float] = []
    for name, scenario, every in cases:
        efforts, seconds, beyond = strategies(scenario, every)
        ok = all(
            t <= min(s, r) * 1.0001
            for t, s, r in zip(efforts["timed"], efforts["static"], efforts["replan"], strict=True)
            if np.isfinite(t)
        )
        if scenario is drifting:
            timed_drifting = efforts["timed"]
        if scenario is glorys:
            timed_glorys = efforts["timed"]
        fmt = lambda xs: ", ".join(f"{x:.4g}" for x in xs)  # noqa: E731
        secs = ", ".join(f"{seconds[s.value]:.2f}" for s in Strategy)
        print(f"| {name} | {fmt(efforts['static'])} | {fmt(efforts['replan'])} | {fmt(efforts['timed'])} | {ok} | {secs} | {fmt(beyond)} |")
    print()
    print("(drifting vortices re-plan every 40 s, GLORYS every 24 h)")
    print()
    learner_table(timed_drifting, args.episodes, args.seeds, args.jobs)
    print()
    learner_table(timed_glorys, args.episodes, args.seeds, args.jobs, "glorys-3day", GLORYS_LEARNERS, target=1.10)
    print()
    static_world = load_scenario(SCENARIOS / "paper-exp1.json").world
    print("## Tabular speed (Q-learning, env steps/s, one core, median of 3 x 20,000 episodes)")
    print()
    print("| field | steps/s | target |")
    print("|---|---|---|")
    print(f"| paper-exp1 (static, no time axis) | {tabular_speed(static_world, 20_000, 1):,.0f} | >= 1.0 M |")
    print(
        f"| drifting-vortices (8 time bins, departures in [0, 60] s) | {tabular_speed(drifting.world, 20_000, 8, (0.0, 60.0)):,.0f} | >= 500 k |"
    )
    if not args.skip_region:
        timed_s, static_s, reached_region = region_timing()
        print()
        print("## Timed planner on a 30-day, 1/4-degree, 10 x 10 degree region (synthetic eddies, 1 m/s)")
        print()
        print("| 4 starts | seconds | target |")
        print("|---|---|---|")
        print(f"| timed | {timed_s:.1f} (reached {sum(reached_region)}/4) | <= 10 s |")
        print(f"| static (snapshot at departure) | {static_s:.1f} | - |")


if __name__ == "__main__":
    main()
