"""Basin scale (issue 13): the whole GLORYS file with the defaults, the planner and the learners.

    python bench/bench_basin.py [--algorithms qlearning sarsa] [--episodes N] [--dqn-episodes N] [--json FILE]

Region: the whole extent of ``../shared/data``'s GLORYS12V1 file, lon -70..-40, lat -70..-25
(541 x 361 nodes: the Brazil-Malvinas confluence and the Antarctic Circumpolar Current),
2016-09-15T12. Goal off the Rio de la Plata; four open-water starts spread over the box.
Everything else is the defaults (``app.domain.navigation.defaults``): the step follows the
data's resolution, and max_steps, the tabular grid and the episode budget follow from it.

Prints: import and start-up times, the chosen defaults, the planner's lattice, time and memory,
each learner's training time, memory, effort_ratio and arrival per start, and the targets
(best learner: every start reached at effort_ratio <= 1.20, issue 20; planner within SPEC's lattice
rule in <= 30 s; the whole command <= 15 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

T_START = time.perf_counter()
ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "../shared/data/cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"
GOAL = [-54.0, -36.0]
"""Off the Rio de la Plata (its mouth is near -56.5, -35.5), in open water on the shelf edge."""
STARTS = [[-45.0, -28.0], [-60.0, -46.0], [-50.0, -56.0], [-42.0, -62.0]]
"""North-east (Brazil Current), west (Patagonian shelf), south (ACC, Scotia Sea), south-east (Weddell gyre rim)."""
TARGET_WORST = 1.20
"""The best learner's worst effort_ratio over the starts, every value a default (issue 20; 1.30 before)."""
EFFORT_UNIT = 1e6
"""Efforts print in 10^6 m^2/s (kappa = 1, beta = 2)."""


def _rss_mb() -> float:
    """Peak resident memory of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _cli_start_s() -> float:
    """Wall time of ``flowroute plan --help`` in a fresh interpreter (no torch, numba or xarray)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "app.cli", "plan", "--help"], cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - t0


