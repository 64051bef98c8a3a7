"""Effort on the native grid (issue 17 s5): reported ``timed`` effort vs an independent re-integration.

    python bench/native_effort.py [--speeds 0.5 2.0] [--starts 3]

On ../shared/data's GLORYS file (a box off the 1/12 degree grid, two days of daily snapshots), the
``flowroute plan --strategy timed`` route from each start, and its effort re-integrated on the file's
own lon/lat grid by ``tests/unit/test_native_effort.native_effort`` (xarray + scipy bilinear + pyproj
geodesics, none of the product's field code). Target: within 1 % at 0.5 and 2 m/s.
``native_effort_rows`` is what ``bench_launch`` calls for its table.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from app.cli import main as cli
from tests.unit.test_native_effort import GLORYS, START, native_effort, scenario

STARTS = [START, [-45.5, -27.6], [-46.5, -26.0]]


def native_effort_rows(speeds: tuple[float, ...] = (0.5, 2.0), starts: list[list[float]] = STARTS) -> list[dict[str, Any]]:
    """One row per (speed, start): reported effort, native re-integration, their relative difference (%)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for speed in speeds:
            path = Path(tmp) / f"native-{speed}.json"
            path.write_text(json.dumps(scenario(speed, starts)))
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                if cli(["plan", str(path), "--strategy", "timed", "--json"]) != 0:
                    raise RuntimeError(f"flowroute plan failed at {speed} m/s")
            for route in json.loads(out.getvalue())["paths"]:
                native, _ = native_effort(route, speed) if route["reached"] else (float("nan"), 0.0)
                rows.append(
                    {
                        "speed": speed,
                        "start": route["start_lonlat"],
                        "reached": route["reached"],
                        "effort": route["effort"],
                        "native": native,
                        "diff_pct": 100 * (route["effort"] / native - 1),
                    }
                )
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speeds", nargs="+", type=float, default=[0.5, 2.0])
    parser.add_argument("--starts", type=int, default=len(STARTS))
    args = parser.parse_args()
    if not GLORYS.is_file():
        print(f"needs {GLORYS}")
        return 2
    rows = native_effort_rows(tuple(args.speeds), STARTS[: args.starts])
    print(f"{'speed m/s':>9} {'start lon, lat':>18} {'reported':>12} {'native':>12} {'diff %':>7}")
    for r in rows:
        print(f"{r['speed']:9.2f} {r['start']!s:>18} {r['effort']:12.1f} {r['native']:12.1f} {r['diff_pct']:7.3f}")
    ok = all(abs(r["diff_pct"]) <= 1.0 for r in rows if r["reached"])
    print("target: reported effort within 1 % of the native re-integration:", "met" if ok else "NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
