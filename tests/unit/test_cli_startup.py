"""The console script starts without the heavy libraries (issue 13: under 1 s, no torch)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from app.cli import fields as cli_fields
from app.cli import navigation as cli_navigation

PROBE = """
import json, sys
from app.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print(json.dumps(sorted(m for m in ("torch", "numba", "xarray", "scipy") if m in sys.modules)))
"""


@pytest.mark.parametrize("argv", [["--help"], ["plan", "--help"], ["train", "--help"], ["field", "import", "--help"], ["serve", "--help"]])
def test_help_imports_no_heavy_library(argv: list[str]) -> None:
    out = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv)], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_plan_does_not_import_torch(tmp_path: object) -> None:
    probe = PROBE.format(argv=["plan", "scenarios/paper-exp1.json", "--start", "10,20"])
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert "torch" not in json.loads(out.stdout.strip().splitlines()[-1])


def test_written_out_names_match_the_enums() -> None:
    from app.adapters.cmems import DEFAULT_DEADLINE_S
    from app.domain.algorithms.training import Algorithm
    from app.domain.cmems import DEFAULT_DATASET
    from app.domain.export import RouteFormat
    from app.domain.fields.netcdf import DEFAULT_MAX_CELLS
    from app.domain.navigation.rewards import Reward

    assert tuple(a.value for a in Algorithm) == cli_navigation.ALGORITHMS
    assert tuple(r.value for r in Reward) == cli_navigation.REWARDS
    assert tuple(f.value for f in RouteFormat) == cli_navigation.ROUTE_FORMATS
    assert (cli_fields.DEFAULT_MAX_CELLS, cli_fields.DEFAULT_DATASET, cli_fields.DEFAULT_DEADLINE_S) == (
        DEFAULT_MAX_CELLS,
        DEFAULT_DATASET,
        DEFAULT_DEADLINE_S,
    )


def test_bad_hyperparameters_json_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    assert main(["train", "scenarios/paper-exp1.json", "--algorithm", "qlearning", "--hyperparameters", "{", "--out", "x.npz"]) == 2
    assert "hyperparameters: not valid JSON" in capsys.readouterr().err
