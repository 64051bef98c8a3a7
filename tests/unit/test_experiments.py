"""Scenario loading, the zero-shot perturbation and seed statistics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from app.domain.errors import InvalidInput
from app.domain.experiments import load_scenario, parse_scenario, perturb_vortex, seed_statistics
from app.domain.fields import LambField
from tests.conftest import SCENARIOS


def test_paper_scenarios_load() -> None:
    exp1 = load_scenario(SCENARIOS / "paper-exp1.json")
    exp2 = load_scenario(SCENARIOS / "paper-exp2.json")
    assert isinstance(exp1.flow, LambField) and len(exp1.flow.vortices) == 4
    assert exp1.vessel.step_length == pytest.approx(3.0)  # 3 % of the 100 m side
    assert exp1.starts.tolist() == [[10, 20], [12, 80], [20, 85], [80, 10]]
    assert len(exp2.polygons) == 3 and exp1.polygons == ()


def test_vessel_override() -> None:
    data = json.loads((SCENARIOS / "paper-exp1.json").read_text())
    data["vessel"] = {"speed": 1.5, "step_length": 2.0}
    scenario = parse_scenario(data)
    assert (scenario.vessel.speed, scenario.vessel.step_length, scenario.vessel.dt) == (1.5, 2.0, pytest.approx(4 / 3))


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.pop("goal"), "scenario.goal"),
        (lambda d: d.update(goal=[500, 10]), "scenario.goal"),
        (lambda d: d.update(starts=[[10, 20], [130, 5]]), "scenario.starts[1]"),
        (lambda d: d["vortices"][2].update(delta=-1), "scenario.vortices[2].delta"),
        (lambda d: d["vortices"][0].update(gamma="strong"), "scenario.vortices[0].gamma"),
        (lambda d: d.update(bounds={"x_min": 0, "x_max": -5, "y_min": 0, "y_max": 100}), "scenario.bounds"),
        (lambda d: d.update(obstacles=[[[0, 0], [10, 10], [10, 0], [0, 10]]]), "scenario.obstacles[0]"),
        (lambda d: d.update(vessel={"speed": 0}), "scenario.vessel.speed"),
        (lambda d: d.update(field={"hdf5": "x"}), "scenario.field"),
    ],
)
def test_malformed_scenarios_name_the_field(mutate, field: str) -> None:  # type: ignore[no-untyped-def]
    data = json.loads((SCENARIOS / "paper-exp2.json").read_text())
    mutate(data)
    with pytest.raises(InvalidInput) as err:
        parse_scenario(data)
    assert err.value.field == field


def test_start_inside_an_island_is_rejected() -> None:
    data = json.loads((SCENARIOS / "paper-exp2.json").read_text())
    data["starts"] = [[35.0, 45.0]]
    with pytest.raises(InvalidInput, match="inside an obstacle"):
        parse_scenario(data)


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(InvalidInput, match="cannot read"):
        load_scenario(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(InvalidInput, match="not valid JSON"):
        load_scenario(bad)


def test_perturbation_moves_vortex_away_from_the_others() -> None:
    scenario = load_scenario(SCENARIOS / "paper-exp1.json")
    moved = perturb_vortex(scenario, 4, 50.0)
    assert isinstance(moved.flow, LambField)
    # Others at (30,30), (70,70), (30,70): centroid (43.33, 56.67); vortex 4 at (70, 30).
    cx, cy = 130 / 3, 170 / 3
    v4 = moved.flow.vortices[3]
    assert (v4.x, v4.y) == pytest.approx((70 + 0.5 * (70 - cx), 30 + 0.5 * (30 - cy)))
    assert moved.flow.vortices[:3] == scenario.flow.vortices[:3]  # type: ignore[attr-defined]
    assert math.hypot(v4.x - cx, v4.y - cy) == pytest.approx(1.5 * math.hypot(70 - cx, 30 - cy))
    with pytest.raises(InvalidInput, match="move_vortex"):
        perturb_vortex(scenario, 5, 10)


def test_seed_statistics_by_hand() -> None:
    rng = np.random.default_rng(0)
    runs = [np.concatenate([rng.normal(-500, 10, 900), rng.normal(-100 - 5 * s, 3, 100)]) for s in range(5)]
    st = seed_statistics(runs)
    per_seed = np.array([r[-100:].mean() for r in runs])
    assert st.per_seed == pytest.approx(tuple(per_seed))
    assert st.mean == pytest.approx(per_seed.mean())
    assert st.std == pytest.approx(per_seed.std(ddof=1))
    half = stats.t.ppf(0.975, 4) * per_seed.std(ddof=1) / math.sqrt(5)
    assert (st.ci_low, st.ci_high) == pytest.approx((per_seed.mean() - half, per_seed.mean() + half))
    assert st.episode_mean == pytest.approx(np.concatenate([r[-100:] for r in runs]).mean())
