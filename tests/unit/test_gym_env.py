"""The Gymnasium environment: registration, env_checker, batched == single, SB3 plugs in."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from app.domain.errors import InvalidInput
from app.domain.experiments import Scenario, parse_scenario
from app.domain.gym_env import ENV_ID, NavigationEnv, NavigationVectorEnv

SCENARIO = {
    "name": "gym-tiny",
    "bounds": {"x_min": 0, "x_max": 30, "y_min": 0, "y_max": 30},
    "vortices": [{"x": 15, "y": 15, "delta": 4, "gamma": 8}],
    "obstacles": [[[12, 2], [18, 2], [18, 8], [12, 8]]],
    "vessel": {"step_length": 3},
    "goal": [25, 25],
    "goal_radius": 5,
    "max_steps": 15,
    "starts": [[5, 5]],
}


DRIFTING = {**SCENARIO, "name": "gym-drifting", "vortices": [{"x": 15, "y": 15, "delta": 4, "gamma": 8, "drift": [0.2, -0.1]}]}
WINDOW = (0.0, 40.0)


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return parse_scenario(SCENARIO)


@pytest.fixture(scope="module")
def drifting() -> Scenario:
    return parse_scenario(DRIFTING)


@pytest.mark.parametrize("observe_flow", [False, True])
def test_passes_gymnasium_env_checker(scenario: Scenario, observe_flow: bool) -> None:
    env = gymnasium.make(ENV_ID, scenario=scenario, reward="energy", observe_flow=observe_flow)
    assert isinstance(env.unwrapped, NavigationEnv)
    assert env.observation_space.shape == ((4,) if observe_flow else (2,))
    assert env.action_space == gymnasium.spaces.Discrete(16)
    check_env(env.unwrapped, skip_render_check=True)


def test_make_accepts_a_scenario_path(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(SCENARIO))
    env = gymnasium.make(ENV_ID, scenario=str(path), reward="lan")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_step_reports_effort_blocked_and_termination(scenario: Scenario) -> None:
    env = NavigationEnv(scenario, observe_flow=True)
    obs, _ = env.reset(options={"start": [15.0, 11.0]})
    np.testing.assert_allclose(obs[2:], scenario.flow.velocity(np.array([[15.0, 11.0]]))[0], rtol=1e-6)
    # Heading 12 is due south: straight into the obstacle's top edge (y = 8), so blocked.
    _, reward, terminated, truncated, info = env.step(12)
    assert info["blocked"] and info["effort"] > 0
    assert reward < -info["effort"]  # energy reward adds r_obs on a blocked step
    assert not terminated and not truncated
    # Heading 2 (north-east) from (21, 21) lands within the 5 m goal radius of (25, 25).
    env.reset(options={"start": [21.0, 21.0]})
    _, reward, terminated, truncated, info = env.step(2)
    assert terminated and not truncated and not info["blocked"]
    assert reward == pytest.approx(-info["effort"])
    # Heading 10 (south-west) from the same spot never arrives: truncated at max_steps = 15.
    env.reset(options={"start": [21.0, 21.0]})
    flags = [env.step(10)[2:4] for _ in range(15)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_rejects_bad_actions_and_starts(scenario: Scenario) -> None:
    env = NavigationEnv(scenario)
    env.reset(seed=0)
    with pytest.raises(InvalidInput):
        env.step(16)
    with pytest.raises(InvalidInput):
        env.reset(options={"start": [15.0, 5.0]})  # inside the obstacle
    venv = NavigationVectorEnv(2, scenario)
    venv.reset(seed=0)
    with pytest.raises(InvalidInput):
        venv.step(np.array([0, -1]))


def test_make_vec_uses_the_batched_env(scenario: Scenario) -> None:
    envs = gymnasium.make_vec(ENV_ID, num_envs=5, scenario=scenario)
    assert isinstance(envs.unwrapped, NavigationVectorEnv)
    assert envs.unwrapped.env.num_envs == 5  # one batched VectorEnv, not 5 single envs
    obs, _ = envs.reset(seed=3)
    assert obs.shape == (5, 2) and envs.observation_space.contains(obs)


@pytest.mark.parametrize("observe_flow", [False, True])
def test_a_time_varying_field_observes_time_and_departs_in_the_window(drifting: Scenario, observe_flow: bool) -> None:
    env = NavigationEnv(drifting, observe_flow=observe_flow, departure_window=WINDOW)
    assert env.observation_space.shape == ((5,) if observe_flow else (3,))
    check_env(env, skip_render_check=True)
    departures = [env.reset(seed=s)[0][-1] for s in range(40)]
    assert min(departures) >= 0.0 and max(departures) <= 40.0 and np.std(departures) > 5.0
    obs, _ = env.reset(options={"start": [5.0, 20.0], "departure": 30.0})
    assert obs[-1] == 30.0
    obs, *_ = env.step(0)  # one step east: 3 m at 1 m/s, 3 s later
    assert obs[-1] == pytest.approx(33.0)
    if observe_flow:  # the flow where the vessel is, when it is there
        np.testing.assert_allclose(obs[2:4], drifting.flow.velocity(np.array([[8.0, 20.0]]), 33.0)[0], rtol=1e-5)
    assert NavigationEnv(drifting, observe_time=False).observation_space.shape == (2,)
    with pytest.raises(InvalidInput, match="departure_window"):
        NavigationEnv(drifting, departure_window=(5.0, 1.0))


@pytest.mark.parametrize(("name", "observe_flow"), [("static", False), ("static", True), ("drifting", True)])
def test_vector_env_equals_single_envs(scenario: Scenario, drifting: Scenario, name: str, observe_flow: bool) -> None:
    n, seed = 6, 11
    world, window = (scenario, None) if name == "static" else (drifting, WINDOW)
    venv = NavigationVectorEnv(n, world, "energy", observe_flow, departure_window=window)
    singles = [NavigationEnv(world, "energy", observe_flow, departure_window=window) for _ in range(n)]
    obs, _ = venv.reset(seed=seed)
    np.testing.assert_array_equal(obs, np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]))
    rng = np.random.default_rng(0)
    needs_reset = np.zeros(n, dtype=bool)
    ends = {"terminated": 0, "truncated": 0, "blocked": 0}
    for _ in range(120):
        actions = rng.integers(0, 16, n)
        obs, rewards, terminated, truncated, info = venv.step(actions)
        for i, env in enumerate(singles):
            if needs_reset[i]:  # next-step autoreset: the new start, reward 0, no flags
                np.testing.assert_array_equal(obs[i], env.reset()[0])
                assert (rewards[i], terminated[i], truncated[i], info["_effort"][i]) == (0.0, False, False, False)
                continue
            o, r, te, tr, inf = env.step(int(actions[i]))
            np.testing.assert_array_equal(obs[i], o)
            assert (rewards[i], terminated[i], truncated[i]) == (r, te, tr)
            assert (info["effort"][i], info["blocked"][i]) == (inf["effort"], inf["blocked"])
            ends["terminated"] += te
            ends["truncated"] += tr
            ends["blocked"] += inf["blocked"]
        needs_reset = terminated | truncated
    assert all(count > 0 for count in ends.values()), ends  # every branch was exercised


def test_vector_reset_with_fixed_starts(scenario: Scenario) -> None:
    venv = NavigationVectorEnv(2, scenario, observe_flow=True)
    starts = np.array([[5.0, 5.0], [25.0, 5.0]])
    obs, _ = venv.reset(seed=0, options={"starts": starts})
    np.testing.assert_allclose(obs[:, :2], starts)
    np.testing.assert_allclose(obs[:, 2:], scenario.flow.velocity(starts), rtol=1e-6)


def test_stable_baselines3_dqn_trains_on_it(scenario: Scenario) -> None:
    from stable_baselines3 import DQN

    env = gymnasium.wrappers.RescaleObservation(gymnasium.make(ENV_ID, scenario=scenario), np.float32(-1), np.float32(1))
    model = DQN("MlpPolicy", env, learning_starts=200, train_freq=4, buffer_size=5_000, seed=0)
    model.learn(total_timesteps=3_000)
    assert model.num_timesteps == 3_000
    buffer = model.replay_buffer
    assert buffer is not None
    size = buffer.size()
    assert size == 3_000
    assert np.all(np.abs(buffer.observations[:size]) <= 1.0)
    assert np.all(buffer.rewards[:size] < 0)  # every energy-reward step costs effort
    assert model.ep_info_buffer is not None
    episodes = list(model.ep_info_buffer)
    assert episodes and all(1 <= ep["l"] <= SCENARIO["max_steps"] for ep in episodes)
    # SB3 saw both ways an episode ends: arrivals as terminal, timeouts as truncation.
    ended = buffer.dones[:size, 0] > 0
    timeouts = buffer.timeouts[:size, 0] > 0
    assert (ended & timeouts).any() and (ended & ~timeouts).any()
    action, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert 0 <= int(action) < 16


def test_the_rest_of_the_app_does_not_import_gymnasium() -> None:
    modules = "app.cli, app.cli.navigation, app.domain.experiment_run, app.domain.export, app.domain.report"
    code = f"import sys, {modules}; print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
