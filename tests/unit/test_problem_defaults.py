"""Defaults that follow the data's resolution on gridded fields; the paper's values on its scenarios."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from app.domain.experiments import load_scenario, parse_scenario
from app.domain.navigation.defaults import problem_defaults

SHARED_FILE = Path(__file__).resolve().parents[2] / "../shared/data/cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"


@pytest.mark.parametrize("name", ["paper-exp1.json", "paper-exp2.json"])
def test_the_papers_scenarios_keep_their_values(name: str) -> None:
    scenario = load_scenario(Path("scenarios") / name)
    assert scenario.vessel.step_length == pytest.approx(3.0)
    assert scenario.world.max_steps == 200
    assert scenario.defaults is not None and scenario.defaults.rule == "paper"
    assert (scenario.defaults.grid_x, scenario.defaults.grid_y, scenario.defaults.episodes) == (35, 35, 20_000)
    assert scenario.defaults is not None
    assert (scenario.defaults.grid_x, scenario.defaults.grid_y, scenario.defaults.episodes) == (35, 35, 20_000)


@pytest.mark.skipif(not SHARED_FILE.is_file(), reason="needs ../shared/data")
def test_basin_defaults_follow_the_grid() -> None:
    """The whole 30 x 45 degree GLORYS box: 2 cells a step, not 3 % of a 5,000 km side (150 km)."""
    doc = {"field": {"netcdf": str(SHARED_FILE), "bbox": [-70, -70, -40, -25], "time": "2016-09-15T12:00:00Z"}, "goal_lonlat": [-54, -36]}
    scenario = parse_scenario(doc)
    d = scenario.defaults
    assert d is not None and d.rule == "data resolution"
    assert 15_000 < d.step_length < 20_000  # 2 x 9.26 km
    # The data's ground spacing at the centre, not the frame grid's (whose rows are denser: the frame stretches them).
    assert d.step_length == 2 * max(scenario.flow.data_spacing)  # type: ignore[attr-defined]
    assert max(scenario.flow.spacing) < max(scenario.flow.data_spacing)  # type: ignore[attr-defined]
    assert scenario.world.radius <= d.step_length
    b = scenario.flow.bounds
    assert scenario.world.max_steps == d.max_steps >= 1.5 * (b.width + b.height) / d.step_length
    assert d.grid_x * d.grid_y <= 250_000 and d.grid_x > 35 and d.grid_y > 35
    # Cells of one step on the ground where they are largest, at lat -25: Mercator's scale there is
    # cos(47.5) / cos(25) of the centre's (1.5-step cells were 1-3 across the 30-100 km currents the routes ride).
    k_north = math.cos(math.radians(47.5)) / math.cos(math.radians(25.0))
    for side, cells in ((b.width, d.grid_x), (b.height, d.grid_y)):
        assert 0.98 * d.step_length < side / cells / k_north < 1.01 * d.step_length
    assert d.episodes == 400_000  # the cap of a gridded box: 65,000 cells did not converge at 200,000
    assert d.episodes > 20_000


@pytest.mark.skipif(not SHARED_FILE.is_file(), reason="needs ../shared/data")
def test_exp5_box_keeps_its_step_and_cap() -> None:
    scenario = load_scenario(Path("scenarios/exp5-santos.json"))
    assert scenario.vessel.step_length == pytest.approx(0.03 * scenario.flow.bounds.shorter_side)
    assert scenario.world.max_steps == 200
    assert scenario.defaults is not None and scenario.defaults.rule == "paper"
    assert (scenario.defaults.grid_x, scenario.defaults.grid_y, scenario.defaults.episodes) == (35, 35, 20_000)


def test_a_given_step_sets_the_rest() -> None:
    scenario = load_scenario(Path("scenarios/paper-exp1.json"))
    d = problem_defaults(scenario.flow, 1.5)
    assert d.step_length == 1.5 and d.max_steps == 200


def test_a_tabular_learners_default_episodes_grow_with_its_time_bins() -> None:
    """The same visits per state: 8 time bins at 20,000 episodes left Q-learning's routes on the
    drifting vortices missing the goal at 5 of 12 seed-starts (bench_timevarying)."""
    from app.domain.algorithms.training import Algorithm, default_episodes

    scenario = load_scenario(Path("scenarios/drifting-vortices.json"))
    assert scenario.defaults is not None
    base = scenario.defaults.episodes
    assert base == 20_000
    assert default_episodes(Algorithm.QLEARNING, base, {"time_bins": 8}) == 160_000
    assert default_episodes(Algorithm.SARSA, base, {"time_bins": 3, "grid_x": 20}) == 60_000
    assert default_episodes(Algorithm.QLEARNING, base) == default_episodes(Algorithm.QLEARNING, base, {"time_bins": 1}) == base
    assert default_episodes(Algorithm.DQN, base, {"num_envs": 8}) == base  # the networks take time as an input, not as states
    assert default_episodes(Algorithm.QLEARNING, base, {"time_bins": 50}) == 200_000  # the cap on default episodes
    assert default_episodes(Algorithm.QLEARNING, 200_000, {"time_bins": 4}) == 200_000


def test_the_service_admits_the_default_episodes_of_a_basin() -> None:
    """FLOWROUTE_MAX_EPISODES's default lets a job with every value a default train as long as the CLI would."""
    from app.domain.navigation.defaults import MAX_GRID_EPISODES
    from app.settings import Settings

    assert Settings().max_episodes >= MAX_GRID_EPISODES
