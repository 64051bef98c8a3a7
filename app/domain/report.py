"""The paper's figures and tables for any scenario, as PNG + Markdown (``flowroute experiment --report``).

Figures (paper numbering): routes of every algorithm over the field for each reward (Fig. 4/6),
learning curves with 95 % confidence bands over seeds (Fig. 5/7), and zero-shot routes on the
field with one vortex moved (Fig. 8/9). ``tables.md`` holds the Table II/III analogue (effort,
time and effort_ratio per start) plus the zero-shot table, and ``index.md`` links everything.

Drawing uses ``matplotlib.figure.Figure`` directly (the Agg canvas, no pyplot): headless, and
no global figure state shared with a server process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from scipy import stats

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.progress import smooth
from app.domain.experiment_run import ExperimentReport, RunSummary
from app.domain.experiments import Scenario, attach_effort_ratios, perturb_vortex
from app.domain.fields.base import FloatArray
from app.domain.fields.lamb import LambField
from app.domain.navigation.paths import PathResult, rollout
from app.domain.navigation.world import World

COLOURS = {"sarsa": "tab:orange", "qlearning": "tab:green", "dqn": "tab:purple", "dueling_dqn": "tab:red", "pqn": "tab:brown"}
PANEL = (5.6, 4.6)  # inches per panel
DPI = 110


@dataclass
class ZeroShot:
    """Frozen policies evaluated on the perturbed field (paper Exp. 3/4): every seed, every start."""

    scenario: Scenario
    vortex: int
    percent: float
    planner: list[PathResult]
    runs: list[RunSummary]


def zero_shot(report: ExperimentReport, vortex: int, percent: float) -> ZeroShot:
    """Move vortex ``vortex`` by ``percent`` % and route the starts with every trained policy, unchanged."""
    moved = perturb_vortex(report.scenario, vortex, percent)
    starts = moved.starts
    planner = Planner(moved.world).routes(starts)
    runs = []
    for run in report.runs:
        paths = [attach_effort_ratios(rollout(moved.world, r.policy, starts, moved.departure), planner) for r in run.results]
        runs.append(RunSummary(run.algorithm, run.reward, run.results, paths))
    return ZeroShot(moved, vortex, percent, planner, runs)


def _draw_field(ax: Axes, world: World, colorbar: bool = True) -> None:
    """Speed colour map, streamlines, obstacles/land raster, goal disc."""
    b = world.bounds
    nx = 160
    ny = max(2, round(nx * b.height / b.width))
    xs = np.linspace(b.x_min, b.x_max, nx)
    ys = np.linspace(b.y_min, b.y_max, ny)
    gx, gy = np.meshgrid(xs, ys)
    uv = world.flow.velocity(np.column_stack([gx.ravel(), gy.ravel()])).reshape(ny, nx, 2)
    speed = np.ma.masked_invalid(np.hypot(uv[..., 0], uv[..., 1]))
    image = ax.imshow(speed, origin="lower", extent=(b.x_min, b.x_max, b.y_min, b.y_max), cmap="Blues", aspect="equal")
    if colorbar and ax.figure is not None:
        ax.figure.colorbar(image, ax=ax, shrink=0.8, label="flow speed [m/s]")
    u, v = np.ma.masked_invalid(uv[..., 0]), np.ma.masked_invalid(uv[..., 1])
    if float(speed.max() or 0.0) > 0:
        ax.streamplot(xs, ys, u, v, color="0.45", linewidth=0.5, density=1.1, arrowsize=0.6)
    obst = world.obstacles
    if obst.blocked.any():
        ny_o, nx_o = obst.blocked.shape
        extent = (obst.x0, obst.x0 + nx_o * obst.cell, obst.y0, obst.y0 + ny_o * obst.cell)
        mask = np.ma.masked_where(~obst.blocked, obst.blocked.astype(float))
        ax.imshow(mask, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.4)
    ax.add_patch(Circle(world.goal, world.radius, fill=False, color="red", linewidth=1.0))
    ax.plot(*world.goal, marker="x", color="red", markersize=9, mew=2, linestyle="none", label="goal")
    ax.set_xlim(b.x_min, b.x_max)
    ax.set_ylim(b.y_min, b.y_max)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")


def _draw_paths(ax: Axes, paths: list[PathResult], label: str, colour: str, width: float, dashed: bool = False) -> None:
    for i, path in enumerate(paths):
        pts = np.asarray(path.points).reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=width, linestyle="--" if dashed else "-", label=label if i == 0 else None)
        ax.plot(*pts[0], marker="o", color="black", markersize=4)


def _draw_routes(ax: Axes, world: World, planner: list[PathResult], runs: list[tuple[str, list[PathResult]]], title: str) -> None:
    _draw_field(ax, world)
    _draw_paths(ax, planner, "planner", "black", 1.4, dashed=True)
    for k, (name, paths) in enumerate(runs):
        # Each later algorithm is drawn thinner, so routes that coincide stay visible.
        _draw_paths(ax, paths, name, COLOURS.get(name, "tab:blue"), 3.2 - 0.6 * k)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.85)


def _grid(n: int, ncols: int) -> tuple[Figure, list[Axes]]:
    ncols = max(1, min(ncols, n))
    nrows = max(1, math.ceil(n / ncols))
    fig = Figure(figsize=(PANEL[0] * ncols, PANEL[1] * nrows), dpi=DPI, layout="constrained")
    axes = list(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def routes_figure(report: ExperimentReport) -> Figure:
    """Fig. 4/6: one panel per reward, every algorithm's seed-0 routes from every start, and the planner."""
    rewards = list(dict.fromkeys(run.reward for run in report.runs))
    fig, axes = _grid(len(rewards), 2)
    for n, (ax, reward) in enumerate(zip(axes, rewards, strict=True)):
        runs = [(run.algorithm.value, run.paths[0]) for run in report.runs if run.reward is reward]
        _draw_routes(ax, report.scenario.world, report.planner, runs, f"({chr(97 + n)}) {report.scenario.name}: reward `{reward.value}`")
    return fig


