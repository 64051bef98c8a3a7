"""A DQN-family checkpoint read as data, never as code.

``torch.load(weights_only=False)`` unpickles whatever a file names: a crafted ``--checkpoint``
ran a shell command (issue 18). Checkpoints are read with torch's weights-only unpickler, which
builds only tensors, containers and plain numbers; the one allow-list is numpy's array
reconstruction (the episode log's arrays; the RNG states are already plain ints and a
ByteTensor). What comes out is checked before a run trusts it.
"""

from __future__ import annotations

import importlib
import io
from collections.abc import Iterable
from typing import Any

import numpy as np
import torch

from app.domain.errors import InvalidInput

NUMPY_ARRAYS: list[Any] = [np.ndarray, np.dtype, importlib.import_module("numpy._core.multiarray")._reconstruct] + [
    type(np.dtype(kind)) for kind in (np.float64, np.float32, np.int64, np.int32, np.bool_)
]
LOG_ARRAYS = ("returns", "reached", "steps")
TORCH_BOILERPLATE = ("Weights only load failed", "Please file an issue", "Check the documentation")
"""Lines of torch's refusal that say nothing about this file."""


def read_checkpoint(data: bytes, required: Iterable[str]) -> dict[str, Any]:
    """The state saved by a run; ``InvalidInput("checkpoint", ...)`` when it is not one (corrupt,
    foreign, a pickle that names anything beyond tensors and numbers, keys missing)."""
    try:
        with torch.serialization.safe_globals(NUMPY_ARRAYS):
            state = torch.load(io.BytesIO(data), weights_only=True)
    except Exception as exc:  # a zip error, a refused global, a truncated stream: all "not a checkpoint"
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()] or [type(exc).__name__]
        reason = next((line for line in lines if not line.startswith(TORCH_BOILERPLATE)), lines[0])
        raise InvalidInput("checkpoint", f"not a checkpoint this program wrote ({reason[:200]})") from None
    if not isinstance(state, dict):
        raise InvalidInput("checkpoint", f"not a checkpoint this program wrote (holds a {type(state).__name__}, not its state)")
    missing = [key for key in required if key not in state]
    if missing:
        raise InvalidInput("checkpoint", f"not a checkpoint of this learner (missing {', '.join(missing)})")
    for name in LOG_ARRAYS:
        if name in state and not (isinstance(state[name], np.ndarray | torch.Tensor) and state[name].dtype != np.dtype(object)):
            raise InvalidInput("checkpoint", f"its {name} is not a numeric array")
    for name in ("done", "resumes"):
        if name in state and not (isinstance(state[name], int) and state[name] >= 0):
            raise InvalidInput("checkpoint", f"its {name} is not a count")
    return state


def restore(target: Any, state: Any, name: str) -> None:
    """``target.load_state_dict(state)``, where a state of another shape (a checkpoint of a run with
    other hyperparameters) is ``InvalidInput("checkpoint", ...)`` naming the part, not torch's traceback."""
    try:
        target.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as exc:
        first = next((line.strip() for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
        raise InvalidInput("checkpoint", f"its {name} does not fit this run's hyperparameters ({first[:200]})") from None


RESUME_SEED_STRIDE = 1_000_003
"""A resumed run's environments draw from ``seed + stride * resumes``: fresh starts, still reproducible."""


def resume_generators(state: dict[str, Any], rng: np.random.Generator, generator: torch.Generator, seed: int) -> tuple[int, int]:
    """Put a checkpoint's generator states back; (resumes, env_seed) of the resumed run."""
    rng.bit_generator.state = state["rng"]
    generator.set_state(state["generator"])
    resumes = int(state["resumes"]) + 1
    return resumes, seed + RESUME_SEED_STRIDE * resumes