def atlantic_planner() -> dict[str, Any]:
    """The issue's largest box: 70 x 35 degrees at 1/12 degree (a synthetic Gulf Stream jet), 20 km steps, 4 starts."""
    import numpy as np

    from app.domain.algorithms.planner import Planner
    from app.domain.fields.netcdf import regrid
    from app.domain.geo import BBox
    from app.domain.navigation.vessel import Vessel
    from app.domain.navigation.world import World

    box = BBox(-80.0, 20.0, -10.0, 55.0)
    lon = np.arange(box.lon_min, box.lon_max + 1e-9, 1 / 12)
    lat = np.arange(box.lat_min, box.lat_max + 1e-9, 1 / 12)
    # The jet is laid out in the frame's metres on the native lon/lat nodes, then imported like a file's grid.
    gx, gy = (c.reshape(lat.size, lon.size) for c in box.frame.to_xy(np.column_stack([a.ravel() for a in np.meshgrid(lon, lat)])).T)
    axis = 300e3 * np.sin(gx / 1.2e6)  # a meandering jet 100 km wide, 1.5 m/s at its core
    core = 1.5 * np.exp(-(((gy - axis) / 50e3) ** 2))
    slope = 300e3 / 1.2e6 * np.cos(gx / 1.2e6)
    u, v = core / np.sqrt(1 + slope**2), core * slope / np.sqrt(1 + slope**2)
    flow = regrid(lon, lat, u, v, box, max_cells=lon.size * lat.size)
    b = flow.bounds
    world = World(flow, (0.8 * b.x_max, 0.5 * b.y_max), Vessel(step_length=20_000.0))
    starts = np.array([[0.8 * b.x_min, 0.8 * b.y_min], [0.8 * b.x_min, 0.8 * b.y_max], [0.0, 0.0], [0.5 * b.x_max, 0.8 * b.y_min]])
    t0, c0 = time.perf_counter(), time.process_time()
    planner = Planner(world)
    routes = planner.routes(starts)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"planner_s": seconds, "planner_cpu_s": cpu, "lattice": planner.lattice.to_dict(), "reached": sum(r.reached for r in routes), "peak_rss_mb": _rss_mb(),
            "box_km": [b.width / 1000, b.height / 1000]}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algorithms", nargs="+", default=["qlearning", "sarsa"], help="dqn / dueling_dqn are slow at this scale")
    parser.add_argument("--episodes", type=int, help="tabular episodes (default: the data-resolution default)")
    parser.add_argument("--dqn-episodes", type=int, default=2_000, help="episodes for dqn / dueling_dqn")
    parser.add_argument("--hyperparameters", default="{}", help="JSON overrides for the tabular learners, e.g. a grid")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the DQNs")
    parser.add_argument("--atlantic", action="store_true", help="also time the planner on a synthetic 70 x 35 degree box, 20 km steps")
    parser.add_argument("--json", type=Path, help="also write every number to this file")
    args = parser.parse_args(argv)
    if not DATA.is_file():
        print(f"bench_basin: the shared file {DATA} is missing (expected beside the repository)", file=sys.stderr)
        return 1
    cli_s = _cli_start_s()

    t0 = time.perf_counter()
    import numpy as np

    from app.domain.algorithms.planner import Planner
    from app.domain.algorithms.training import Algorithm, train
    from app.domain.experiments import attach_effort_ratios, parse_scenario
    from app.domain.navigation.paths import rollout
    from app.domain.navigation.rewards import Reward

    import_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    doc = {
        "name": "basin",
        "field": {"netcdf": str(DATA), "bbox": [-70.0, -70.0, -40.0, -25.0], "time": "2016-09-15T12:00:00Z", "max_cells": 250_000},
        "goal_lonlat": GOAL,
        "starts_lonlat": STARTS,
    }
    scenario = parse_scenario(doc)
    world = scenario.world
    _ = world.arrays
    world_s = time.perf_counter() - t0
    defaults = scenario.defaults
    assert defaults is not None

    t0, c0 = time.perf_counter(), time.process_time()
    planner = Planner(world)
    planned = planner.routes(scenario.starts)
    planner_s, planner_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    planner_mb = _rss_mb()
    lattice = planner.lattice

    flow = world.flow
    b = flow.bounds
    print("# Basin scale: the whole GLORYS file (lon -70..-40, lat -70..-25), 2016-09-15T12")
    print()
    print(f"- `flowroute plan --help`: {cli_s:.2f} s; domain imports: {import_s:.2f} s; field + world: {world_s:.2f} s")
    print(f"- box {b.width / 1000:.0f} x {b.height / 1000:.0f} km; grid spacing {flow.spacing[0] / 1000:.2f} x {flow.spacing[1] / 1000:.2f} km")  # type: ignore[attr-defined]
    print(
        f"- defaults ({defaults.rule}): step {defaults.step_length / 1000:.2f} km, goal radius {world.radius / 1000:.2f} km, "
        f"max_steps {world.max_steps}, tabular grid {defaults.grid_x} x {defaults.grid_y}, episodes {defaults.episodes}"
    )
    print(
        f"- planner: {planner_s:.1f} s ({planner_cpu_s:.1f} s of CPU) for 4 starts (lattice {lattice.nx} x {lattice.ny}, cell {lattice.cell / 1000:.2f} km = "
        f"{lattice.cell_per_step:.3f} step, {lattice.headings} headings, coarsened: {lattice.coarsened}); peak RSS {planner_mb:.0f} MB"
    )
    print()
    print("| learner | episodes | train s | peak RSS MB | " + " | ".join(f"start ({s[0]:g}, {s[1]:g})" for s in STARTS) + " | reached | mean ratio |")
    print("|---" * (6 + len(STARTS)) + "|")
    print(
        "| planner | - | - | - | "
        + " | ".join(f"{p.effort / EFFORT_UNIT:.3f}" + ("" if p.reached else " (none)") for p in planned)
        + f" | {sum(p.reached for p in planned)}/4 | x1.000 |"
    )
    report: dict[str, Any] = {
        "cli_start_s": cli_s, "import_s": import_s, "world_s": world_s, "planner_s": planner_s, "planner_cpu_s": planner_cpu_s, "planner_peak_rss_mb": planner_mb,
        "defaults": defaults.to_dict(), "max_steps": world.max_steps, "goal_radius": world.radius, "lattice": lattice.to_dict(),
        "planner": [p.to_dict() for p in planned], "runs": [],
    }  # fmt: skip
    overrides = json.loads(args.hyperparameters)
    best: tuple[float, str] = (float("inf"), "-")
    for name in args.algorithms:
        algorithm = Algorithm.parse(name)
        if algorithm.is_tabular:
            episodes = args.episodes or defaults.episodes
            hp: dict[str, Any] = {**defaults.tabular(), **overrides}
        else:
            episodes, hp = args.dqn_episodes, {"threads": args.threads}
        result = train(world, algorithm, Reward.ENERGY, episodes, 0, hp)
        paths = attach_effort_ratios(rollout(world, result.policy, scenario.starts, scenario.departure), planned)
        reached = sum(p.reached for p in paths)
        ratios = [p.effort_ratio for p in paths if p.reached and p.effort_ratio is not None]
        mean = float(np.mean(ratios)) if reached == len(paths) else float("inf")
        worst = max(ratios) if reached == len(paths) else float("inf")
        if worst < best[0]:
            best = (worst, name)
        cells = " | ".join(("-" if p.effort_ratio is None else f"x{p.effort_ratio:.3f}") + ("" if p.reached else " (not reached)") for p in paths)
        mean_text = f"x{mean:.3f}" if np.isfinite(mean) else "-"
        print(f"| {name} | {episodes} | {result.wall_seconds:.1f} | {_rss_mb():.0f} | {cells} | {reached}/4 | {mean_text} |", flush=True)
        report["runs"].append({"algorithm": name, "episodes": episodes, "hyperparameters": hp, "train_s": result.wall_seconds,
                               "paths": [p.to_dict() for p in paths]})  # fmt: skip
    if args.atlantic:
        atlantic = atlantic_planner()
        report["atlantic"] = atlantic
        lat = atlantic["lattice"]
        print()
        print(
            f"- 70 x 35 degree box ({atlantic['box_km'][0]:.0f} x {atlantic['box_km'][1]:.0f} km, synthetic jet), 20 km steps: planner "
            f"{atlantic['planner_s']:.1f} s ({atlantic['planner_cpu_s']:.1f} s of CPU) for 4 starts ({atlantic['reached']}/4 reached), {lat['nodes']} nodes, cell "
            f"{lat['cell_per_step']:.3f} step, coarsened: {lat['coarsened']}; peak RSS {atlantic['peak_rss_mb']:.0f} MB"
        )
    total_s = time.perf_counter() - T_START
    print()
    worst_text = f"x{best[0]:.3f}" if np.isfinite(best[0]) else "- (no learner reached every start)"
    print(f"- best learner: {best[1]}, worst start {worst_text} (target: every start reached at <= {TARGET_WORST:.2f}: {'met' if best[0] <= TARGET_WORST else 'not met'})")
    rule = "met" if not lattice.coarsened and planner_s <= 30 else "not met"
    print(f"- planner: cell {lattice.cell_per_step:.3f} step (<= 0.25), {planner_s:.1f} s (<= 30 s): {rule}")
    print(f"- whole command: {total_s:.0f} s (target <= 900 s on 2 cores; this machine's load varies, see docs)")
    report["total_s"] = total_s
    if args.json:
        args.json.write_text(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
