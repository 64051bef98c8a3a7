"""One entry point for all four learners: ``train(world, algorithm, reward, ...)``."""

from __future__ import annotations

from dataclasses import fields
from enum import StrEnum
from typing import Any

from app.domain.algorithms.dqn import DQNConfig, train_dqn
from app.domain.algorithms.progress import ProgressCallback, TrainResult
from app.domain.algorithms.tabular import TabularConfig, train_tabular
from app.domain.errors import InvalidInput
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World


class Algorithm(StrEnum):
    SARSA = "sarsa"
    QLEARNING = "qlearning"
    DQN = "dqn"
    DUELING_DQN = "dueling_dqn"

    @property
    def is_tabular(self) -> bool:
        return self in (Algorithm.SARSA, Algorithm.QLEARNING)

    @classmethod
    def parse(cls, value: str) -> Algorithm:
        try:
            return cls(value)
        except ValueError:
            names = ", ".join(a.value for a in cls)
            raise InvalidInput("algorithm", f"unknown algorithm {value!r}; choose one of {names}") from None


Config = TabularConfig | DQNConfig


def make_config(algorithm: Algorithm, overrides: dict[str, Any] | None = None) -> Config:
    """The paper's defaults for ``algorithm`` with ``overrides`` applied (unknown keys rejected)."""
    cls: type[TabularConfig] | type[DQNConfig] = TabularConfig if algorithm.is_tabular else DQNConfig
    known = {f.name: f.type for f in fields(cls)}
    values = dict(overrides or {})
    for key, value in values.items():
        if key not in known:
            raise InvalidInput(f"hyperparameters.{key}", f"not a hyperparameter of {algorithm.value}; known: {', '.join(known)}")
        if isinstance(value, bool) != (known[key] in ("bool", bool)):
            raise InvalidInput(f"hyperparameters.{key}", f"expected {known[key]}")
        if not isinstance(value, (int, float)):
            raise InvalidInput(f"hyperparameters.{key}", "must be a number")
        if known[key] in ("int", int) and not float(value).is_integer():
            raise InvalidInput(f"hyperparameters.{key}", "must be an integer")
    cast: dict[str, Any] = {k: (int(v) if known[k] in ("int", int) else v) for k, v in values.items()}
    return cls(**cast)


def train(
    world: World,
    algorithm: Algorithm,
    reward: Reward,
    episodes: int,
    seed: int = 0,
    hyperparameters: dict[str, Any] | None = None,
    callback: ProgressCallback | None = None,
    device: str = "cpu",
) -> TrainResult:
    """Train ``algorithm`` for ``episodes`` episodes from random starts; reproducible by ``seed``."""
    if episodes < 1:
        raise InvalidInput("episodes", "must be at least 1")
    config = make_config(algorithm, hyperparameters)
    if isinstance(config, TabularConfig):
        return train_tabular(world, reward, episodes, seed, algorithm is Algorithm.SARSA, config, callback)
    return train_dqn(world, reward, episodes, seed, algorithm is Algorithm.DUELING_DQN, config, callback, device)
