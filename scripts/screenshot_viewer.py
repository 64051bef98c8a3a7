"""Write docs/img/viewer.png: the viewer on the paper's Exp 2 (three islands), trained routes and the planner's.

Runs everything for real: ``flowroute serve`` on a temp SQLite file, a batch of Q-learning with
the energy and the lan reward (``--seeds`` each) trained over HTTP, the viewer, and the Debian Chromium (software WebGL).
Usage: ``python scripts/screenshot_viewer.py [--episodes N] [--out docs/img/viewer.png]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from frontend.app import start_viewer
from frontend.sandbox import Sandbox, launch_chromium, open_viewer, wait_for, world_to_pixel

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20000, help="training episodes per job (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=1, help="seeds per reward (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "img" / "viewer.png")
    args = parser.parse_args()

    t0 = time.monotonic()
    sandbox = Sandbox()
    try:
        field, spec = sandbox.create_field(REPO / "scenarios" / "paper-exp2.json")
        batch = {"algorithms": ["qlearning"], "rewards": ["energy", "lan"], "seeds": args.seeds, "episodes": args.episodes}
        jobs = sandbox.train_batch(field["id"], spec, batch, timeout=1800)
        print(f"trained {len(jobs)} jobs in {time.monotonic() - t0:.0f} s")
        handle = start_viewer(sandbox.url, "127.0.0.1", 0)
        try:
            with sync_playwright() as p:
                browser = launch_chromium(p)
                page = open_viewer(browser, handle.url)
                viewer = handle.viewer
                client = wait_for(lambda: next(iter(handle.server.get_clients().values()), None), 30, "the browser")
                # The batch entry: every seed of both rewards, the learning curves with seed bands.
                wait_for(lambda: len(viewer._selected_jobs()) == len(jobs) and len(viewer.routes) == len(jobs), 60, "the batch's routes")
                page.wait_for_timeout(1000)
                page.mouse.click(*world_to_pixel(client.camera, (*viewer.frame.to_scene([(60.0, 15.0)])[0], 0.0)))
                wait_for(lambda: all(len(r) == 5 for r in viewer.routes.values()), 60, "the clicked routes")
                page.wait_for_timeout(2500)  # let the fade-in and the settle frames finish
                args.out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.out))
                browser.close()
        finally:
            handle.stop()
    finally:
        sandbox.close()
    print(f"wrote {args.out} in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
