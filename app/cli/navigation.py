"""``flowroute train | route | plan | evaluate | experiment``: the navigation core from a shell."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.policy import AnyPolicy, load_policy, save_policy
from app.domain.algorithms.progress import Progress, ProgressCallback
from app.domain.algorithms.training import Algorithm, train
from app.domain.errors import InvalidInput
from app.domain.experiments import Scenario, attach_effort_ratios, load_scenario, perturb_vortex
from app.domain.export import RouteFormat, render_routes
from app.domain.fields.base import FloatArray
from app.domain.fields.lamb import LambField
from app.domain.geo import with_lonlat
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.rewards import Reward


def _point_arg(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y, got {text!r}") from None
    return x, y


def _starts(scenario: Scenario, given: list[tuple[float, float]] | None) -> FloatArray:
    starts = np.array(given, dtype=np.float64).reshape(-1, 2) if given else scenario.starts
    if starts.shape[0] == 0:
        raise InvalidInput("start", "the scenario has no starts; pass --start X,Y")
    for i, s in enumerate(starts):
        scenario.world.check_free("start" if given else f"scenario.starts[{i}]", s)
    return starts


def _progress_bar(total: int, label: str) -> tuple[ProgressCallback, tqdm]:  # type: ignore[type-arg]
    bar = tqdm(total=total, desc=label, unit="ep", file=sys.stderr, dynamic_ncols=True, leave=False)

    def update(p: Progress) -> None:
        bar.update(p.episodes_done - bar.n)
        bar.set_postfix(ret=f"{p.smoothed_return:.1f}", goal=f"{p.goal_rate:.0%}")

    return update, bar


def _check_policy(policy: AnyPolicy, scenario: Scenario) -> None:
    if policy.bounds != scenario.flow.bounds:
        trained, given = policy.bounds.to_dict(), scenario.flow.bounds.to_dict()
        raise InvalidInput("policy", f"trained on bounds {trained}, but the scenario's are {given}")


def _routes(scenario: Scenario, policy: AnyPolicy, starts: FloatArray, planner: Planner | None = None) -> list[PathResult]:
    paths = rollout(scenario.world, policy, starts)
    return attach_effort_ratios(paths, (planner or Planner(scenario.world)).routes(starts))


def _emit(paths: list[PathResult], fmt: str | None, scenario: Scenario, algorithm: str | None) -> None:
    """A table for people, or a ``--format`` document (lon/lat added on geographic fields)."""
    if fmt is not None:
        print(render_routes(with_lonlat(paths, scenario.flow), fmt, algorithm)[0])
        return
    print(f"{'start':>16} {'reached':>7} {'steps':>5} {'effort':>9} {'time s':>8} {'dist m':>8} {'ratio':>6}")
    for p in paths:
        ratio = "-" if p.effort_ratio is None else f"{p.effort_ratio:.3f}"
        print(f"{p.start!s:>16} {p.reached!s:>7} {p.steps:>5} {p.effort:>9.2f} {p.time:>8.1f} {p.distance:>8.1f} {ratio:>6}")


def cmd_train(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    algorithm = Algorithm.parse(args.algorithm)
    reward = Reward.parse(args.reward)
    callback, bar = _progress_bar(args.episodes, f"{algorithm.value}/{reward.value}")
    try:
        result = train(scenario.world, algorithm, reward, args.episodes, args.seed, callback=callback, device=args.device)
    finally:
        bar.close()
    save_policy(result.policy, args.out)
    print(
        json.dumps(
            {
                "algorithm": algorithm.value,
                "reward": reward.value,
                "episodes": args.episodes,
                "seed": args.seed,
                "wall_seconds": round(result.wall_seconds, 3),
                "env_steps": result.log.env_steps,
                "env_steps_per_second": round(result.log.env_steps / max(result.wall_seconds, 1e-9)),
                "final_return": round(result.final_return, 4),
                "goal_rate": round(result.goal_rate, 4),
                "policy": str(args.out),
            }
        )
    )
    return 0


def cmd_route(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    policy = load_policy(args.policy)
    _check_policy(policy, scenario)
    _emit(_routes(scenario, policy, _starts(scenario, args.start)), args.format, scenario, policy.meta.get("algorithm"))
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    _emit(Planner(scenario.world).routes(_starts(scenario, args.start)), args.format, scenario, "planner")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    scenario = perturb_vortex(load_scenario(args.scenario), args.move_vortex, args.percent)
    policy = load_policy(args.policy)
    _check_policy(policy, scenario)
    _emit(_routes(scenario, policy, _starts(scenario, args.start)), args.format, scenario, policy.meta.get("algorithm"))
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from app.domain.experiment_run import run_experiment

    scenario = load_scenario(args.scenario)
    algorithms = [Algorithm.parse(a) for a in args.algorithms]
    rewards = [Reward.parse(r) for r in args.rewards]
    if args.seeds < 1:
        raise InvalidInput("seeds", "must be at least 1")
    if args.report is not None and isinstance(scenario.flow, LambField):
        perturb_vortex(scenario, args.move_vortex, args.percent)  # reject a bad vortex before hours of training
    report = run_experiment(scenario, algorithms, rewards, args.seeds, args.episodes, progress=True)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print(report.to_markdown())
    if args.report is not None:
        from app.domain.report import write_report

        index = write_report(report, args.report, args.move_vortex, args.percent)
        print(f"report: {index}", file=sys.stderr)
    return 0


def _add_format(p: argparse.ArgumentParser) -> None:
    formats = [f.value for f in RouteFormat]
    p.add_argument("--format", choices=formats, help="print the routes as json, geojson or gpx (gpx: geographic fields only)")
    p.add_argument("--json", dest="format", action="store_const", const=RouteFormat.JSON.value, help="alias of --format json")


def register(sub: Any) -> None:
    algorithms = [a.value for a in Algorithm]
    rewards = [r.value for r in Reward]

    p = sub.add_parser("train", help="train a policy on a scenario")
    p.add_argument("scenario", type=Path)
    p.add_argument("--algorithm", required=True, help=f"one of {', '.join(algorithms)}")
    p.add_argument("--reward", default="energy", help=f"one of {', '.join(rewards)}")
    p.add_argument("--episodes", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="torch device for dqn / dueling_dqn (cpu, cuda, auto)")
    p.add_argument("--out", type=Path, required=True, help="policy file to write (.npz)")
    p.set_defaults(handler=cmd_train)

    for name, handler, helptext in (
        ("route", cmd_route, "routes of a trained policy"),
        ("evaluate", cmd_evaluate, "zero-shot routes on a perturbed field"),
    ):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("policy", type=Path)
        p.add_argument("--scenario", type=Path, required=True)
        p.add_argument("--start", type=_point_arg, action="append", help="X,Y (repeatable)")
        _add_format(p)
        if name == "evaluate":
            p.add_argument("--move-vortex", type=int, required=True, help="vortex number (1-based)")
            p.add_argument("--percent", type=float, required=True)
        p.set_defaults(handler=handler)

    p = sub.add_parser("plan", help="full-knowledge minimum-effort routes")
    p.add_argument("scenario", type=Path)
    p.add_argument("--start", type=_point_arg, action="append", help="X,Y (repeatable)")
    _add_format(p)
    p.set_defaults(handler=cmd_plan)

    p = sub.add_parser("experiment", help="train every combination and print the paper's tables")
    p.add_argument("scenario", type=Path)
    p.add_argument("--algorithms", nargs="+", default=algorithms)
    p.add_argument("--rewards", nargs="+", default=rewards)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--episodes", type=int, default=20_000)
    p.add_argument("--json", action="store_true")
    p.add_argument("--report", type=Path, metavar="DIR", help="write the paper's figures (PNG), tables.md and index.md into DIR")
    p.add_argument("--move-vortex", type=int, default=4, help="report: vortex (1-based) moved for the zero-shot figures")
    p.add_argument("--percent", type=float, default=20.0, help="report: how far it moves, in %% of its distance to the others")
    p.set_defaults(handler=cmd_experiment)
