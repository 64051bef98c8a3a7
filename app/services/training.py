"""Running one job: the self-contained spec a Ray task receives, the training itself, the outcome.

``execute`` touches no database, so it runs unchanged on any Ray node.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from app.domain.algorithms.policy import policy_to_bytes
from app.domain.algorithms.progress import ProgressCallback
from app.domain.algorithms.training import Algorithm, train
from app.domain.navigation.rewards import Reward
from app.services.fields import field_data, get_field
from app.services.jobs import curve_to_bytes, departure_window
from app.services.paths import world_spec_of
from app.services.sources import load_flow
from app.services.worlds import WorldSpec
from app.storage import checkpoints
from app.storage.models import JobRecord


@dataclass(frozen=True)
class TrainingSpec:
    """Everything needed to reproduce a job's training, with the field's data inlined."""

    job_id: str
    attempt: int
    field_spec: dict[str, Any]
    field_data: bytes | None
    world: WorldSpec
    algorithm: str
    reward: str
    episodes: int
    seed: int
    hyperparameters: dict[str, Any]
    checkpoint: bytes | None = None
    """The latest checkpoint of an earlier attempt (DQNs): the run resumes from it."""


@dataclass
class SpecCheckpoint:
    """The ``CheckpointStore`` of a Ray task: loads the spec's checkpoint, saves through ``send``."""

    latest: bytes | None
    send: Callable[[bytes], None] | None

    def load(self) -> bytes | None:
        return self.latest

    def save(self, data: bytes) -> None:
        self.latest = data
        if self.send is not None:
            self.send(data)


@dataclass(frozen=True)
class TrainingOutcome:
    policy: bytes
    curve: bytes
    final_return: float
    goal_rate: float
    wall_seconds: float
    env_steps: int
    episodes_done: int
    smoothed_return: float
    recent_goal_rate: float


def training_spec(session: Session, job: JobRecord) -> TrainingSpec:
    field = get_field(session, job.field_id)
    return TrainingSpec(
        job.id,
        job.attempts,
        field.spec,
        field_data(session, field),
        world_spec_of(job),
        job.algorithm,
        job.reward,
        job.episodes,
        job.seed,
        job.hyperparameters,
        checkpoints.load(session, job.id),
    )


def execute(
    spec: TrainingSpec, callback: ProgressCallback | None, device: str = "cpu", send_checkpoint: Callable[[bytes], None] | None = None
) -> TrainingOutcome:
    """Build the world and train; raises ``Cancelled`` when the callback says stop.

    DQN runs resume from ``spec.checkpoint`` and hand each new checkpoint to ``send_checkpoint``.
    """
    world = spec.world.build(load_flow(spec.field_spec, spec.field_data))
    store = SpecCheckpoint(spec.checkpoint, send_checkpoint)
    hyperparameters = dict(spec.hyperparameters)
    window = departure_window(hyperparameters.pop("departure_window", None), world.flow)
    algorithm, reward = Algorithm.parse(spec.algorithm), Reward.parse(spec.reward)
    result = train(world, algorithm, reward, spec.episodes, spec.seed, hyperparameters, callback, device, store, window)
    log = result.log
    return TrainingOutcome(
        policy=policy_to_bytes(result.policy),
        curve=curve_to_bytes(log.returns, log.reached, log.steps),
        final_return=result.final_return,
        goal_rate=result.goal_rate,
        wall_seconds=result.wall_seconds,
        env_steps=log.env_steps,
        episodes_done=log.done,
        smoothed_return=float(log.returns[max(0, log.done - 100) : log.done].mean()),
        recent_goal_rate=float(log.reached[max(0, log.done - 100) : log.done].mean()),
    )
