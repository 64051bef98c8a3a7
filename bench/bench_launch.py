"""Launch decisions (issue 17): the departure sweep's time, the through-water cap, native-grid effort, arrive-by.

    nice python bench/bench_launch.py                  # 11 departures x 3 starts, every table (a few minutes on 2 cores)
    python bench/bench_launch.py --departures 3 --skip-glorys    # a quick look

The field is a synthetic 30-day, 1/4-degree, 10 x 10 degree box written as a CMEMS file (daily
uo/vo, the structure of ``subset()``; tests/unit/currents_files.py) with drifting eddies up to
about 0.6 m/s, imported by the product like any NetCDF scenario. Measures:

- the sweep (``flowroute departures``' code): one departure (3 starts, lattice built) against the
  whole window sequentially and on a pool of processes (target: at most 4x one departure on 2 cores),
  and one departure with the planner's edge-effort cache off (``effort_cache_bytes=0``: every edge's
  integral computed directly, as before the cache);
- the cap: the largest through-water speed any route needs, against ``max_through_water``;
- effort against an independent re-integration on the file's native grid (tests/unit/test_native_effort.py),
  on this field's routes and on ../shared/data's GLORYS file (bench/native_effort.py, 0.5 and 2 m/s);
- arrive-by: each start's best departure with and without the deadline.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: app and tests' file writers
from app.domain.algorithms.departures import check_sweep, run_pool, run_sequential, sweep_answer
from app.domain.algorithms.timed import TimedConfig, TimedPlanner
from app.domain.experiments import load_scenario
from tests.unit import currents_files
from tests.unit.test_native_effort import native_effort

DAY = 86_400.0
BBOX = [-50.0, -35.0, -40.0, -25.0]
FIRST = "2024-01-01T12:00:00Z"
SPEED, CAP = 1.0, 1.4
GOAL = [-41.5, -26.5]
STARTS = [[-49.0, -34.0], [-48.5, -27.0], [-42.0, -34.0]]


def eddies(seed: int = 0) -> Any:
    """``truth(lon, lat, level, step)`` of drifting Gaussian eddies (degrees, one step a day), for ``write_currents``."""
    rng = np.random.default_rng(seed)
    centres = np.column_stack([rng.uniform(-49, -41, 12), rng.uniform(-34, -26, 12)])
    drift = rng.normal(0.0, 0.05, (12, 2)) * DAY / 111e3  # degrees a day
    radius = rng.uniform(60e3, 150e3, 12)
    strength = rng.choice([-1.0, 1.0], 12) * rng.uniform(0.3, 0.6, 12)

    def truth(lon: np.ndarray, lat: np.ndarray, level: int = 0, step: int = 0) -> tuple[np.ndarray, np.ndarray]:
        u = np.zeros(np.shape(lon))
        v = np.zeros(np.shape(lon))
        for c, dr, r, s in zip(centres, drift, radius, strength, strict=True):
            cx, cy = c + dr * step
            dx = (np.asarray(lon) - cx) * 111e3 * np.cos(np.radians(np.asarray(lat)))
            dy = (np.asarray(lat) - cy) * 111e3
            g = s * np.exp(-(dx * dx + dy * dy) / (2 * r * r)) * np.exp(0.5)
            u -= g * dy / r
            v += g * dx / r
        return u, v

    return truth


def write_field(folder: Path, days: int = 30) -> Path:
    """The CMEMS-structured file: 1/4 degree over ``BBOX``, ``days`` daily snapshots, one depth level."""
    currents_files.STEP = 0.25
    currents_files.truth = eddies()
    times = tuple(str(np.datetime64("2024-01-01T12:00") + np.timedelta64(d, "D")) for d in range(days))
    return currents_files.write_currents(folder / "eddies-30d.nc", (BBOX[0], BBOX[2]), (BBOX[1], BBOX[3]), times=times, depths=(0.494025,))


def scenario_file(folder: Path, nc: Path, days: int) -> Path:
    last = str(np.datetime64("2024-01-01T12:00") + np.timedelta64(days - 1, "D")) + ":00Z"
    spec = {
        "name": "eddies-30d",
        "field": {"netcdf": str(nc), "bbox": BBOX, "time": [FIRST, last]},
        "vessel": {"speed": SPEED, "max_through_water": CAP},
        "goal_lonlat": GOAL,
        "starts_lonlat": STARTS,
    }
    path = folder / "eddies-30d.json"
    path.write_text(json.dumps(spec))
    return path


def timed(work: Any) -> tuple[Any, float, float]:
    """(answer, wall s, CPU s of this process and of its finished children): the CPU seconds hold on a loaded machine."""
    start = time.perf_counter()
    cpu = time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
    out = work()
    return out, time.perf_counter() - start, time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--departures", type=int, default=11, help="departures in the window, one a day from the data's first time")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--rounds", type=int, default=3, help="rounds of (one departure, the sweep on the pool) back to back: the ratio is their median"
    )
    parser.add_argument("--days", type=int, default=30)
    parser.add_argument("--skip-glorys", action="store_true", help="skip the native-grid rows on ../shared/data's GLORYS file")
    parser.add_argument(
        "--skip-direct-sweep",
        action="store_true",
        help="skip re-planning the window sequentially without the effort cache (the routes' check)",
    )
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-launch-"))
    nc = write_field(folder, args.days)
    scenario = load_scenario(scenario_file(folder, nc, args.days))
    world = scenario.world
    t0 = world.start_time
    window = (t0, t0 + (args.departures - 1) * DAY)
    deadline = t0 + 14 * DAY

    warm = TimedPlanner(world)
    warm.route(scenario.starts[0], t0)  # compile (or load numba's cache) before any timing

    def one(config: TimedConfig | None = None) -> Any:
        planner = TimedPlanner(world, config)
        return run_sequential(planner, check_sweep(planner, scenario.starts, (t0, t0), DAY))

    load_before = os.getloadavg()[0]
    direct = TimedConfig(effort_cache_bytes=0)
    _, direct_s, direct_cpu = timed(lambda: one(direct))
    planner = TimedPlanner(world)
    request = check_sweep(planner, scenario.starts, window, DAY)
    routes, seq_s, seq_cpu = timed(lambda: run_sequential(TimedPlanner(world), request))
    # The shared machine's speed moves by tens of percent within a minute: each round times one departure and
    # the sweep back to back, and the target reads the median of the rounds' ratios.
    rounds = []
    for _ in range(args.rounds):
        _, r_one_s, r_one_cpu = timed(one)
        par_routes, r_par_s, r_par_cpu = timed(lambda: run_pool(TimedPlanner(world), request, args.workers))
        rounds.append((r_par_s / r_one_s, r_one_s, r_one_cpu, r_par_s, r_par_cpu))
    ratio, one_s, one_cpu, par_s, par_cpu = sorted(rounds)[len(rounds) // 2]
    seq_ratio = seq_s / min(r[1] for r in rounds)
    _, again_direct_s, again_direct_cpu = timed(lambda: one(direct))
    direct_s, direct_cpu = min(direct_s, again_direct_s), min(direct_cpu, again_direct_cpu)
    load_after = os.getloadavg()[0]
    same = all(a.effort == b.effort for ra, rb in zip(routes, par_routes, strict=True) for a, b in zip(ra, rb, strict=True))
    direct_routes, direct_seq_s, direct_seq_cpu = (None, 0.0, 0.0)
    if not args.skip_direct_sweep:
        direct_routes, direct_seq_s, direct_seq_cpu = timed(lambda: run_sequential(TimedPlanner(world, direct), request))
    answer = sweep_answer(par_routes, request, planner)
    by = check_sweep(planner, scenario.starts, window, DAY, deadline)
    by_answer = sweep_answer(run_pool(TimedPlanner(world), by, args.workers), by, planner)

    n = len(request.departures) * len(scenario.starts)
    print(
        f"\nField: synthetic eddies, {args.days} daily snapshots, 1/4 degree, 10 x 10 degrees ({nc.stat().st_size / 1e6:.1f} MB CMEMS file);"
    )
    print(
        f"vessel {SPEED} m/s, max_through_water {CAP} m/s; {os.cpu_count()} cores, load average {load_before:.1f} before "
        f"the sweeps and {load_after:.1f} after (a shared machine: CPU seconds hold better than wall seconds)\n"
    )
    print("| sweep | routes | seconds | x one departure | CPU s (all processes) | x one departure's CPU | target |")
    print("|---|---|---|---|---|---|---|")
    print(
        f"| one departure ({len(scenario.starts)} starts, lattice built; the median round's) | {len(scenario.starts)} "
        f"| {one_s:.1f} | 1.0 | {one_cpu:.1f} | 1.0 | |"
    )
    print(
        f"| one departure, edge efforts computed directly (no cache; the faster of two) | {len(scenario.starts)} "
        f"| {direct_s:.1f} | {direct_s / one_s:.2f} | {direct_cpu:.1f} | {direct_cpu / one_cpu:.2f} | |"
    )
    print(
        f"| {len(request.departures)} departures, sequential (against the fastest round's one departure) | {n} | {seq_s:.1f} "
        f"| {seq_ratio:.2f} | {seq_cpu:.1f} | {seq_cpu / min(r[2] for r in rounds):.2f} | |"
    )
    if direct_routes is not None:
        print(
            f"| {len(request.departures)} departures, sequential, edge efforts computed directly | {n} | {direct_seq_s:.1f} "
            f"| {direct_seq_s / one_s:.2f} | {direct_seq_cpu:.1f} | {direct_seq_cpu / one_cpu:.2f} | |"
        )
    ok = "met" if ratio <= 4 else "MISSED"
    print(
        f"| {len(request.departures)} departures, {args.workers} processes (the median of {len(rounds)} rounds) | {n} | {par_s:.1f} "
        f"| {ratio:.2f} | {par_cpu:.1f} | {par_cpu / args.workers / one_cpu:.2f} per process | <= 4 ({ok}) |"
    )
    print("\nRounds (one departure s, the sweep s, ratio): " + "; ".join(f"{r[1]:.1f}, {r[3]:.1f}, {r[0]:.2f}" for r in rounds))
    print(f"\nParallel routes identical to sequential: {same}")
    if direct_routes is not None:
        pairs = [(a, b) for ra, rb in zip(routes, direct_routes, strict=True) for a, b in zip(ra, rb, strict=True)]
        points = all(np.array_equal(a.points, b.points) for a, b in pairs)
        worst = max(abs(a.effort / b.effort - 1) for a, b in pairs if b.reached)
        print(f"Routes identical to the sweep without the effort cache: {points} (efforts within {worst:.1e} relative)")
    print()

    entries = answer["departures"]
    reached = [e for e in entries if e["reached"]]
    need = max((e["max_through_water_speed"] for e in reached), default=0.0)
    print("| cap | routes reached | largest through-water speed needed | within the cap |")
    print("|---|---|---|---|")
    print(f"| {CAP} m/s | {len(reached)} / {len(entries)} | {need:.3f} m/s | {need <= CAP + 1e-9} |\n")

    errors = []
    for e in reached:
        native, _ = native_effort(e, SPEED, nc)
        errors.append(e["effort"] / native - 1)
    err = np.abs(np.asarray(errors))
    print("| effort vs native-grid re-integration | routes | mean abs error | max abs error | target |")
    print("|---|---|---|---|---|")
    if len(err):
        print(f"| timed routes | {len(err)} | {err.mean():.3%} | {err.max():.3%} | <= 1 % ({'met' if err.max() <= 0.01 else 'MISSED'}) |\n")

    if not args.skip_glorys:
        from native_effort import native_effort_rows  # beside this file, as bench_abuse imports bench_service

        print("| GLORYS (shared file), timed route | speed m/s | reported effort | native re-integration | diff |")
        print("|---|---|---|---|---|")
        for row in native_effort_rows():
            print(f"| {row['start']} | {row['speed']} | {row['effort']:.4g} | {row['native']:.4g} | {row['diff_pct']:+.3f} % |")
        print()

    print(
        f"| start | best departure | effort | arrival | best arriving by {by.arrive_by and _iso(by.arrive_by)} | effort | arrival | latest departure |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for i, start in enumerate(STARTS):
        b, c, latest = answer["best"][i], by_answer["best"][i], by_answer["latest"][i]
        cells = [f"{b['departure']} | {b['effort']:.4g} | {b['arrival']}" if b else "- | - | -"]
        cells.append(f"{c['departure']} | {c['effort']:.4g} | {c['arrival']}" if c else "- | - | -")
        print(f"| {start} | {cells[0]} | {cells[1]} | {latest['departure'] if latest else '-'} |")


def _iso(seconds: float) -> str:
    from app.domain.navigation.paths import format_time

    return str(format_time(seconds, True))


if __name__ == "__main__":
    main()
