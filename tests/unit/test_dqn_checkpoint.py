"""DQN checkpoints: saved periodically and on SIGTERM; a run given one resumes from it."""

from __future__ import annotations

import signal

import pytest
import torch

from app.domain.algorithms.progress import Progress
from app.domain.algorithms.training import Algorithm, train
from app.domain.errors import Interrupted
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

SMALL_DQN = {"learning_starts": 64, "batch_size": 32, "num_envs": 8, "threads": 1}


class MemoryStore:
    def __init__(self, data: bytes | None = None) -> None:
        self.data = data
        self.saves = 0

    def load(self) -> bytes | None:
        return self.data

    def save(self, data: bytes) -> None:
        self.data = data
        self.saves += 1


def test_sigterm_saves_a_checkpoint_and_the_retry_resumes(corridor_world: World) -> None:
    store = MemoryStore()
    stopped_at = 0

    def send_sigterm(p: Progress) -> None:
        nonlocal stopped_at
        if p.episodes_done >= 20 and not stopped_at:
            stopped_at = p.episodes_done
            signal.raise_signal(signal.SIGTERM)

    hp = {**SMALL_DQN, "checkpoint_every_s": 1e9}  # only the signal saves
    with pytest.raises(Interrupted, match="checkpoint saved"):
        train(corridor_world, Algorithm.DQN, Reward.ENERGY, 200, 0, hp, send_sigterm, checkpoint=store)
    assert store.saves == 1 and store.data is not None
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is gone again

    saved = torch.load(__import__("io").BytesIO(store.data), weights_only=False)
    assert saved["done"] >= stopped_at
    result = train(corridor_world, Algorithm.DQN, Reward.ENERGY, 200, 0, hp, checkpoint=store)
    assert result.log.done == 200
    assert result.policy.meta["resumed"] == 1
    # The episodes before the checkpoint are the first run's, kept in the learning curve.
    assert (result.log.returns[: saved["done"]] == saved["returns"]).all()


def test_checkpoints_are_periodic(corridor_world: World) -> None:
    store = MemoryStore()
    train(corridor_world, Algorithm.DQN, Reward.ENERGY, 40, 0, {**SMALL_DQN, "checkpoint_every_s": 1e-6}, checkpoint=store)
    assert store.saves > 1