def confidence_band(curves: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean and 95 % Student-t interval over seeds (rows) of (seeds, episodes) curves."""
    n = curves.shape[0]
    mean = curves.mean(axis=0)
    if n < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.975, n - 1) * curves.std(axis=0, ddof=1) / math.sqrt(n)
    return mean, mean - half, mean + half


def learning_figure(report: ExperimentReport) -> Figure:
    """Fig. 5/7: smoothed return per episode, mean over seeds with its 95 % band, one panel per reward."""
    rewards = list(dict.fromkeys(run.reward for run in report.runs))
    fig, axes = _grid(len(rewards), 2)
    for n, (ax, reward) in enumerate(zip(axes, rewards, strict=True)):
        for run in (r for r in report.runs if r.reward is reward):
            returns = [r.log.returns for r in run.results]
            window = max(1, min(100, len(returns[0]) // 20))
            mean, low, high = confidence_band(np.stack([smooth(r, window) for r in returns]))
            episodes = np.arange(1, mean.size + 1)
            colour = COLOURS.get(run.algorithm.value, "tab:blue")
            ax.plot(episodes, mean, color=colour, linewidth=1.3, label=f"{run.algorithm.value} ({len(returns)} seeds)")
            ax.fill_between(episodes, low, high, color=colour, alpha=0.25, linewidth=0)
        ax.set_title(f"({chr(97 + n)}) {report.scenario.name}: reward `{reward.value}`, 95 % CI over seeds", fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"return (moving average of {window})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def zero_shot_figure(shot: ZeroShot, reward_runs: list[RunSummary]) -> Figure:
    """Fig. 8/9: one panel per start, seed-0 routes of every algorithm on the perturbed field."""
    starts = shot.scenario.starts
    fig, axes = _grid(len(starts), 2)
    assert isinstance(shot.scenario.flow, LambField)
    moved = shot.scenario.flow.vortices[shot.vortex - 1]
    for n, (ax, start) in enumerate(zip(axes, starts, strict=True)):
        runs = [(run.algorithm.value, [run.paths[0][n]]) for run in reward_runs]
        title = f"({chr(97 + n)}) start ({start[0]:g}, {start[1]:g}), vortex {shot.vortex} moved {shot.percent:g} %"
        _draw_routes(ax, shot.scenario.world, [shot.planner[n]], runs, title)
        ax.plot(moved.x, moved.y, marker="+", color="magenta", markersize=12, mew=2, linestyle="none", label=f"vortex {shot.vortex}")
        ax.legend(loc="lower right", fontsize=7, framealpha=0.85)
    return fig


def zero_shot_markdown(shot: ZeroShot) -> str:
    """Effort, time, effort_ratio (vs the planner on the perturbed field) and reach rate per start."""
    starts = [f"({s[0]:g}, {s[1]:g})" for s in shot.scenario.starts]
    lines = [
        f"# Zero-shot: vortex {shot.vortex} moved {shot.percent:g} % (frozen policies, mean over seeds)",
        "",
        "| algorithm | reward | " + " | ".join(starts) + " |",
        "|---|---|" + "---|" * len(starts),
        "| planner (knows the new field) | - | " + " | ".join(f"{p.effort:.1f}, {p.time:.0f}s" for p in shot.planner) + " |",
    ]
    for run in shot.runs:
        cells = [f"{c['effort']:.1f}, {c['time']:.0f}s, x{c['effort_ratio']:.2f}, {c['reached']:.0%} reached" for c in run.per_start()]
        lines.append(f"| {run.algorithm.value} | {run.reward.value} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _save(fig: Figure, path: Path) -> str:
    fig.savefig(path)
    return path.name


def write_report(report: ExperimentReport, out_dir: Path, vortex: int = 4, percent: float = 20.0) -> Path:
    """Write the figures, ``tables.md`` and ``index.md`` into ``out_dir``; returns the index path.

    The zero-shot part needs a vortex field; on a gridded (CMEMS) field it is left out and
    the index says so.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    name = report.scenario.name
    routes = _save(routes_figure(report), out_dir / "routes.png")
    curves = _save(learning_figure(report), out_dir / "learning-curves.png")
    figures = [
        ("Routes of every algorithm over the field (paper Fig. 4/6; seed 0; planner dashed)", routes),
        ("Learning curves with 95 % confidence bands over seeds (paper Fig. 5/7)", curves),
    ]
    tables = [report.to_markdown()]
    notes = []
    if isinstance(report.scenario.flow, LambField) and len(report.scenario.starts):
        shot = zero_shot(report, vortex, percent)
        for reward in dict.fromkeys(run.reward for run in shot.runs):
            runs = [run for run in shot.runs if run.reward is reward]
            caption = f"Zero-shot routes, reward `{reward.value}`, vortex {vortex} moved {percent:g} % (paper Fig. 8/9; seed 0)"
            figures.append((caption, _save(zero_shot_figure(shot, runs), out_dir / f"zero-shot-{reward.value}.png")))
        tables.append(zero_shot_markdown(shot))
    else:
        notes.append("Zero-shot figures are left out: they move a vortex, and this field has no vortices (or the scenario no starts).")
    (out_dir / "tables.md").write_text("\n\n".join(tables) + "\n")
    seeds = len(report.runs[0].results) if report.runs else 0
    episodes = report.runs[0].results[0].log.episodes if seeds else 0
    algorithms = ", ".join(dict.fromkeys(run.algorithm.value for run in report.runs))
    rewards = ", ".join(dict.fromkeys(run.reward.value for run in report.runs))
    lines = [
        f"# FlowRoute report: {name}",
        "",
        f"Algorithms {algorithms}; rewards {rewards}; {seeds} seeds x {episodes} episodes each.",
        "",
        "- [Tables: effort, time and effort_ratio per start; converged returns; zero-shot](tables.md)",
        *[f"- [{caption}]({file})" for caption, file in figures],
        *[f"- {note}" for note in notes],
        "",
        *[f"## {caption}\n\n![{caption}]({file})\n" for caption, file in figures],
    ]
    index = out_dir / "index.md"
    index.write_text("\n".join(lines))
    return index
