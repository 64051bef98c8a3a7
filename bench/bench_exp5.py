"""Exp 5 analogue on a real CMEMS snapshot: the four learners x both rewards against the planner.

    python bench/bench_exp5.py [--episodes 20000] [--dqn-episodes N] [--seeds 1] [--json FILE]

Scenario ``scenarios/exp5-santos.json``: GLORYS12V1 surface currents of 2016-09-15T12 over
lon -50..-40, lat -30..-25 (the shared file ``../shared/data``), land as obstacles, a goal
off Paranagua and four open-water starts. Prints load time, grid size, planner routes, and
per (algorithm, reward): training time, effort / travel time / effort_ratio per start, and
the energy-vs-lan comparison. DQN rewards are brought to the paper scenarios' magnitudes by
the default ``auto_reward_scale``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.training import Algorithm, train
from app.domain.experiments import attach_effort_ratios, load_scenario
from app.domain.fields.gridded import GriddedField
from app.domain.fields.netcdf import scenario_field
from app.domain.geo import xy_to_lonlat
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.rewards import Reward

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "exp5-santos.json"
EFFORT_UNIT = 1e6
"""Efforts print in 10^6 m^2/s (kappa = 1, beta = 2: ||v_still||^2 integrated over seconds)."""


def _cells(paths: list[PathResult]) -> str:
    out = []
    for p in paths:
        ratio = "-" if p.effort_ratio is None else f"x{p.effort_ratio:.2f}"
        out.append(f"{p.effort / EFFORT_UNIT:.3f}, {p.time / 3600:.0f} h, {ratio}" + ("" if p.reached else " (not reached)"))
    return " | ".join(out)


def _mean_ratio(paths: list[PathResult]) -> float:
    ratios = [p.effort_ratio for p in paths if p.effort_ratio is not None and p.reached]
    return float(np.mean(ratios)) if len(ratios) == len(paths) else float("inf")


def _ratio_text(ratio: float, paths: list[PathResult]) -> str:
    reached = sum(p.reached for p in paths)
    return f"x{ratio:.2f}" if reached == len(paths) else f"- ({reached}/{len(paths)} reached)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20_000, help="training episodes (DQN too, unless --dqn-episodes)")
    parser.add_argument("--dqn-episodes", type=int, help="training episodes for dqn / dueling_dqn")
    parser.add_argument("--seeds", type=int, default=1, help="seeds per (algorithm, reward); the table shows their mean")
    parser.add_argument("--algorithms", nargs="+", default=[a.value for a in Algorithm])
    parser.add_argument("--rewards", nargs="+", default=[r.value for r in Reward])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small networks)")
    parser.add_argument("--json", type=Path, help="also write every number to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    spec = json.loads(SCENARIO.read_text())["field"]
    if not (SCENARIO.parent / spec["netcdf"]).is_file():
        print(f"bench_exp5: the shared file {spec['netcdf']} is missing (expected beside the repository)", file=sys.stderr)
        return 1

    t0 = time.perf_counter()
    scenario_field(spec, SCENARIO.parent)
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    scenario = load_scenario(SCENARIO)
    world = scenario.world
    _ = world.arrays
    t_world = time.perf_counter() - t0
    t0 = time.perf_counter()
    planner = Planner(world).routes(scenario.starts)
    t_planner = time.perf_counter() - t0
    flow = world.flow
    if not isinstance(flow, GriddedField) or flow.geo is None:
        raise SystemExit(f"bench_exp5: {SCENARIO.name} must name a geographic NetCDF field")
    ny, nx = flow.land_mask.shape
    starts_ll = xy_to_lonlat(flow.geo, scenario.starts)
    goal_ll = xy_to_lonlat(flow.geo, np.asarray([scenario.goal]))[0]

    print(f"# Exp 5 analogue: {scenario.name}")
    print()
    print(f"- field import (open, cut, regrid): {t_import:.2f} s; world build (scenario + obstacle raster): {t_world:.2f} s")
    dx, dy = flow.spacing
    land = float(flow.land_mask.mean())
    print(f"- grid {ny} x {nx} nodes, {dx / 1000:.2f} x {dy / 1000:.2f} km; land {land:.1%}; V_fm {world.v_fm:.3f} m/s")
    step_km, radius_km = world.vessel.step_length / 1000, world.radius / 1000
    print(f"- step {step_km:.2f} km, goal radius {radius_km:.2f} km, obstacle raster {world.obstacles.blocked.shape}")
    print(f"- goal ({goal_ll[0]:.2f}, {goal_ll[1]:.2f}); starts " + ", ".join(f"({s[0]:.2f}, {s[1]:.2f})" for s in starts_ll))
    print(f"- planner: {t_planner:.2f} s (lattice search, 4 starts)")
    print()
    columns = " | ".join(f"start ({s[0]:.1f}, {s[1]:.1f}): effort 1e6, time, ratio" for s in starts_ll)
    header = f"| algorithm | reward | train s | {columns} | mean ratio |"
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    print("| planner | - | " + f"{t_planner:.1f} | " + _cells(planner) + " | x1.00 |")

    report: dict[str, Any] = {"import_s": t_import, "world_s": t_world, "planner_s": t_planner, "grid": [ny, nx]}
    report["planner"] = [p.to_dict() for p in planner]
    report["runs"] = []
    summary: dict[tuple[str, str], tuple[float, float, float]] = {}
    per_run: dict[tuple[str, str], list[PathResult]] = {}
    for reward_name in args.rewards:
        reward = Reward.parse(reward_name)
        for algorithm_name in args.algorithms:
            algorithm = Algorithm.parse(algorithm_name)
            episodes = args.episodes if algorithm.is_tabular or args.dqn_episodes is None else args.dqn_episodes
            seeds_paths: list[list[PathResult]] = []
            seconds: list[float] = []
            for seed in range(args.seeds):
                result = train(world, algorithm, reward, episodes, seed, hyperparameters=None)
                seconds.append(result.wall_seconds)
                seeds_paths.append(attach_effort_ratios(rollout(world, result.policy, scenario.starts, scenario.departure), planner))
            # Mean over seeds, start by start (a PathResult per start carrying the means).
            mean_paths = []
            for i in range(len(scenario.starts)):
                column = [sp[i] for sp in seeds_paths]
                ratios = [p.effort_ratio for p in column if p.effort_ratio is not None]
                mean_paths.append(
                    PathResult(
                        column[0].start,
                        all(p.reached for p in column),
                        int(np.mean([p.steps for p in column])),
                        float(np.mean([p.effort for p in column])),
                        float(np.mean([p.time for p in column])),
                        float(np.mean([p.distance for p in column])),
                        column[0].points,
                        float(np.mean(ratios)) if len(ratios) == len(column) else None,
                    )
                )
            ratio = _mean_ratio(mean_paths)
            effort = float(np.mean([p.effort for p in mean_paths]))
            travel = float(np.mean([p.time for p in mean_paths]))
            summary[(algorithm.value, reward.value)] = (ratio, effort, travel)
            per_run[(algorithm.value, reward.value)] = mean_paths
            print(
                f"| {algorithm.value} | {reward.value} | {np.mean(seconds):.1f} | {_cells(mean_paths)} | {_ratio_text(ratio, mean_paths)} |",
                flush=True,
            )
            paths_json = [[p.to_dict() for p in sp] for sp in seeds_paths]
            run = {"algorithm": algorithm.value, "reward": reward.value, "episodes": episodes, "train_s": seconds, "paths": paths_json}
            report["runs"].append(run)

    if len(args.rewards) > 1:
        print()
        print("Energy vs lan, over the starts both policies reach (mean effort 1e6, mean travel time h):")
        print()
        print("| algorithm | starts | energy effort, time | lan effort, time | energy lower effort | energy longer time |")
        print("|---|---|---|---|---|---|")
        for algorithm_name in args.algorithms:
            e, lan = per_run.get((algorithm_name, "energy")), per_run.get((algorithm_name, "lan"))
            if e is None or lan is None:
                continue
            both = [i for i, (a, b) in enumerate(zip(e, lan, strict=True)) if a.reached and b.reached]
            if not both:
                print(f"| {algorithm_name} | 0 | - | - | - | - |")
                continue
            ee, et = np.mean([e[i].effort for i in both]), np.mean([e[i].time for i in both])
            le, lt = np.mean([lan[i].effort for i in both]), np.mean([lan[i].time for i in both])
            lower, longer = "yes" if ee < le else "no", "yes" if et > lt else "no"
            print(
                f"| {algorithm_name} | {len(both)} | {ee / EFFORT_UNIT:.3f}, {et / 3600:.0f} | {le / EFFORT_UNIT:.3f}, {lt / 3600:.0f} | {lower} | {longer} |"
            )
    for label, runs in (("best", summary), ("best with the energy reward", {k: v for k, v in summary.items() if k[1] == "energy"})):
        if runs:
            (algorithm_name, reward_name), (ratio, _, _) = min(runs.items(), key=lambda kv: kv[1][0])
            verdict = "met" if ratio <= 1.30 else "not met"
            shown = f"x{ratio:.3f}" if np.isfinite(ratio) else "- (some start not reached)"
            print(f"{label}: {algorithm_name}/{reward_name} mean effort_ratio {shown} (target <= 1.30: {verdict})")
    if args.json:
        args.json.write_text(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
