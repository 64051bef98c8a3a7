"""Learner memory estimated at submission (issue 18): the estimate covers the real network, and
every size key that can exhaust memory is refused by name."""

from __future__ import annotations

import pytest

from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.training import Algorithm, make_config
from app.domain.errors import InvalidInput
from app.services.limits import check_learner_size, learner_bytes, network_weights
from app.settings import Settings

SETTINGS = Settings(_env_file=None)


@pytest.mark.parametrize(("hidden", "n_hidden"), [(64, 2), (7, 1), (300, 4)])
def test_network_weights_count_the_largest_real_network(hidden: int, n_hidden: int) -> None:
    network = QNetwork(hidden=hidden, n_hidden=n_hidden, dueling=True, n_inputs=3)
    layer_norms = 2 * n_hidden * hidden  # PQN's LayerNorm: a weight and a bias per neuron of each hidden layer
    assert network_weights(hidden, n_hidden) == sum(p.numel() for p in network.parameters()) + layer_norms


def test_a_dqn_estimate_holds_its_network_optimiser_and_buffer() -> None:
    config = make_config(Algorithm.DQN, {"hidden": 512, "n_hidden": 3, "buffer_size": 1_000_000})
    network = QNetwork(hidden=512, n_hidden=3, n_inputs=3)
    weights = sum(p.numel() * p.element_size() for p in network.parameters())
    buffer = 1_000_000 * (2 * 3 * 4 + 8 + 4 + 4)  # ReplayBuffer: obs, next_obs float32 x 3, action int64, reward, done
    assert learner_bytes(config) >= 4 * weights + buffer  # online, target, Adam's moments ...
    assert learner_bytes(config) < 4 * (5 * weights + 2 * buffer)  # ... and not absurdly more


@pytest.mark.parametrize(
    ("algorithm", "hyperparameters", "key"),
    [
        (Algorithm.QLEARNING, {"grid_x": 500, "grid_y": 500, "time_bins": 256}, "time_bins"),
        (Algorithm.SARSA, {"grid_x": 1000, "grid_y": 1000}, "grid_x"),
        (Algorithm.DQN, {"hidden": 1e308}, "hidden"),
        (Algorithm.DQN, {"hidden": 20_000, "n_hidden": 12}, "hidden"),
        (Algorithm.DQN, {"n_hidden": 100_000}, "n_hidden"),
        (Algorithm.DUELING_DQN, {"buffer_size": 10**9}, "buffer_size"),
        (Algorithm.DQN, {"batch_size": 10**9, "hidden": 64}, "batch_size"),
        (Algorithm.DQN, {"num_envs": 10**9}, "num_envs"),
        (Algorithm.DQN, {"threads": 10**6}, "threads"),
        (Algorithm.PQN, {"num_envs": 10**8}, "num_envs"),
        (Algorithm.PQN, {"rollout_steps": 10**8, "hidden": 128}, "rollout_steps"),
        (Algorithm.PQN, {"select_starts": 10**8}, "select_starts"),
    ],
)
def test_sizes_past_the_limits_are_refused_naming_the_key(algorithm: Algorithm, hyperparameters: dict[str, float], key: str) -> None:
    with pytest.raises(InvalidInput) as refused:
        check_learner_size(SETTINGS, algorithm, hyperparameters)
    assert refused.value.field == f"hyperparameters.{key}"


def test_generous_configurations_pass() -> None:
    check_learner_size(SETTINGS, Algorithm.QLEARNING, {"grid_x": 100, "grid_y": 100, "time_bins": 24})
    check_learner_size(SETTINGS, Algorithm.DQN, {"hidden": 1024, "n_hidden": 4, "buffer_size": 5_000_000, "batch_size": 4096, "threads": 64})
