"""Training jobs and batches."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from app.domain.algorithms.training import Algorithm
from app.domain.navigation.rewards import Reward
from app.schemas.common import FiniteFloat, Integer, LonLat, Obstacles, Point, PositiveFloat, Strict, VesselIn
from app.schemas.fields import FieldCreate


class Problem(Strict):
    """Where training happens: a stored field (``field_id``) or an inline one, goal, obstacles, vessel."""

    field_id: str | None = None
    field: FieldCreate | None = None
    goal: Point | None = Field(default=None, description="[x, y] m; or goal_lonlat on a geographic field.")
    goal_lonlat: LonLat | None = Field(default=None, description="[lon, lat] degrees, instead of goal (geographic fields).")
    obstacles: Obstacles = Field(default_factory=list)
    vessel: VesselIn | None = None
    hyperparameters: dict[str, Any] = Field(default_factory=dict)
    goal_radius: PositiveFloat | None = None
    max_steps: Integer | None = Field(
        default=None, ge=1, le=100_000, description="Default: 200, or from the data's resolution on gridded fields."
    )
    episodes: Integer | None = Field(
        default=None,
        ge=1,
        description="Default: 20,000, more on large gridded fields, times time_bins for a tabular learner (the answer says).",
    )
    departure_window: list[str | FiniteFloat] | None = Field(
        default=None,
        min_length=2,
        max_length=2,
        description="[START, END]: training episodes depart at random times in it (ISO on geographic fields, s on metric ones)",
    )


class JobCreate(Problem):
    algorithm: Algorithm
    reward: Reward = Reward.ENERGY
    seed: Integer = Field(default=0, ge=0, le=2**31 - 1)


class BatchCreate(Problem):
    algorithms: list[Algorithm] = Field(min_length=1)
    rewards: list[Reward] = Field(default_factory=lambda: [Reward.ENERGY], min_length=1)
    seeds: Integer = Field(default=3, ge=1, le=100, description="Seeds 0 .. seeds-1 for every algorithm and reward.")


class Progress(BaseModel):
    episodes_done: int
    episodes_total: int
    smoothed_return: float | None
    goal_rate: float | None
    env_steps: int
    episodes_per_second: float | None = Field(description="Episodes finished per second, measured over the worker's last ~10 s.")
    eta_seconds: float | None = Field(
        description="While running: seconds left, the episodes left times the last 100 episodes' mean length over the measured "
        "steps per second (episodes shorten as the learner improves); null before the first episode ends and once the job has stopped."
    )


class JobPublic(BaseModel):
    id: str
    field_id: str
    batch_id: str | None
    algorithm: str
    reward: str
    episodes: int
    seed: int
    goal: list[float] = Field(description="[x, y] m in the field's frame.")
    goal_lonlat: list[float] | None = Field(default=None, description="Geographic fields: the goal in [lon, lat] degrees.")
    obstacles: list[list[list[float]]]
    vessel: dict[str, Any]
    goal_radius: float | None
    max_steps: int
    hyperparameters: dict[str, Any]
    status: str
    progress: Progress
    attempts: int
    error: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    wall_seconds: float | None
    final_return: float | None
    goal_rate: float | None


class CurveOut(BaseModel):
    """Return per episode (downsampled to at most 2000 points) and its 100-episode moving mean."""

    episodes: list[int]
    returns: list[float]
    smoothed: list[float]


class BatchCreated(BaseModel):
    id: str
    status: str
    job_ids: list[str]


class BatchPublic(BaseModel):
    id: str
    status: str
    counts: dict[str, int]
    jobs: list[JobPublic]
    statistics: list[dict[str, Any]]
