"""Run a scenario's full comparison (algorithms x rewards x seeds): the paper's Tables II/III."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.progress import TrainResult
from app.domain.algorithms.training import Algorithm, train
from app.domain.experiments import Scenario, SeedStatistics, attach_effort_ratios, seed_statistics
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.rewards import Reward


@dataclass
class RunSummary:
    """One (algorithm, reward) pair over all its seeds."""

    algorithm: Algorithm
    reward: Reward
    results: list[TrainResult] = field(default_factory=list)
    paths: list[list[PathResult]] = field(default_factory=list)  # [seed][start]

    @property
    def statistics(self) -> SeedStatistics:
        return seed_statistics([r.log.returns for r in self.results])

    def per_start(self) -> list[dict[str, float]]:
        """Mean effort, time, effort_ratio and reach rate per start over seeds."""
        out = []
        for i in range(len(self.paths[0])):
            column = [seed_paths[i] for seed_paths in self.paths]
            ratios = [p.effort_ratio for p in column if p.effort_ratio is not None]
            out.append(
                {
                    "effort": float(np.mean([p.effort for p in column])),
                    "time": float(np.mean([p.time for p in column])),
                    "effort_ratio": float(np.mean(ratios)) if ratios else float("nan"),
                    "reached": float(np.mean([p.reached for p in column])),
                }
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "algorithm": self.algorithm.value,
            "reward": self.reward.value,
            "seeds": [
                {
                    "seed": s,
                    "wall_seconds": r.wall_seconds,
                    "env_steps": r.log.env_steps,
                    "final_return": r.final_return,
                    "goal_rate": r.goal_rate,
                    "paths": [p.to_dict() for p in paths],
                }
                for s, (r, paths) in enumerate(zip(self.results, self.paths, strict=True))
            ],
            "per_start": self.per_start(),
            "statistics": self.statistics.to_dict(),
        }


@dataclass
class ExperimentReport:
    scenario: Scenario
    planner: list[PathResult]
    runs: list[RunSummary]

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario.name,
            "starts": self.scenario.starts.tolist(),
            "planner": [p.to_dict() for p in self.planner],
            "runs": [r.to_dict() for r in self.runs],
        }

    def to_markdown(self) -> str:
        starts = [f"({s[0]:g}, {s[1]:g})" for s in self.scenario.starts]
        lines = [f"# {self.scenario.name}: control effort, travel time [s] and effort_ratio per start (mean over seeds)", ""]
        header = "| algorithm | " + " | ".join(starts) + " |"
        rule = "|---|" + "---|" * len(starts)
        lines += ["## planner (full knowledge)", "", header, rule]
        lines.append("| planner | " + " | ".join(f"{p.effort:.1f}, {p.time:.0f}s" for p in self.planner) + " |")
        for reward in dict.fromkeys(r.reward for r in self.runs):
            lines += ["", f"## reward `{reward.value}`", "", header, rule]
            for run in (r for r in self.runs if r.reward is reward):
                cells = [
                    f"{c['effort']:.1f}, {c['time']:.0f}s, x{c['effort_ratio']:.2f}"
                    + ("" if c["reached"] == 1 else f" ({c['reached']:.0%} reached)")
                    for c in run.per_start()
                ]
                lines.append(f"| {run.algorithm.value} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "## converged return over seeds (last 10 % of episodes)",
            "",
            "| algorithm | reward | seeds | mean | std | 95% CI | episode mean (std) |",
            "|---|---|---|---|---|---|---|",
        ]
        for run in self.runs:
            st = run.statistics
            lines.append(
                f"| {run.algorithm.value} | {run.reward.value} | {st.n_seeds} | {st.mean:.1f} | {st.std:.1f} | [{st.ci_low:.1f}, {st.ci_high:.1f}] | {st.episode_mean:.1f} ({st.episode_std:.1f}) |"
            )
        return "\n".join(lines)


def run_experiment(
    scenario: Scenario, algorithms: list[Algorithm], rewards: list[Reward], seeds: int, episodes: int, progress: bool = False
) -> ExperimentReport:
    """Train every (algorithm, reward, seed) and route the scenario's starts with each policy."""
    world = scenario.world
    planner = Planner(world).routes(scenario.starts)
    runs = []
    bar = tqdm(total=len(algorithms) * len(rewards) * seeds, desc="experiment", unit="run", file=sys.stderr, disable=not progress)
    for reward in rewards:
        for algorithm in algorithms:
            run = RunSummary(algorithm, reward)
            for seed in range(seeds):
                bar.set_postfix_str(f"{algorithm.value}/{reward.value}/seed {seed}")
                result = train(world, algorithm, reward, episodes, seed)
                run.results.append(result)
                run.paths.append(attach_effort_ratios(rollout(world, result.policy, scenario.starts, scenario.departure), planner))
                bar.update(1)
            runs.append(run)
    bar.close()
    return ExperimentReport(scenario, planner, runs)
