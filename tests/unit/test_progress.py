"""Training progress tells the truth: the measured rate, and an ETA from the episodes' recent length."""

from __future__ import annotations

import pytest

from app.domain.algorithms.progress import EpisodeLog, Progress
from app.domain.algorithms.training import Algorithm, train
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World


def test_eta_follows_the_recent_episode_length() -> None:
    """A learner that wandered (200-step episodes) and now arrives in 50 steps, at 2,000 steps/s throughout.

    Over the last 10 s it finished 400 episodes of 50 steps: 40 episodes/s, and the 500 left take
    500 * 50 / 2,000 = 12.5 s. The average since the start (500 episodes in 20 s) would say 20 s.
    """
    log = EpisodeLog(1000)
    log.started = 0.0
    log.steps[:100] = 200
    log.done = 100
    assert log.rates(10.0) == pytest.approx((10.0, 900 * 200 / 2000))
    log.steps[100:500] = 50
    log.done = 500
    episodes_per_second, eta = log.rates(20.0)
    assert episodes_per_second == pytest.approx(40.0)
    assert eta == pytest.approx(12.5)
    log.steps[500:] = 50
    log.done = 1000
    assert log.rates(25.0)[1] == 0.0


def test_no_eta_before_an_episode_ends() -> None:
    log = EpisodeLog(10)
    log.started = 0.0
    assert log.rates(1.0) == (0.0, None)


def test_a_resumed_run_measures_only_its_own_episodes() -> None:
    log = EpisodeLog(100)
    log.started = 0.0
    log.steps[:60] = 10
    log.done = 60  # restored from a checkpoint
    log.measure_from_here()
    t0 = log.marks[0][0]
    log.steps[60:70] = 10
    log.done = 70
    episodes_per_second, eta = log.rates(t0 + 2.0)
    assert episodes_per_second == pytest.approx(5.0)  # 10 episodes in 2 s, not 70
    assert eta == pytest.approx(30 * 10 / 50.0)


@pytest.mark.parametrize("algorithm", [Algorithm.QLEARNING, Algorithm.PQN])
def test_every_learner_reports_rate_and_eta(corridor_world: World, algorithm: Algorithm) -> None:
    seen: list[Progress] = []
    hyper = {"num_envs": 32, "rollout_steps": 4, "minibatches": 2, "threads": 1} if algorithm is Algorithm.PQN else {}
    train(corridor_world, algorithm, Reward.ENERGY, 600, seed=0, hyperparameters=hyper, callback=seen.append)
    assert seen[-1].episodes_done == 600 and seen[-1].eta_seconds == 0.0
    assert seen[-1].episodes_per_second is not None and seen[-1].episodes_per_second > 0
    assert all(p.eta_seconds is not None and p.eta_seconds >= 0 for p in seen if p.episodes_done)
