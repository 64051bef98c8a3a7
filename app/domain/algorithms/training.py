"""One entry point for every learner (the paper's four and PQN): ``train(world, algorithm, reward, ...)``."""

from __future__ import annotations

from dataclasses import fields
from typing import TYPE_CHECKING, Any

from app.domain.algorithms.dqn_config import DQNConfig, PQNConfig
from app.domain.algorithms.progress import ProgressCallback, TrainResult
from app.domain.algorithms.tabular import TabularConfig, train_tabular
from app.domain.data_span import check_window_in_data
from app.domain.errors import Choice, InvalidInput
from app.domain.navigation.defaults import tabular_episodes
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

if TYPE_CHECKING:
    from app.domain.algorithms.dqn import CheckpointStore


class Algorithm(Choice):
    SARSA = "sarsa"
    QLEARNING = "qlearning"
    DQN = "dqn"
    DUELING_DQN = "dueling_dqn"
    PQN = "pqn"
    """The DQN family's network trained online on hundreds of vessels at once (``pqn``)."""

    @property
    def is_tabular(self) -> bool:
        return self in (Algorithm.SARSA, Algorithm.QLEARNING)


Config = TabularConfig | DQNConfig | PQNConfig


def make_config(algorithm: Algorithm, overrides: dict[str, Any] | None = None) -> Config:
    """The paper's defaults for ``algorithm`` with ``overrides`` applied (unknown keys rejected)."""
    cls: type[Config] = TabularConfig if algorithm.is_tabular else PQNConfig if algorithm is Algorithm.PQN else DQNConfig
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


def default_episodes(algorithm: Algorithm, episodes: int, hyperparameters: dict[str, Any] | None = None) -> int:
    """A job's episodes where the user gave none: ``episodes`` (the problem's default), times the
    time bins for a tabular learner (``navigation.defaults.tabular_episodes``: the same visits per state)."""
    config = make_config(algorithm, hyperparameters)
    return tabular_episodes(episodes, config.time_bins) if isinstance(config, TabularConfig) else episodes


def train(
    world: World,
    algorithm: Algorithm,
    reward: Reward,
    episodes: int,
    seed: int = 0,
    hyperparameters: dict[str, Any] | None = None,
    callback: ProgressCallback | None = None,
    device: str = "cpu",
    checkpoint: CheckpointStore | None = None,
    departure_window: tuple[float, float] | None = None,
) -> TrainResult:
    """Train ``algorithm`` for ``episodes`` episodes from random starts; reproducible by ``seed``.

    torch loads only here, for the DQNs, so the tabular learners and every other command start
    without it. ``checkpoint`` (DQNs): where the run saves and resumes its state. Episodes
    depart at uniformly random times in ``departure_window`` (s; default the field's first time).
    """
    if episodes < 1:
        raise InvalidInput("episodes", "must be at least 1")
    config = make_config(algorithm, hyperparameters)
    window = check_window_in_data(departure_window, world.flow)  # an absurd window trained on a frozen or empty field
    if isinstance(config, TabularConfig):
        return train_tabular(world, reward, episodes, seed, algorithm is Algorithm.SARSA, config, callback, window)
    if isinstance(config, PQNConfig):
        from app.domain.algorithms.pqn import train_pqn

        return train_pqn(world, reward, episodes, seed, config, callback, device, checkpoint, window)
    from app.domain.algorithms.dqn import train_dqn

    dueling = algorithm is Algorithm.DUELING_DQN
    return train_dqn(world, reward, episodes, seed, dueling, config, callback, device, checkpoint, window)
