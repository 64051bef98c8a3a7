"""Navigation-core benchmark: throughput, planner latency, route quality, energy vs lan.

    python -m bench.navigation                    # the full protocol (10 seeds, 20,000 episodes)
    python -m bench.navigation --seeds 2 --episodes 5000 --algorithms qlearning dqn
    python -m bench.navigation --speed-only --algorithms pqn dueling_dqn   # the DQN family's time per seed

Every training row carries its wall and CPU seconds and the machine's load (``os.getloadavg``)
when it finished: on a shared machine the wall time says as much about the neighbours.

Prints Markdown tables (and writes them with the raw numbers as JSON when ``--out`` is given).
Training runs go to a pool of ``--jobs`` processes, one torch thread each; throughput is timed
in the main process alone, one core.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.training import Algorithm, train
from app.domain.experiments import attach_effort_ratios, load_scenario
from app.domain.navigation.obstacles import points_in_polygon
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.rewards import Reward

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TARGETS = {  # scenario -> algorithm group -> max mean effort_ratio (issue "Navigation core"; pqn: issue 20)
    "paper-exp1": {"qlearning": 1.20, "best_dqn": 1.15, "pqn": 1.10},
    "paper-exp2": {"qlearning": 1.30, "best_dqn": 1.30, "pqn": 1.20},
}
DQN_FAMILY = ("dqn", "dueling_dqn", "pqn")


def touches_island(path: PathResult, polygons: tuple[np.ndarray, ...]) -> bool:
    """Dense test of every step segment against the true polygons (not the raster)."""
    if len(path.points) < 2 or not polygons:
        return False
    t = np.linspace(0.0, 1.0, 31)[:, None, None]
    a, b = path.points[:-1][None], path.points[1:][None]
    dense = (a + t * (b - a)).reshape(-1, 2)
    return any(points_in_polygon(dense, p).any() for p in polygons)


def run_one(job: tuple[str, str, str, int, int]) -> dict[str, Any]:
    """Train one (scenario, algorithm, reward, seed) and route the scenario's starts."""
    import torch

    torch.set_num_threads(1)
    name, algorithm, reward, seed, episodes = job
    scenario = load_scenario(SCENARIOS / f"{name}.json")
    world = scenario.world
    cpu = time.process_time()
    result = train(world, Algorithm(algorithm), Reward(reward), episodes, seed)
    cpu = time.process_time() - cpu
    planner = Planner(world).routes(scenario.starts)
    paths = attach_effort_ratios(rollout(world, result.policy, scenario.starts, scenario.departure), planner)
    return {
        "scenario": name,
        "algorithm": algorithm,
        "reward": reward,
        "seed": seed,
        "wall_seconds": result.wall_seconds,
        "cpu_seconds": cpu,
        "load": os.getloadavg()[0],
        "env_steps": result.log.env_steps,
        "final_return": result.final_return,
        "effort": [p.effort for p in paths],
        "time": [p.time for p in paths],
        "ratio": [p.effort_ratio if p.effort_ratio is not None else float("nan") for p in paths],
        "reached": [p.reached for p in paths],
        "touches": [touches_island(p, scenario.polygons) for p in paths],
    }


def throughput(episodes: int, repeats: int) -> list[dict[str, Any]]:
    """Tabular steps per second on one core (compiled code already cached by a warm-up)."""
    rows = []
    for name in ("paper-exp1", "paper-exp2"):
        world = load_scenario(SCENARIOS / f"{name}.json").world
        for algorithm in (Algorithm.QLEARNING, Algorithm.SARSA):
            train(world, algorithm, Reward.ENERGY, 200, 0)
            walls, sps, cpu_sps = [], [], []
            for seed in range(repeats):
                cpu = time.process_time()
                result = train(world, algorithm, Reward.ENERGY, episodes, seed)
                cpu = time.process_time() - cpu
                walls.append(result.wall_seconds)
                sps.append(result.log.env_steps / result.wall_seconds)
                cpu_sps.append(result.log.env_steps / cpu)
            rows.append(
                {
                    "scenario": name,
                    "algorithm": algorithm.value,
                    "episodes": episodes,
                    "wall_median": statistics.median(walls),
                    "sps_median": statistics.median(sps),
                    "sps_cpu_median": statistics.median(cpu_sps),
                }
            )
    return rows


