"""DQN on time-varying fields: time as a network input, departures in a window, routes at a departure."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from app.domain.algorithms.dqn import network_clock
from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.policy import NetworkPolicy, load_policy, network_input, policy_from_bytes, policy_to_bytes
from app.domain.algorithms.progress import TrainResult
from app.domain.algorithms.training import Algorithm, train
from app.domain.fields.base import Bounds
from app.domain.fields.lamb import LambField, Vortex
from app.domain.navigation.paths import rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World
from tests.conftest import SCENARIOS

SMALL_DQN = {"learning_starts": 256, "num_envs": 16, "tau": 0.01, "threads": 1}
WINDOW = (0.0, 60.0)
START = np.array([[5.0, 20.0]])
DRIFTING = SCENARIOS / "drifting-vortices.json"


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


class MemoryStore:
    """A checkpoint store in memory (the ``CheckpointStore`` protocol)."""

    def __init__(self, data: bytes | None = None) -> None:
        self.data = data

    def load(self) -> bytes | None:
        return self.data

    def save(self, data: bytes) -> None:
        self.data = data


def drifting_world() -> World:
    """60 x 40 m, one strong vortex drifting north at 0.5 m/s across the line from (5, 20) to the goal (55, 20).

    Over the window's 60 s it moves 30 m: at t = 0 it sits below the line, at t = 40 s on it.
    """
    flow = LambField(Bounds(0, 60, 0, 40), (Vortex(30, 0, 8, 150, 0.0, 0.5),))
    return World(flow, (55.0, 20.0), Vessel(speed=1.0, step_length=3.0), max_steps=60)


@pytest.fixture(scope="module")
def trained() -> tuple[World, TrainResult, dict[str, Any]]:
    """One short run in the window, with the last checkpoint it saved (its replay buffer shows the inputs)."""
    torch.set_num_threads(1)
    world = drifting_world()
    store = MemoryStore()
    result = train(world, Algorithm.DQN, Reward.ENERGY, 300, 0, {**SMALL_DQN, "checkpoint_every_s": 0.2}, checkpoint=store, departure_window=WINDOW)
    assert store.data is not None
    return world, result, torch.load(io.BytesIO(store.data), weights_only=False)


def test_the_clock_spans_the_window_and_one_episode() -> None:
    world = drifting_world()
    horizon = world.max_steps * world.vessel.dt  # 60 steps of 3 s
    assert network_clock(world, None) == (0.0, horizon)
    assert network_clock(world, (10.0, 70.0)) == (10.0, 60.0 + horizon)
    assert network_clock(world.snapshot(0.0), (10.0, 70.0)) is None  # static: position only


def test_the_input_changes_with_time_and_the_numpy_policy_matches_torch() -> None:
    torch.manual_seed(0)
    bounds, clock = Bounds(0, 60, 0, 40), (10.0, 200.0)
    net = QNetwork(n_inputs=3)
    policy = net.to_policy(bounds, {"algorithm": "dqn", "time_input": {"origin": clock[0], "span": clock[1]}})
    points = np.random.default_rng(0).uniform([0, 0], [60, 40], (200, 2))
    times = np.linspace(0.0, 250.0, 200)
    x = network_input(bounds, points, times, clock)
    assert x.shape == (200, 3)
    # 10 s is -1, 110 s is 0, 210 s is +1; before and after, the input holds (clamped).
    np.testing.assert_allclose(network_input(bounds, points[:5], np.array([0.0, 10.0, 110.0, 210.0, 400.0]), clock)[:, 2], [-1, -1, 0, 1, 1])
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(policy.q_values(points, times), expected, atol=1e-5)
    same_place = np.repeat(points[:1], 2, axis=0)
    early, late = policy.q_values(same_place, np.array([10.0, 210.0]))
    assert not np.allclose(early, late)
    loaded = policy_from_bytes(policy_to_bytes(policy))
    assert isinstance(loaded, NetworkPolicy) and loaded.time_input == clock
    assert np.array_equal(loaded.act(points, times), policy.act(points, times))


def test_departures_are_drawn_in_the_window(trained: tuple[World, TrainResult, dict[str, Any]]) -> None:
    world, _, state = trained
    origin, span = state["time_input"]
    assert (origin, span) == network_clock(world, WINDOW)
    obs, next_obs, dones = state["buffer"]["obs"].numpy(), state["buffer"]["next_obs"].numpy(), state["buffer"]["dones"].numpy()
    n = SMALL_DQN["num_envs"]
    assert obs.shape[1] == 3 and len(obs) % n == 0  # one row per vessel per batched step, not wrapped
    departures = []
    for env in range(n):
        taus, ended = obs[env::n, 2], dones[env::n] > 0
        firsts = np.concatenate([[0], np.flatnonzero(ended[:-1]) + 1])
        departures += list(origin + (taus[firsts] + 1.0) / 2.0 * span)
        # Within an episode the time input advances by one step's dt per step.
        live = ~ended
        np.testing.assert_allclose((next_obs[env::n, 2] - taus)[live], 2.0 * world.vessel.dt / span, atol=1e-5)
    departures_s = np.array(departures)
    assert len(departures_s) > 100
    assert departures_s.min() >= WINDOW[0] - 1e-3 and departures_s.max() <= WINDOW[1] + 1e-3
    # Uniform over the window: both halves are used, the mean near its middle.
    assert (departures_s < 20).mean() > 0.2 and (departures_s > 40).mean() > 0.2
    assert abs(departures_s.mean() - 30.0) < 6.0


def test_a_trained_policy_routes_differently_at_two_departures(trained: tuple[World, TrainResult, dict[str, Any]]) -> None:
    world, result, _ = trained
    policy = result.policy
    assert isinstance(policy, NetworkPolicy) and policy.layers[0][0].shape == (64, 3)
    assert policy.meta["time_input"] == {"origin": 0.0, "span": 240.0} and policy.meta["departure_window"] == [0.0, 60.0]
    # The field differs at the two departures: at the start, the flow there is not the same.
    assert not np.allclose(world.flow.velocity(np.array([[30.0, 20.0]]), 0.0), world.flow.velocity(np.array([[30.0, 20.0]]), 60.0))
    early, late = (rollout(world, policy, START, departure=t)[0] for t in (0.0, 60.0))
    assert (early.departure, late.departure) == (0.0, 60.0)
    differ = early.points.shape != late.points.shape or not np.allclose(early.points, late.points)
    assert differ, "the same route at both departures: the network ignores time"
    # The round trip through the file keeps that behaviour.
    loaded = policy_from_bytes(policy_to_bytes(policy))
    again = rollout(world, loaded, START, departure=60.0)[0]
    np.testing.assert_allclose(again.points, late.points)


def test_a_static_field_trains_exactly_as_before(corridor_world: World) -> None:
    """A window changes nothing on a static field: the same network, the same episodes, position-only input."""
    torch.set_num_threads(1)
    runs = [train(corridor_world, Algorithm.DQN, Reward.ENERGY, 40, 3, SMALL_DQN, departure_window=window) for window in (None, (0.0, 500.0))]
    plain, windowed = (r.policy for r in runs)
    assert isinstance(plain, NetworkPolicy) and isinstance(windowed, NetworkPolicy)
    assert plain.time_input is None and "time_input" not in windowed.meta and plain.layers[0][0].shape == (64, 2)
    for (wa, _), (wb, _) in zip(plain.layers, windowed.layers, strict=True):
        assert np.array_equal(wa, wb)
    assert np.array_equal(runs[0].log.returns, runs[1].log.returns)


def test_a_checkpoint_from_before_time_inputs_resumes_position_only() -> None:
    """A run checkpointed by the position-only code (no ``time_input`` key) resumes with its own network."""
    torch.set_num_threads(1)
    world = drifting_world()
    store = MemoryStore()
    hp = {**SMALL_DQN, "checkpoint_every_s": 1e-6}
    train(world.snapshot(0.0), Algorithm.DQN, Reward.ENERGY, 20, 0, hp, checkpoint=store)
    assert store.data is not None
    state = torch.load(io.BytesIO(store.data), weights_only=False)
    del state["time_input"]
    buf = io.BytesIO()
    torch.save(state, buf)
    old = MemoryStore(buf.getvalue())
    result = train(world, Algorithm.DQN, Reward.ENERGY, 40, 0, hp, checkpoint=old, departure_window=WINDOW)
    assert result.log.done == 40 and result.policy.meta["resumed"] == 1
    assert isinstance(result.policy, NetworkPolicy) and result.policy.time_input is None and result.policy.layers[0][0].shape == (64, 2)
    assert rollout(world, result.policy, START, departure=30.0)[0].departure == 30.0


def test_cli_trains_dqn_in_a_window_and_routes_at_a_departure(tmp_path: Path) -> None:
    """``flowroute train --departure-window`` then ``flowroute route --departure`` on the drifting scenario."""
    policy_file = tmp_path / "dqn.npz"
    hp = json.dumps({"num_envs": 16, "learning_starts": 256})
    args = ["train", str(DRIFTING), "--algorithm", "dqn", "--episodes", "40", "--threads", "1", "--hyperparameters", hp]
    trained = flowroute(*args, "--departure-window", "0,60", "--out", str(policy_file))
    assert trained.returncode == 0, trained.stderr
    policy = load_policy(policy_file)
    assert isinstance(policy, NetworkPolicy) and policy.meta["departure_window"] == [0.0, 60.0]
    assert policy.time_input is not None and policy.time_input[0] == 0.0
    routed = flowroute("route", str(policy_file), "--scenario", str(DRIFTING), "--start", "10,20", "--departure", "45", "--json")
    assert routed.returncode == 0, routed.stderr
    assert json.loads(routed.stdout)["paths"][0]["departure"] == 45
    bad = flowroute(*args, "--departure-window", "60,0", "--out", str(policy_file))
    assert bad.returncode == 2 and "departure_window" in bad.stderr
