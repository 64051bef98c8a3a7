"""``flowroute experiment --report``: the files exist, the index links them, the images are not blank."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from scipy import stats

from app.cli import main
from app.domain.report import confidence_band

SCENARIO = {
    "name": "report-tiny",
    "bounds": {"x_min": 0, "x_max": 40, "y_min": 0, "y_max": 30},
    "vortices": [{"x": 12, "y": 10, "delta": 4, "gamma": -10}, {"x": 28, "y": 20, "delta": 4, "gamma": 10}],
    "obstacles": [[[18, 4], [22, 4], [22, 12], [18, 12]]],
    "vessel": {"step_length": 3},
    "goal": [35, 25],
    "max_steps": 40,
    "starts": [[5, 5], [5, 25]],
}

FIGURES = ["routes.png", "learning-curves.png", "zero-shot-energy.png", "zero-shot-lan.png"]


def test_experiment_report_writes_figures_tables_and_index(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps(SCENARIO))
    out = tmp_path / "report"
    args = ["experiment", str(scenario), "--algorithms", "qlearning", "sarsa", "--seeds", "2", "--episodes", "40"]
    assert main([*args, "--report", str(out), "--move-vortex", "2", "--percent", "30"]) == 0
    assert "report-tiny" in capsys.readouterr().out  # the tables still go to stdout
    for name in FIGURES:
        image = imread(out / name)
        assert image.shape[0] > 300 and image.shape[1] > 300
        grey = image[..., :3].mean(axis=2)
        assert grey.std() > 0.05, f"{name} looks blank"
    index = (out / "index.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", index)
    assert set(FIGURES) | {"tables.md"} <= set(links)
    assert all((out / link).is_file() for link in links)
    tables = (out / "tables.md").read_text()
    assert "## reward `energy`" in tables and "## reward `lan`" in tables
    assert "Zero-shot: vortex 2 moved 30 %" in tables
    assert tables.count("| qlearning | ") == 6  # two reward tables, two statistics rows, two zero-shot rows


def test_zero_shot_figures_differ_from_the_training_field(tmp_path: Path) -> None:
    """The perturbed field is really drawn: the zero-shot panel is not the training panel."""
    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps({**SCENARIO, "starts": [[5, 5]]}))
    out = tmp_path / "r"
    args = ["experiment", str(scenario), "--algorithms", "qlearning", "--rewards", "energy", "--seeds", "1", "--episodes", "5"]
    assert main([*args, "--report", str(out), "--move-vortex", "1", "--percent", "60"]) == 0
    routes, shot = imread(out / "routes.png"), imread(out / "zero-shot-energy.png")
    assert routes.shape == shot.shape and np.abs(routes - shot).mean() > 0.01


def test_bad_vortex_is_refused_before_training(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps(SCENARIO))
    assert main(["experiment", str(scenario), "--episodes", "100000", "--report", str(tmp_path / "r")]) == 2  # default vortex 4 of 2
    assert "move_vortex: must be between 1 and 2" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_confidence_band_is_student_t_over_seeds() -> None:
    curves = np.array([[0.0, 1.0], [2.0, 5.0]])
    mean, low, high = confidence_band(curves)
    half = stats.t.ppf(0.975, 1) * np.array([np.sqrt(2.0), np.sqrt(8.0)]) / np.sqrt(2.0)
    np.testing.assert_allclose(mean, [1.0, 3.0])
    np.testing.assert_allclose(high - mean, half)
    np.testing.assert_allclose(mean - low, half)
    single = confidence_band(curves[:1])
    np.testing.assert_array_equal(single[1], single[2])
