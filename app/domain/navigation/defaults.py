"""Defaults that follow the problem: the paper's on analytic fields, the data's resolution on gridded ones.

The paper's scenarios (analytic, 120 x 100 m) keep its values: a step of 3 % of the shorter
side (3 m), 200 steps, a 35 x 35 tabular grid and 20,000 episodes. On a gridded field those
rules scale with the box, not with the data: 3 % of a 35 degree side is a 117 km step, far
coarser than 1/12 degree data (8-9 km) and than a 100 km-wide western boundary current. There:

- **step** = ``STEP_CELLS`` (2) data spacings (the coarser of dx, dy, on the ground at the box centre) where finer than
  the 3 % rule; where it is not (small boxes such as Exp 5's), every paper value applies. Two cells is the finest step at which consecutive effort samples see distinct
  data (8 samples per step span 2 cells), and it resolves a 100 km jet with 5-6 steps across
  (16-19 km at 1/12 degree, the 15-20 km the issue asks for); one cell would double every
  episode's length for no new information.
- **max_steps** = 1.5 x (width + height) / step, at least 200: a route along two sides of the
  box with half again as much for detours, so no reasonable route is cut.
- **tabular grid**: cells of ``CELL_STEPS`` (1) step on the ground where the frame's cells are
  largest on the ground (at least 35 x 35, at most 1000 per axis), so no cell holds more than
  one decision, as the paper's 3.4 x 2.9 m cells do for its 3 m step. On a conformal frame a
  frame metre is ``1 / k`` ground metres; over lat -70..-25 ``k`` runs 0.75..1.97, so the
  cells are 0.75 step at the box centre. On the whole GLORYS box the currents the best routes
  ride are 30-100 km wide: cells of 1.5 steps (28 km) put one to three across them and the
  greedy routes drifted a cell off them (Q-learning, seeds 0-2: worst start 1.25, 1.40, 1.26);
  centre cells of one step gave 1.25, 1.16, 1.20; these cells, with the episodes they need,
  1.11 and 1.17 (seeds 0, 1; bench_basin, docs/real-currents.md has the runs).
- **episodes**: 20,000 per 35 x 35 = 1,225 cells (the paper's visits per cell), at most
  ``MAX_GRID_EPISODES`` (400,000: at 65,000 cells 200,000 episodes had not converged, 90 % of
  the last tenth arrived and a start was never reached; 400,000 had, 99.8-99.9 %); a tabular
  learner with ``time_bins`` bins gets that many times as many (``tabular_episodes``, at most
  ``MAX_EPISODES``), the same visits per state. Its table starts at 0 against negative
  rewards, so every state-action is tried before routes settle. On the drifting vortices
  (Q-learning, seed 1) 8 bins reached the goal in 61 % of episodes 16,000-20,000, a
  position-only table in 95 % of episodes 4,000-8,000 and in all after; at 20,000 episodes the
  8-bin greedy routes missed the goal at 5 of 12 seed-starts (3 seeds), at 160,000 at none
  (bench_timevarying).
- the goal radius stays one step (SPEC 1), so it is never more than the step.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from app.domain.fields.base import FlowField
from app.domain.fields.gridded import GriddedField
from app.domain.navigation.vessel import default_step_length

PAPER_MAX_STEPS = 200
PAPER_GRID = 35
PAPER_EPISODES = 20_000
STEP_CELLS = 2.0
CELL_STEPS = 1.0
MAX_GRID = 1000
MAX_EPISODES = 200_000
MAX_GRID_EPISODES = 400_000
MAX_GRID_CELLS = 250_000  # the service's default cap on a Q-table (FLOWROUTE_MAX_GRID_CELLS)


@dataclass(frozen=True)
class ProblemDefaults:
    """The values a problem gets where the user gave none, and the rule that chose them."""

    step_length: float
    """m."""
    max_steps: int
    grid_x: int
    grid_y: int
    episodes: int
    rule: str
    """``paper`` or ``data resolution``."""

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    def tabular(self) -> dict[str, int]:
        """The tabular learners' grid as hyperparameters."""
        return {"grid_x": self.grid_x, "grid_y": self.grid_y}


def tabular_episodes(episodes: int, time_bins: int) -> int:
    """``episodes`` (for a position-only table) times ``time_bins``, scaled to at most ``MAX_EPISODES``: the same visits per state."""
    return max(episodes, min(MAX_EPISODES, episodes * time_bins))


def problem_defaults(flow: FlowField, step_length: float | None = None) -> ProblemDefaults:
    """Defaults for ``flow``; a given ``step_length`` (m) replaces the default step, and the rest follow from it."""
    b = flow.bounds
    if not isinstance(flow, GriddedField):
        step = default_step_length(b.shorter_side) if step_length is None else step_length
        return ProblemDefaults(step, PAPER_MAX_STEPS, PAPER_GRID, PAPER_GRID, PAPER_EPISODES, "paper")
    if step_length is None:
        paper_step = default_step_length(b.shorter_side)
        if paper_step <= STEP_CELLS * max(flow.data_spacing):  # data no finer than the paper's step (Exp 5): its values
            return ProblemDefaults(paper_step, PAPER_MAX_STEPS, PAPER_GRID, PAPER_GRID, PAPER_EPISODES, "paper")
        step_length = STEP_CELLS * max(flow.data_spacing)
    step = step_length
    max_steps = max(PAPER_MAX_STEPS, math.ceil(1.5 * (b.width + b.height) / step))
    geo = getattr(flow, "geo", None)
    k_min = 1.0 if geo is None else float(geo.scale_table(b.y_min, b.y_max)[0].min())  # a ground metre is k frame metres
    cell = CELL_STEPS * step * k_min  # frame metres: at most CELL_STEPS steps on the ground anywhere in the box
    grid_x, grid_y = (min(MAX_GRID, max(PAPER_GRID, math.ceil(side / cell))) for side in (b.width, b.height))
    if grid_x * grid_y > MAX_GRID_CELLS:  # a very fine step on a huge box: coarser cells, same aspect
        shrink = math.sqrt(MAX_GRID_CELLS / (grid_x * grid_y))
        grid_x, grid_y = max(2, math.floor(grid_x * shrink)), max(2, math.floor(grid_y * shrink))
    episodes = min(MAX_GRID_EPISODES, max(PAPER_EPISODES, round(PAPER_EPISODES * grid_x * grid_y / PAPER_GRID**2, -3)))
    return ProblemDefaults(step, max_steps, grid_x, grid_y, int(episodes), "data resolution")