def dqn_wall_time(episodes: int, algorithms: list[str], seeds: int, threads: int) -> list[dict[str, Any]]:
    """Seeds of each network learner on Exp 1, one after another in this process (``threads`` torch threads),
    with the effort_ratio of its routes: the issue-20 target is pqn <= 30 s and <= 1.10."""
    import torch

    torch.set_num_threads(threads)
    scenario = load_scenario(SCENARIOS / "paper-exp1.json")
    world = scenario.world
    planner = Planner(world).routes(scenario.starts)
    rows = []
    for algorithm in [Algorithm(a) for a in algorithms if a in DQN_FAMILY]:
        for seed in range(seeds):
            cpu = time.process_time()
            result = train(world, algorithm, Reward.ENERGY, episodes, seed)
            cpu = time.process_time() - cpu
            paths = attach_effort_ratios(rollout(world, result.policy, scenario.starts, scenario.departure), planner)
            ratios = [p.effort_ratio if p.effort_ratio is not None else float("nan") for p in paths]
            rows.append(
                {
                    "algorithm": algorithm.value, "seed": seed, "episodes": episodes, "wall_seconds": result.wall_seconds,
                    "cpu_seconds": cpu, "load": os.getloadavg()[0], "env_steps": result.log.env_steps,
                    "mean_ratio": float(np.mean(ratios)), "reached": sum(p.reached for p in paths),
                }
            )  # fmt: skip
    return rows


def planner_latency(repeats: int) -> list[dict[str, Any]]:
    rows = []
    for name in ("paper-exp1", "paper-exp2"):
        scenario = load_scenario(SCENARIOS / f"{name}.json")
        Planner(scenario.world).routes(scenario.starts[:1])  # loads the compiled kernels
        times = []
        for _ in range(repeats):
            fresh = load_scenario(SCENARIOS / f"{name}.json")
            t0 = time.perf_counter()
            Planner(fresh.world).routes(fresh.starts)
            times.append(time.perf_counter() - t0)
        rows.append(
            {"scenario": name, "starts": len(scenario.starts), "seconds_median": statistics.median(times), "seconds_max": max(times)}
        )
    return rows


