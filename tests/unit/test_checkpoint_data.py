"""Issue 18: a ``--checkpoint`` file is data. A crafted pickle is refused without running, and a
directory or a missing folder is a one-line error (exit 2) before any training; the real CLI."""

from __future__ import annotations

import io
import pickle
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from app.domain.algorithms.checkpoint_state import read_checkpoint
from app.domain.algorithms.training import Algorithm, train
from app.domain.errors import InvalidInput
from app.domain.experiments import load_scenario
from app.domain.navigation.rewards import Reward

EXP1 = str(Path(__file__).resolve().parents[2] / "scenarios" / "paper-exp1.json")


class _Payload:
    """Unpickling this runs ``touch marker``: what an attacker's checkpoint does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        import os

        return os.system, (f"touch {self.marker}",)


def _train(checkpoint: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    args = ["train", EXP1, "--algorithm", "dqn", "--episodes", "4", "--checkpoint", str(checkpoint), "--out", str(out), *extra]
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=120)


def test_a_crafted_checkpoint_is_refused_and_never_runs(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    crafted = tmp_path / "run.ckpt"
    buffer = io.BytesIO()
    torch.save({"q_network": _Payload(marker), "done": 0}, buffer)
    crafted.write_bytes(buffer.getvalue())
    run = _train(crafted, tmp_path / "p.npz")
    assert run.returncode == 2, run.stderr
    assert not marker.exists(), "the checkpoint's code ran"
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith("flowroute: error: checkpoint: not a checkpoint") and "posix.system" in line, line
    assert not (tmp_path / "p.npz").exists()


@pytest.mark.parametrize("where", ["directory", "missing folder"])
def test_a_directory_or_a_missing_folder_is_refused_before_training(tmp_path: Path, where: str) -> None:
    path = tmp_path if where == "directory" else tmp_path / "nowhere" / "run.ckpt"
    run = _train(path, tmp_path / "p.npz")
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.strip().splitlines()  # no progress bar: training never started
    assert line.startswith("flowroute: error: checkpoint: "), line
    assert ("is a directory" if where == "directory" else "does not exist") in line


def test_corrupt_foreign_and_incomplete_checkpoints_are_invalid_input(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    good = io.BytesIO()
    torch.save({"done": 3, "returns": torch.zeros(3)}, good)
    for data in (b"not a checkpoint", good.getvalue()[:100], pickle.dumps(_Payload(marker)), pickle.dumps([1, 2, 3])):
        with pytest.raises(InvalidInput, match="not a checkpoint this program wrote"):
            read_checkpoint(data, ())
    with pytest.raises(InvalidInput, match="missing rng"):
        read_checkpoint(good.getvalue(), ("done", "rng"))
    assert read_checkpoint(good.getvalue(), ("done",))["done"] == 3
    assert not marker.exists()


def test_a_checkpoint_of_other_hyperparameters_is_a_one_line_error(tmp_path: Path) -> None:
    """A checkpoint written by a 2 x 16 network, resumed with 2 x 8: exit 2 naming the network's
    misfit, not torch's size-mismatch traceback."""

    class Keep:
        data: bytes | None = None

        def load(self) -> bytes | None:
            return None

        def save(self, data: bytes) -> None:
            self.data = data

    kept = Keep()
    world = load_scenario(Path(EXP1)).world
    train(world, Algorithm.DQN, Reward.ENERGY, 4, hyperparameters={"hidden": 16, "checkpoint_every_s": 1e-9}, checkpoint=kept)
    assert kept.data is not None
    checkpoint = tmp_path / "run.ckpt"
    checkpoint.write_bytes(kept.data)
    run = _train(checkpoint, tmp_path / "b.npz", "--episodes", "8", "--hyperparameters", '{"hidden": 8}')
    assert run.returncode == 2, run.stderr
    line = run.stderr.strip().splitlines()[-1]
    assert line.startswith("flowroute: error: checkpoint: its q_network does not fit"), run.stderr
    assert "Traceback" not in run.stderr
