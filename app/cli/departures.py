"""``flowroute departures``: the best departure in a window, planned in parallel on a pool of processes."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from app.domain.errors import InvalidInput


def _window(scenario: Any, text: str) -> tuple[float, float]:
    """``--window START,END``: ISO on geographic fields, seconds on metric ones."""
    from app.cli.navigation import _time_arg

    parts = text.split(",")
    if len(parts) != 2:
        raise InvalidInput("window", f"must be START,END, got {text!r}")
    lo, hi = (_time_arg(scenario, part.strip(), "window") for part in parts)
    if hi < lo:
        raise InvalidInput("window", "must be START,END with START <= END")
    return lo, hi


def _arrive_by(scenario: Any, text: str | None) -> float | None:
    """``--arrive-by T`` (a time as ``--departure``; it may lie after the data, where the flow is held)."""
    if text is None:
        return None
    from app.domain.experiments import parse_departure
    from app.domain.fields.base import is_geographic_flow

    is_geo = is_geographic_flow(scenario.flow)
    try:
        return parse_departure(text if is_geo else float(text), scenario.flow, "arrive_by", in_data=False)
    except ValueError:
        raise InvalidInput("arrive_by", f"must be a number of seconds on a metric field, got {text!r}") from None


def _table(answer: dict[str, Any]) -> None:
    print(f"{'start':>24} {'departure':>22} {'reached':>7} {'effort':>10} {'time s':>9} {'max v_tw':>8}")
    best = {id(b) for b in answer["best"] if b is not None}
    for d in answer["departures"]:
        start = d.get("start_lonlat") or d["start"]
        mark = " best" if id(d) in best else ""
        print(
            f"{start!s:>24} {d['departure']!s:>22} {d['reached']!s:>7} {d['effort']:>10.2f} {d['time']:>9.0f} "
            f"{d['max_through_water_speed']:>8.3f}{mark}"
        )


def cmd_departures(args: argparse.Namespace) -> int:
    from app.cli.navigation import _provenance, _starts, _with_goal
    from app.domain.algorithms.departures import check_sweep, parse_every, run_pool, run_sequential, sweep_answer
    from app.domain.algorithms.timed import TimedPlanner
    from app.domain.experiments import load_scenario

    scenario = _with_goal(load_scenario(args.scenario), args)
    starts = _starts(scenario, args)
    if args.workers is not None and args.workers < 1:
        raise InvalidInput("workers", "must be at least 1")
    every = parse_every(args.every)
    planner = TimedPlanner(scenario.world)  # the lattice, built once for every departure and worker
    request = check_sweep(planner, starts, _window(scenario, args.window), every, _arrive_by(scenario, args.arrive_by))
    print(f"departures: {len(request.departures)} x {len(starts)} starts", file=sys.stderr)
    routes = run_sequential(planner, request) if args.workers == 1 else run_pool(planner, request, args.workers)
    answer = sweep_answer(routes, request, planner)
    if args.json:  # the API's answer: units, the sweep, provenance
        from app.domain.routes.route import UNITS

        print(json.dumps({"units": UNITS, **answer, "provenance": _provenance(args, scenario)}, allow_nan=False))
    else:
        _table(answer)
    return 0


def register(sub: Any) -> None:
    from app.cli.navigation import _add_points

    p = sub.add_parser("departures", help="the best departure in a window: the planner's route at each departure, in parallel")
    p.add_argument("scenario", type=Path)
    p.add_argument("--window", required=True, metavar="START,END", help="departures from START to END (ISO on geographic fields, s on metric ones)")
    p.add_argument("--every", required=True, metavar="STEP", help="step between departures: an ISO-8601 duration (PT6H, P1D) or seconds")
    p.add_argument("--arrive-by", metavar="T", help="deadline: each route the least effort that arrives by T; 'latest' lists the last departure that does")
    _add_points(p, goal=True)
    p.add_argument("--workers", type=int, help="processes planning departures at once (default: one per core; 1: in this process)")
    p.add_argument("--json", action="store_true", help='print {"units": {...}, "departures": [...], "best": [...], "latest": [...], "provenance": {...}}')
    p.set_defaults(handler=cmd_departures)