def quality_tables(runs: list[dict[str, Any]]) -> tuple[list[str], list[dict[str, Any]]]:
    lines: list[str] = []
    verdicts: list[dict[str, Any]] = []
    for name in dict.fromkeys(r["scenario"] for r in runs):
        lines += [
            f"### {name}, reward energy: mean effort_ratio over the four starts",
            "",
            "| algorithm | seeds | mean | std | min | max | all starts reached | island touched | train s (median) | CPU s (median) | load (median) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        means: dict[str, float] = {}
        for algorithm in dict.fromkeys(r["algorithm"] for r in runs):
            rows = [r for r in runs if r["scenario"] == name and r["algorithm"] == algorithm and r["reward"] == "energy"]
            if not rows:
                continue
            per_seed = [float(np.mean(r["ratio"])) for r in rows]
            means[algorithm] = float(np.mean(per_seed))
            reached = sum(all(r["reached"]) for r in rows)
            touched = sum(any(r["touches"]) for r in rows)
            wall = statistics.median(r["wall_seconds"] for r in rows)
            cpu = statistics.median(r.get("cpu_seconds", float("nan")) for r in rows)  # runs stored before issue 20 have none
            load = statistics.median(r.get("load", float("nan")) for r in rows)
            lines.append(
                f"| {algorithm} | {len(rows)} | {np.mean(per_seed):.3f} | {np.std(per_seed):.3f} | {min(per_seed):.3f} | {max(per_seed):.3f} | {reached}/{len(rows)} | {touched}/{len(rows)} | {wall:.1f} | {cpu:.1f} | {load:.1f} |"
            )
        lines.append("")
        for group, limit in TARGETS.get(name, {}).items():
            keys = list(DQN_FAMILY) if group == "best_dqn" else [group]
            present = [means[k] for k in keys if k in means]
            if present:
                value = min(present)
                verdicts.append({"scenario": name, "target": f"{group} <= {limit}", "measured": round(value, 3), "met": value <= limit})
    return lines, verdicts


def lan_table(runs: list[dict[str, Any]]) -> list[str]:
    """The paper's claim start by start, over the seeds whose route reached the goal with each reward.

    A route that times out has no meaningful travel time, so it is counted (``reached``) but not
    averaged; "holds" needs at least one arrival with each reward.
    """
    lines = [
        "### energy vs lan, start by start (mean over the seeds whose route arrived): effort lower and time longer with energy?",
        "",
        "| scenario | algorithm | start | arrived energy / lan | effort energy | effort lan | time energy | time lan | holds |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    keys = dict.fromkeys((r["scenario"], r["algorithm"]) for r in runs)
    for name, algorithm in keys:
        by_reward = {
            rw: [r for r in runs if r["scenario"] == name and r["algorithm"] == algorithm and r["reward"] == rw] for rw in ("energy", "lan")
        }
        if not by_reward["energy"] or not by_reward["lan"]:
            continue
        starts = load_scenario(SCENARIOS / f"{name}.json").starts
        for i, s in enumerate(starts):
            arrived = {rw: [r for r in rows if r["reached"][i]] for rw, rows in by_reward.items()}
            counts = f"{len(arrived['energy'])}/{len(by_reward['energy'])} / {len(arrived['lan'])}/{len(by_reward['lan'])}"
            if not arrived["energy"] or not arrived["lan"]:
                lines.append(f"| {name} | {algorithm} | ({s[0]:g}, {s[1]:g}) | {counts} | - | - | - | - | n/a |")
                continue
            e = {rw: float(np.mean([r["effort"][i] for r in rows])) for rw, rows in arrived.items()}
            t = {rw: float(np.mean([r["time"][i] for r in rows])) for rw, rows in arrived.items()}
            holds = e["energy"] < e["lan"] and t["energy"] > t["lan"]
            lines.append(
                f"| {name} | {algorithm} | ({s[0]:g}, {s[1]:g}) | {counts} | {e['energy']:.1f} | {e['lan']:.1f} | {t['energy']:.0f} | {t['lan']:.0f} | {'yes' if holds else 'no'} |"
            )
    return lines


def rescore(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Recompute ``ratio`` of stored runs against the current planner (routes do not depend on it)."""
    references = {}
    for name in dict.fromkeys(r["scenario"] for r in runs):
        scenario = load_scenario(SCENARIOS / f"{name}.json")
        references[name] = [p.effort if p.reached else float("nan") for p in Planner(scenario.world).routes(scenario.starts)]
    for r in runs:
        r["ratio"] = [e / ref for e, ref in zip(r["effort"], references[r["scenario"]], strict=True)]
    return runs


def report_quality(runs: list[dict[str, Any]], header: str) -> tuple[list[dict[str, Any]], list[str]]:
    print(header)
    lines, verdicts = quality_tables(runs)
    print("\n".join(lines))
    print("| target | scenario | measured | met |\n|---|---|---|---|")
    for v in verdicts:
        print(f"| {v['target']} | {v['scenario']} | {v['measured']} | {'yes' if v['met'] else 'NO'} |")
    print()
    lan = lan_table(runs)
    print("\n".join(lan))
    return verdicts, lan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10, help="seeds per algorithm with the energy reward")
    parser.add_argument("--lan-seeds", type=int, default=3, help="seeds per algorithm with the lan reward")
    parser.add_argument("--episodes", type=int, default=20_000)
    parser.add_argument("--algorithms", nargs="+", default=[a.value for a in Algorithm])
    parser.add_argument("--scenarios", nargs="+", default=["paper-exp1", "paper-exp2"])
    parser.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 1)))
    parser.add_argument("--out", type=Path, help="write the tables and raw numbers as JSON")
    parser.add_argument("--speed-only", action="store_true", help="only throughput, planner latency and the DQN family's time per seed")
    parser.add_argument("--speed-seeds", type=int, default=1, help="--speed-only: seeds per DQN-family learner")
    parser.add_argument("--threads", type=int, default=2, help="--speed-only: torch threads (the issue's protocol: 2 cores)")
    parser.add_argument("--rescore", type=Path, help="re-score the runs of an earlier --out file against the current planner")
    args = parser.parse_args()
    if args.rescore:
        runs = rescore(json.loads(args.rescore.read_text())["runs"])
        verdicts, _ = report_quality(runs, f"## Route quality, re-scored from {args.rescore} ({len(runs)} training runs)\n")
        if args.out:
            args.out.write_text(json.dumps({"runs": runs, "verdicts": verdicts}, indent=1))
        return

    print("## Tabular throughput (one core, 20,000-episode protocol, median of 3 seeds)\n")
    tp = throughput(args.episodes, 3)
    print("| scenario | algorithm | seconds per seed | env steps/s (wall) | env steps/s (CPU time) |\n|---|---|---|---|---|")
    for r in tp:
        print(f"| {r['scenario']} | {r['algorithm']} | {r['wall_median']:.2f} | {r['sps_median']:,.0f} | {r['sps_cpu_median']:,.0f} |")
    print("\n## Planner: the four starts of a scenario, fresh planner each time (median of 5)\n")
    pl = planner_latency(5)
    print("| scenario | starts | seconds (median) | seconds (max) |\n|---|---|---|---|")
    for r in pl:
        print(f"| {r['scenario']} | {r['starts']} | {r['seconds_median']:.2f} | {r['seconds_max']:.2f} |")
    if args.speed_only:
        print(f"\n## DQN family on Exp 1: {args.episodes:,} episodes per seed, one after another, CPU ({args.threads} torch threads)\n")
        dq = dqn_wall_time(args.episodes, args.algorithms, args.speed_seeds, args.threads)
        print("| algorithm | seed | wall s | CPU s | load | env steps | env steps/s | mean effort_ratio | starts reached |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in dq:
            print(
                f"| {r['algorithm']} | {r['seed']} | {r['wall_seconds']:.1f} | {r['cpu_seconds']:.1f} | {r['load']:.1f} | {r['env_steps']:,} "
                f"| {r['env_steps'] / r['wall_seconds']:,.0f} | {r['mean_ratio']:.3f} | {r['reached']}/4 |"
            )
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps({"throughput": tp, "planner": pl, "dqn": dq}, indent=1))
        return

    jobs = [(s, a, "energy", seed, args.episodes) for s in args.scenarios for a in args.algorithms for seed in range(args.seeds)]
    jobs += [(s, a, "lan", seed, args.episodes) for s in args.scenarios for a in args.algorithms for seed in range(args.lan_seeds)]
    jobs.sort(key=lambda j: j[1] in ("sarsa", "qlearning"))  # long DQN-family runs first
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        runs = list(pool.map(run_one, jobs))
    verdicts, _ = report_quality(
        runs, f"\n## Route quality ({len(runs)} training runs, {args.jobs} processes, {time.perf_counter() - started:.0f} s)\n"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"throughput": tp, "planner": pl, "runs": runs, "verdicts": verdicts}, indent=1))


if __name__ == "__main__":
    main()
