"""Write the README's pictures of the viewer: docs/img/viewer.png (2-D) and docs/img/viewer-3d.png.

Runs everything for real: ``flowroute serve`` on a temp SQLite file, the real CMEMS file of the
Exp 5 analogue (``scenarios/exp5-santos.json``: GLORYS12V1 surface currents off south-east Brazil)
uploaded as a NetCDF field, a batch of Q-learning with the energy reward (``--seeds``) trained
over HTTP from the scenario's goal, the viewer, and the Debian Chromium (software WebGL).
Every drawn route arrives (the script checks) before the pictures are taken.
Usage: ``python scripts/screenshot_viewer.py [--episodes N] [--seeds N] [--out-dir docs/img]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from frontend.app import start_viewer

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the test sandbox lives in tests/, which is not installed
from tests.integration.sandbox import Sandbox, close_toast, launch_chromium, open_viewer, wait_for  # noqa: E402

SCENARIO = REPO / "scenarios" / "exp5-santos.json"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20000, help="training episodes per job (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=2, help="seeds (default: %(default)s)")
    parser.add_argument("--out-dir", type=Path, default=REPO / "docs" / "img")
    args = parser.parse_args()

    spec = json.loads(SCENARIO.read_text())
    netcdf = (SCENARIO.parent / spec["field"]["netcdf"]).resolve()
    t0 = time.monotonic()
    sandbox = Sandbox()
    try:
        form = {"source": "netcdf", "name": spec["name"], "bbox": ",".join(map(str, spec["field"]["bbox"])), "time": spec["field"]["time"]}
        response = sandbox.http.post("/v1/fields", files={"file": (netcdf.name, netcdf.read_bytes(), "application/x-netcdf")}, data=form)
        response.raise_for_status()
        field = response.json()
        batch = {"algorithms": ["qlearning"], "rewards": ["energy"], "seeds": args.seeds, "episodes": args.episodes}
        jobs = sandbox.train_batch(field["id"], {"goal": spec["goal"]}, batch, timeout=1800)
        print(f"trained {len(jobs)} jobs in {time.monotonic() - t0:.0f} s")
        handle = start_viewer(sandbox.url, "127.0.0.1", 0)
        try:
            with sync_playwright() as p:
                browser = launch_chromium(p)
                page = open_viewer(browser, handle.url, timeout_ms=180_000)  # a real field's first scene is large
                state = handle.viewer.state
                wait_for(lambda: len(state.selected_jobs()) == len(jobs), 120, "the batch")
                # An uploaded file carries no default starts: route from the scenario's four.
                with handle.viewer.lock:
                    state.clear_starts()
                for x, y in spec["starts"]:
                    handle.viewer.add_start(float(x), float(y))
                wait_for(lambda: len(state.planner_routes) == len(spec["starts"]), 120, "the planner's routes")
                missed = [p["reason"] for paths in state.routes.values() for p in paths if not p["reached"]]
                if missed:
                    raise SystemExit(f"not every route arrives ({missed}); train longer (--episodes)")
                page.wait_for_timeout(2500)  # let the fade-in and the settle frames finish
                close_toast(page, 15_000)  # on a busy machine it comes late
                args.out_dir.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.out_dir / "viewer.png"), timeout=180_000)
                page.get_by_role("combobox", name="View", exact=True).click(force=True)
                page.get_by_role("option", name="3-D perspective").click()
                wait_for(lambda: handle.viewer.scene.is_3d, 30, "the 3-D view")
                page.wait_for_timeout(3500)
                page.screenshot(path=str(args.out_dir / "viewer-3d.png"), timeout=180_000)
                browser.close()
        finally:
            handle.stop()
    finally:
        sandbox.close()
    print(f"wrote {args.out_dir}/viewer.png and viewer-3d.png in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
