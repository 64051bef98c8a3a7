"""``flowroute train | route | plan | evaluate | experiment``: the navigation core from a shell."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.domain.errors import InvalidInput

if TYPE_CHECKING:  # numba, scipy and torch load only when a command runs, so --help stays instant
    from tqdm import tqdm

    from app.domain.algorithms.planner import Planner
    from app.domain.algorithms.policy import AnyPolicy
    from app.domain.algorithms.progress import ProgressCallback
    from app.domain.experiments import Scenario
    from app.domain.fields.base import FloatArray
    from app.domain.navigation.paths import PathResult

# The names of ``Algorithm``, ``Reward`` and ``RouteFormat`` (a unit test keeps them equal),
# written out so that building the parser imports none of the compiled modules.
ALGORITHMS = ("sarsa", "qlearning", "dqn", "dueling_dqn", "pqn")
REWARDS = ("energy", "lan")
ROUTE_FORMATS = ("json", "geojson", "gpx", "rtz")


def _point_arg(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B (LON,LAT or X,Y), got {text!r}") from None
    return x, y


def _hyperparameters(text: str | None) -> dict[str, Any]:
    """``--hyperparameters '{"grid_x": 70}'``: a JSON object (checked key by key by ``train``)."""
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInput("hyperparameters", f"not valid JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(value, dict):
        raise InvalidInput("hyperparameters", 'must be a JSON object, e.g. {"grid_x": 70, "grid_y": 70}')
    return value


class FileCheckpoint:
    """A DQN run's checkpoint in one file, replaced atomically (``--checkpoint``).

    Checked when made, before any training: a directory, a missing folder, an unreadable file or
    one that is not a checkpoint (read as data, never unpickled as code) is a one-line error.
    """

    def __init__(self, path: Path) -> None:
        if path.is_dir():
            raise InvalidInput("checkpoint", f"{path} is a directory; give the path of a file")
        if not path.parent.is_dir():
            raise InvalidInput("checkpoint", f"the folder {path.parent} does not exist")
        self.path = path
        try:
            self._saved = path.read_bytes() if path.exists() else None
        except OSError as exc:
            raise InvalidInput("checkpoint", f"cannot read {path}: {exc.strerror}") from None
        if self._saved is not None:
            from app.domain.algorithms.checkpoint_state import read_checkpoint  # torch: only when there is one to read

            read_checkpoint(self._saved, ())

    def load(self) -> bytes | None:
        return self._saved

    def save(self, data: bytes) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(self.path)


def _as_list(value: list[tuple[float, float]] | tuple[float, float] | None) -> list[tuple[float, float]] | None:
    return [value] if isinstance(value, tuple) else value


def _given_points(args: argparse.Namespace, name: str) -> tuple[list[tuple[float, float]], bool] | None:
    """``--NAME`` (the field's own units) or ``--NAME-xy`` (frame metres) pairs, and whether they are metres."""
    given, metres = (_as_list(getattr(args, key, None)) for key in (name, f"{name}_xy"))
    if given and metres:
        raise InvalidInput(name, f"give --{name} (lon,lat on a geographic field) or --{name}-xy (frame metres), not both")
    if metres:
        return metres, True
    return (given, False) if given else None


def _to_metres(scenario: Scenario, pairs: list[tuple[float, float]], metres: bool, name: str) -> FloatArray:
    """The user's pairs as frame metres: on a geographic field ``--start``/``--goal`` are lon,lat degrees."""
    import numpy as np

    from app.domain.geo import field_frame, lonlat_to_xy

    frame = field_frame(scenario.flow)
    if metres or frame is None:
        return np.array(pairs, dtype=np.float64).reshape(-1, 2)
    return lonlat_to_xy(frame, [list(p) for p in pairs], name, many=True)


def _check_free(scenario: Scenario, name: str, points: FloatArray) -> None:
    """Each point inside the field and free; on a geographic field the error quotes it in lon/lat."""
    from app.domain.geo import field_frame, in_lonlat

    frame = field_frame(scenario.flow)
    for i, p in enumerate(points):
        try:
            scenario.world.check_free(name if len(points) == 1 else f"{name}[{i}]", p)
        except InvalidInput as exc:
            raise in_lonlat(exc, frame, p) from None


def _with_goal(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario, its goal replaced by ``--goal`` / ``--goal-xy`` when given."""
    from dataclasses import replace

    from app.domain.geo import field_frame, in_lonlat

    given = _given_points(args, "goal")
    if given is None:
        return scenario
    goal = _to_metres(scenario, given[0], given[1], "goal")
    moved = replace(scenario, goal=(float(goal[0, 0]), float(goal[0, 1])))
    try:
        moved.world  # noqa: B018 (builds the world, which checks the goal is inside and free)
    except InvalidInput as exc:
        raise (in_lonlat(exc, field_frame(scenario.flow), goal[0]) if exc.field == "goal" else exc) from None
    return moved


def _starts(scenario: Scenario, args: argparse.Namespace) -> FloatArray:
    """``--start`` (lon,lat on geographic fields, metres on metric ones) or ``--start-xy`` (metres), else the scenario's."""
    given = _given_points(args, "start")
    if given is None:
        starts = scenario.starts
        if starts.shape[0] == 0:
            raise InvalidInput("start", "the scenario has no starts; pass --start")
        for i, s in enumerate(starts):
            scenario.world.check_free(f"scenario.starts[{i}]", s)
        return starts
    starts = _to_metres(scenario, given[0], given[1], "start")
    _check_free(scenario, "start", starts)
    return starts


def _progress_bar(total: int, label: str) -> tuple[ProgressCallback, tqdm]:  # type: ignore[type-arg]
    from tqdm import tqdm

    from app.domain.algorithms.progress import Progress

    # tqdm's own rate and remaining time average the episodes since the start, which shorten many
    # times over as a learner improves: the bar shows the learner's measured rate and ETA instead.
    fmt = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"
    bar = tqdm(total=total, desc=label, unit="ep", file=sys.stderr, dynamic_ncols=True, leave=False, bar_format=fmt)

    def update(p: Progress) -> None:
        bar.update(p.episodes_done - bar.n)
        rate = "-" if p.episodes_per_second is None else f"{p.episodes_per_second:.1f}"
        eta = "-" if p.eta_seconds is None else tqdm.format_interval(p.eta_seconds)
        bar.set_postfix_str(f"{rate} ep/s, eta {eta}, ret {p.smoothed_return:.1f}, goal {p.goal_rate:.0%}")

    return update, bar


def _check_policy(policy: AnyPolicy, scenario: Scenario) -> None:
    if policy.bounds != scenario.flow.bounds:
        trained, given = policy.bounds.to_dict(), scenario.flow.bounds.to_dict()
        raise InvalidInput("policy", f"trained on bounds {trained}, but the scenario's are {given}")


def _time_arg(scenario: Scenario, text: str, field: str, in_data: bool = True) -> float:
    """A time argument: ISO on geographic fields, seconds on metric ones (``in_data``: within the data's span)."""
    from app.domain.experiments import parse_departure
    from app.domain.fields.base import is_geographic_flow

    is_geo = is_geographic_flow(scenario.flow)
    try:
        return parse_departure(text if is_geo else float(text), scenario.flow, field, in_data)
    except ValueError:
        raise InvalidInput(field, f"must be a number of seconds on a metric field, got {text!r}") from None


def _departure(scenario: Scenario, text: str | None) -> float:
    """``--departure``: ISO on geographic fields, seconds on metric ones; default the scenario's, then the field's first
    time (resolved here once: the domain takes a number)."""
    return scenario.departure if text is None else _time_arg(scenario, text, "departure")


def _departure_window(scenario: Scenario, text: str | None) -> tuple[float, float] | None:
    """``--departure-window START,END`` (times as ``--departure``)."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 2:
        raise InvalidInput("departure_window", f"must be START,END, got {text!r}")
    lo, hi = (_time_arg(scenario, part.strip(), "departure_window") for part in parts)
    return lo, hi


def _routes(
    scenario: Scenario, policy: AnyPolicy, starts: FloatArray, departure: float, planner: Planner | None = None
) -> list[PathResult]:
    from app.domain.algorithms.strategies import reference_routes
    from app.domain.experiments import attach_effort_ratios
    from app.domain.navigation.paths import rollout

    paths = rollout(scenario.world, policy, starts, departure)
    reference = planner.routes(starts) if planner is not None else reference_routes(scenario.world, starts, departure)
    return attach_effort_ratios(paths, reference)


def _provenance(args: argparse.Namespace, scenario: Scenario) -> dict[str, Any]:
    """The ``provenance`` a ``--format`` document carries: the scenario's field (a NetCDF file's name and sha256 and
    its cut, or the analytic parameters), the data's span, and the hash of the command (the scenario by its sha256)."""
    import hashlib

    from app.domain.fields.lamb import LambField
    from app.domain.routes.provenance import analytic_source, provenance, request_sha256

    with args.scenario.open("rb") as f:
        scenario_sha256 = hashlib.file_digest(f, "sha256").hexdigest()
    source: dict[str, Any]
    if isinstance(scenario.flow, LambField):
        source = analytic_source(scenario.flow)
    else:
        spec = json.loads(args.scenario.read_text()).get("field", {})
        with (args.scenario.parent / spec["netcdf"]).open("rb") as f:
            sha256 = hashlib.file_digest(f, "sha256").hexdigest()
        cut = {key: spec[key] for key in ("bbox", "time", "depth") if key in spec}
        source = {"source": "netcdf", "file": Path(spec["netcdf"]).name, "sha256": sha256, **cut}
    asked = {key: value for key, value in vars(args).items() if key not in ("handler", "format", "scenario", "policy")}
    request = {"command": args.command, "scenario_sha256": scenario_sha256, "args": asked}
    return provenance(request_sha256(source)[:32], source, scenario.flow, request)


def _emit(
    paths: list[PathResult],
    fmt: str | None,
    scenario: Scenario,
    algorithm: str | None,
    strategy: str | None = None,
    about: dict[str, Any] | None = None,
) -> None:
    """A table for people, or a ``--format`` document of the route values: the API's answer (JSON: ``units``,
    ``strategy``, ``paths``, ``provenance``), GeoJSON, GPX or RTZ, each with ``about``, the answer's provenance.
    ``strategy``: the planner that made the routes, or for a policy's the reference of ``effort_ratio``."""
    from app.domain.export import render_routes
    from app.domain.routes import build_route

    if fmt is not None:
        planned = algorithm == "planner"
        routes = [build_route(p, scenario.world, planned, p.extra.pop("strategy", strategy) if planned else None) for p in paths]
        content = render_routes(routes, fmt, algorithm, provenance=about, echo={"strategy": strategy})[0]
        sys.stdout.write(content if content.endswith("\n") else content + "\n")  # the API's document, byte for byte
        return
    print(f"{'start':>16} {'reached':>7} {'steps':>5} {'effort':>9} {'time s':>8} {'dist m':>8} {'ratio':>6}")
    for p in paths:
        ratio = "-" if p.effort_ratio is None else f"{p.effort_ratio:.3f}"
        print(f"{p.start!s:>16} {p.reached!s:>7} {p.steps:>5} {p.effort:>9.2f} {p.time:>8.1f} {p.distance:>8.1f} {ratio:>6}")


def cmd_train(args: argparse.Namespace) -> int:
    from app.domain.algorithms.policy import save_policy
    from app.domain.algorithms.training import Algorithm, default_episodes, train
    from app.domain.experiments import load_scenario
    from app.domain.navigation.rewards import Reward

    algorithm = Algorithm.parse(args.algorithm)
    store = None if args.checkpoint is None or algorithm.is_tabular else FileCheckpoint(args.checkpoint)  # checked first
    scenario = load_scenario(args.scenario)
    reward = Reward.parse(args.reward)
    hyperparameters = _hyperparameters(args.hyperparameters)
    defaults = scenario.defaults
    if algorithm.is_tabular and defaults is not None:
        hyperparameters = {**defaults.tabular(), **hyperparameters}
    episodes = (
        default_episodes(algorithm, defaults.episodes if defaults else 20_000, hyperparameters) if args.episodes is None else args.episodes
    )
    if args.threads is not None:
        if args.threads < 1:
            raise InvalidInput("threads", "must be at least 1")
        if not algorithm.is_tabular:  # the tabular learners run one compiled loop on one core
            hyperparameters["threads"] = args.threads
    callback, bar = _progress_bar(episodes, f"{algorithm.value}/{reward.value}")
    try:
        window = _departure_window(scenario, args.departure_window)
        result = train(scenario.world, algorithm, reward, episodes, args.seed, hyperparameters, callback, args.device, store, window)
    finally:
        bar.close()
    save_policy(result.policy, args.out)
    if args.checkpoint is not None:
        args.checkpoint.unlink(missing_ok=True)  # the run finished: its policy replaces the checkpoint
    print(
        json.dumps(
            {
                "algorithm": algorithm.value,
                "reward": reward.value,
                "episodes": episodes,
                "seed": args.seed,
                "step_length": scenario.vessel.step_length,
                "max_steps": scenario.world.max_steps,
                "goal_radius": scenario.world.radius,
                "defaults": None if defaults is None else defaults.to_dict(),
                "hyperparameters": result.policy.meta.get("hyperparameters", hyperparameters),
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
    from app.domain.algorithms.policy import load_policy
    from app.domain.experiments import load_scenario

    scenario = load_scenario(args.scenario)
    policy = load_policy(args.policy)
    _check_policy(policy, scenario)
    paths = _routes(scenario, policy, _starts(scenario, args), departure=_departure(scenario, args.departure))
    _emit(paths, args.format, scenario, policy.meta.get("algorithm"), "timed", _provenance(args, scenario))  # effort_ratio's reference
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from app.domain.experiments import load_scenario

    scenario = _with_goal(load_scenario(args.scenario), args)
    from app.domain.algorithms.strategies import ALL, Strategy, plan_all, plan_routes

    arrive_by = None if args.arrive_by is None else _time_arg(scenario, args.arrive_by, "arrive_by", in_data=False)
    if args.strategy == ALL:  # one timed search for the three
        if arrive_by is not None:
            raise InvalidInput("arrive_by", "needs strategy timed (the time-dependent search meets the deadline)")
        every = plan_all(scenario.world, _starts(scenario, args), _departure(scenario, args.departure))
        _emit([p for paths in every.values() for p in paths], args.format, scenario, "planner", ALL, _provenance(args, scenario))
        return 0
    strategy = Strategy.parse(args.strategy)
    paths = plan_routes(scenario.world, _starts(scenario, args), strategy, _departure(scenario, args.departure), arrive_by=arrive_by)
    _emit(paths, args.format, scenario, "planner", strategy.value, _provenance(args, scenario))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from app.domain.algorithms.policy import load_policy
    from app.domain.experiments import load_scenario, perturb_vortex

    scenario = perturb_vortex(load_scenario(args.scenario), args.move_vortex, args.percent)
    policy = load_policy(args.policy)
    _check_policy(policy, scenario)
    paths = _routes(scenario, policy, _starts(scenario, args), departure=_departure(scenario, args.departure))
    _emit(paths, args.format, scenario, policy.meta.get("algorithm"), "timed", _provenance(args, scenario))  # effort_ratio's reference
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from app.domain.algorithms.training import Algorithm
    from app.domain.experiment_run import run_experiment
    from app.domain.experiments import load_scenario, perturb_vortex
    from app.domain.fields.lamb import LambField
    from app.domain.navigation.rewards import Reward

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
    p.add_argument("--format", choices=ROUTE_FORMATS, help="print the routes as json, geojson, gpx or rtz (gpx, rtz: geographic fields only; rtz: one route)")
    p.add_argument("--json", dest="format", action="store_const", const="json", help="alias of --format json")


def _add_points(p: argparse.ArgumentParser, goal: bool) -> None:
    """``--start`` / ``--start-xy`` (and for ``plan`` ``--goal`` / ``--goal-xy``): lon,lat on geographic fields."""
    names = ("start", "goal") if goal else ("start",)
    for name in names:
        many = name == "start"
        action = "append" if many else "store"
        again = " (repeatable)" if many else ""
        p.add_argument(
            f"--{name}",
            type=_point_arg,
            action=action,
            metavar="LON,LAT",
            help=f"{name} in degrees on a geographic field, X,Y m on a metric one{again}",
        )
        p.add_argument(
            f"--{name}-xy", dest=f"{name}_xy", type=_point_arg, action=action, metavar="X,Y", help=f"{name} in frame metres{again}"
        )


def register(sub: Any) -> None:
    algorithms = list(ALGORITHMS)
    rewards = list(REWARDS)

    p = sub.add_parser("train", help="train a policy on a scenario")
    p.add_argument("scenario", type=Path)
    p.add_argument("--algorithm", required=True, help=f"one of {', '.join(algorithms)}")
    p.add_argument("--reward", default="energy", help=f"one of {', '.join(rewards)}")
    p.add_argument(
        "--episodes",
        type=int,
        help="default: 20,000 on analytic fields, more on large gridded ones, times time_bins for a tabular learner (see docs)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="torch device for dqn / dueling_dqn / pqn (cpu, cuda, auto)")
    p.add_argument(
        "--hyperparameters",
        metavar="JSON",
        help='overrides of the learner\'s defaults, e.g. \'{"grid_x": 70, "grid_y": 70}\' (tabular) or \'{"num_envs": 64}\' (dqn)',
    )
    p.add_argument("--threads", type=int, help="torch threads for dqn / dueling_dqn / pqn (default: one per core)")
    p.add_argument(
        "--checkpoint",
        type=Path,
        metavar="FILE",
        help="dqn / dueling_dqn / pqn: save the run here every checkpoint_every_s seconds and on SIGTERM; resume from it if it exists",
    )
    p.add_argument(
        "--departure-window",
        metavar="START,END",
        help="episodes depart at random times in it (ISO on geographic fields, seconds on metric ones); default the field's first time",
    )
    p.add_argument("--out", type=Path, required=True, help="policy file to write (.npz)")
    p.set_defaults(handler=cmd_train)

    for name, handler, helptext in (
        ("route", cmd_route, "routes of a trained policy"),
        ("evaluate", cmd_evaluate, "zero-shot routes on a perturbed field"),
    ):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("policy", type=Path)
        p.add_argument("--scenario", type=Path, required=True)
        _add_points(p, goal=False)
        p.add_argument(
            "--departure", help="ISO time (geographic fields) or seconds (metric); default the scenario's, else the field's first time"
        )
        _add_format(p)
        if name == "evaluate":
            p.add_argument("--move-vortex", type=int, required=True, help="vortex number (1-based)")
            p.add_argument("--percent", type=float, required=True)
        p.set_defaults(handler=handler)

    p = sub.add_parser("plan", help="full-knowledge minimum-effort routes")
    p.add_argument("scenario", type=Path)
    _add_points(p, goal=True)
    p.add_argument(
        "--departure", help="ISO time (geographic fields) or seconds (metric); default the scenario's, else the field's first time"
    )
    p.add_argument(
        "--strategy",
        default="timed",
        help="timed (time-dependent planner, default), static (plan on the departure snapshot), replan (daily), or all (the three, one timed search)",
    )
    p.add_argument(
        "--arrive-by",
        help="arrive no later than this (ISO time or seconds, like --departure): the least-effort route that meets it (strategy timed)",
    )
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
