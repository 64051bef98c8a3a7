"""Compile the numba kernels once, into their on-disk cache, before the test suite starts.

A fresh clone has no cache: without this, the suite's first minutes compile the same kernels in
several processes at once (two pytest workers, each test's server, its Ray workers, CLI
subprocesses). ``test.sh`` runs this beside mypy, on the core mypy leaves idle. Every command here
is the real CLI on small problems: metric and geographic fields, one and several times, each
planner strategy, each learner, a route and a departure sweep; a failure here fails the run.

    python scripts/warm_kernels.py
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from app.cli import main  # noqa: E402  (after the path: the script runs from any folder)

LAMB = {
    "name": "warm-lamb",
    "bounds": {"x_min": 0, "x_max": 60, "y_min": 0, "y_max": 40},
    "vortices": [{"x": 30, "y": 10, "delta": 8, "gamma": 150, "drift": [0.0, 0.5]}],
    "obstacles": [[[25, 25], [35, 25], [35, 32], [25, 32]]],
    "goal": [55, 20],
    "starts": [[5, 20]],
    "vessel": {"speed": 1.0, "step_length": 3.0},
    "max_steps": 60,
}


def write_currents(path: Path) -> None:
    """A small CMEMS-structured file: three hourly snapshots on the 1/12 degree grid, a land corner."""
    lon = np.round(np.arange(-46.0, -44.0 + 1e-9, 1 / 12), 6)
    lat = np.round(np.arange(-28.0, -26.5 + 1e-9, 1 / 12), 6)
    glon, glat = np.meshgrid(lon, lat)
    u = np.stack([0.3 + 0.05 * (glon + 45) + 0.01 * k for k in range(3)])[:, None]
    v = np.stack([-0.2 + 0.08 * (glat + 27) for _ in range(3)])[:, None]
    land = (glon < -45.8) & (glat > -26.8)
    u[:, :, land] = np.nan
    v[:, :, land] = np.nan
    times = np.array(["2024-03-01T10:00", "2024-03-01T11:00", "2024-03-01T12:00"], dtype="datetime64[ns]")
    dims = ("time", "depth", "latitude", "longitude")
    xr.Dataset(
        {"uo": (dims, u.astype("float32")), "vo": (dims, v.astype("float32"))},
        coords={"time": times, "depth": [0.494025], "latitude": lat.astype("float32"), "longitude": lon.astype("float32")},
    ).to_netcdf(path)


def run(*argv: str) -> None:
    started = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
        code = main(list(argv))
    if code != 0:
        raise SystemExit(f"warm_kernels: `flowroute {' '.join(argv)}` exited {code}: {err.getvalue()[-2000:]}")
    print(f"{time.perf_counter() - started:6.1f} s  flowroute {' '.join(a for a in argv if not a.startswith('/'))}", flush=True)


def main_() -> None:
    with tempfile.TemporaryDirectory(prefix="flowroute-warm-") as tmp:
        folder = Path(tmp)
        lamb = folder / "lamb.json"
        lamb.write_text(json.dumps(LAMB))
        write_currents(folder / "currents.nc")
        geo = folder / "geo.json"
        geo.write_text(
            json.dumps(
                {
                    "name": "warm-geo",
                    "field": {"netcdf": "currents.nc", "bbox": [-46.0, -28.0, -44.0, -26.5], "time": ["2024-03-01T10:00Z", "2024-03-01T12:00Z"]},
                    "vessel": {"speed": 1.0},
                    "goal_lonlat": [-44.3, -26.8],
                    "starts_lonlat": [[-45.6, -27.7]],
                }
            )
        )
        run("plan", str(ROOT / "scenarios/paper-exp1.json"), "--strategy", "static", "--json")
        for scenario in (lamb, geo):
            run("plan", str(scenario), "--strategy", "all", "--json")
            run("plan", str(scenario), "--json", "--arrive-by", "3600" if scenario == lamb else "2024-03-01T12:00Z")
            for algorithm, episodes in (("qlearning", "30"), ("sarsa", "30"), ("dqn", "3"), ("dueling_dqn", "3"), ("pqn", "3")):
                policy = folder / f"{scenario.stem}-{algorithm}.npz"
                run("train", str(scenario), "--algorithm", algorithm, "--episodes", episodes, "--out", str(policy))
                run("route", str(policy), "--scenario", str(scenario), "--json")
        run("departures", str(lamb), "--window", "0,20", "--every", "10", "--workers", "1", "--json")
        run("departures", str(geo), "--window", "2024-03-01T10:00Z,2024-03-01T11:00Z", "--every", "PT30M", "--workers", "1", "--json")


if __name__ == "__main__":
    main_()
