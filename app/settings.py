"""One settings object for the service, the workers and the CLI, read from the environment.

Every variable is ``FLOWROUTE_<NAME>`` except the two conventional ones, ``DATABASE_URL`` and
``RAY_ADDRESS`` (also accepted with the prefix).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import AliasChoices, Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service configuration; see docs/service.md for the table."""

    model_config = SettingsConfigDict(env_prefix="FLOWROUTE_", extra="ignore")

    database_url: str = Field(
        default="sqlite:///./data/flowroute.db",
        validation_alias=AliasChoices("DATABASE_URL", "FLOWROUTE_DATABASE_URL"),
        description="SQLAlchemy URL; postgresql:// is read as postgresql+psycopg://.",
    )
    ray_address: str | None = Field(
        default=None,
        validation_alias=AliasChoices("RAY_ADDRESS", "FLOWROUTE_RAY_ADDRESS"),
        description="Ray cluster to run training on; unset = a local Ray started on demand.",
    )
    ray_num_cpus: int = Field(default=2, ge=1, description="CPUs of the local Ray (ignored with RAY_ADDRESS).")
    ray_start_seconds: float = Field(
        default=60.0, gt=0, description="A worker whose Ray has not started (or been reached) after this long is not ready: /readyz and its queued jobs say why."
    )
    worker_slots: int = Field(default=2, ge=1, description="Training jobs one worker runs at once.")
    embedded_worker: bool = Field(default=True, description="`flowroute serve` runs a worker inside the API process.")
    poll_seconds: float = Field(default=0.2, gt=0, description="How often a worker looks for work and finished tasks.")
    heartbeat_seconds: float = Field(default=2.0, gt=0, description="How often a worker refreshes its jobs' heartbeat.")
    stale_seconds: float = Field(default=30.0, gt=0, description="A running job whose heartbeat is older is requeued.")
    max_attempts: int = Field(default=3, ge=1, description="Claims of one job before it is failed.")
    progress_seconds: float = Field(default=1.0, gt=0, description="How often training progress reaches the job row.")
    cancel_wait_seconds: float = Field(default=3.0, ge=0, description="How long DELETE waits for a running job to stop.")
    keep_alive_seconds: int = Field(
        default=30, ge=1, description="How long `serve` keeps an idle HTTP connection open: longer than clients' pool expiry (httpx 5 s, aiohttp 15 s), so a client never reuses one the server is closing."
    )
    api_threads: int = Field(
        default=40, ge=1, le=1000, description="Threads that run the API's blocking work (sync routes, imports, route queries): more answer a burst sooner, each may hold a database connection."
    )
    max_episodes: int = Field(
        default=400_000,  # app.domain.navigation.defaults.MAX_GRID_EPISODES (tests/unit/test_problem_defaults.py)
        ge=1, description="Cap on a job's episodes (the default: a basin-scale box's default episodes fit under it)."
    )
    max_batch_jobs: int = Field(default=200, ge=1, description="Cap on the jobs of one batch.")
    max_starts: int = Field(default=1000, ge=1, description="Cap on starts per path query (`/paths`, `/plan`, `/evaluations`).")
    cache_size: int = Field(default=64, ge=1, description="Policies, worlds and planners kept in memory.")
    route_cache_bytes: int = Field(default=256 * 1024 * 1024, ge=1024 * 1024, description="Memory for finished routes kept in the route cache (bytes, estimated).")
    max_plan_work: int = Field(
        default=200_000_000, ge=1000, description="Cap on a route query's planner work, estimated before it starts: a build is lattice nodes x edges per node x collision samples per edge; on a field that changes in time each start's time-dependent search and each `replan` re-plan count too (refused naming `vessel.step_length`, `starts`, or `vessel.speed` / `strategy` for re-plans)."
    )
    max_route_points: int = Field(default=250_000, ge=100, description="Cap on one route answer, starts x `max_steps` (refused naming `max_steps`).")
    max_field_samples: int = Field(default=4_000_000, ge=1000, description="Cap on the samples a field's bounds need (the speed scan takes 400 along the shorter side): refuses elongated bounds.")
    max_grid_cells: int = Field(
        default=250_000, ge=4, description="Cap on a tabular state grid `grid_x * grid_y * time_bins` (the Q-table holds 16 values a state)."
    )
    max_learner_bytes: int = Field(
        default=2 * 1024**3,
        ge=1024 * 1024,
        description="Cap on a learner's memory, estimated at submission from its hyperparameters: Q-table, or network, optimiser, replay buffer or rollout, batches (refused naming the costliest key).",
    )
    max_polygon_vertices: int = Field(default=256, ge=3, description="Cap on the vertices of one obstacle polygon (validation is quadratic in them).")
    max_obstacle_vertices: int = Field(default=2048, ge=3, description="Cap on the vertices of all obstacles of one request.")
    max_body_bytes: int = Field(default=2 * 1024 * 1024, ge=1024, description="Cap on a JSON request body (checked on `Content-Length`, and counted when chunked).")
    max_upload_bytes: int = Field(default=64 * 1024 * 1024, ge=1024, description="Cap on a multipart upload (a NetCDF file); `loc` is `[\"body\", \"file\"]`.")
    cache_dir: Path = Field(default=Path("./data/cache"), description="Where CMEMS snapshots are cached as NetCDF (under cmems/).")
    cmems_username: str | None = Field(default=None, description="CMEMS username; unset = the toolbox's COPERNICUSMARINE_SERVICE_USERNAME.")
    cmems_password: SecretStr | None = Field(default=None, description="CMEMS password; unset = COPERNICUSMARINE_SERVICE_PASSWORD.")
    cmems_credentials_file: Path | None = Field(default=None, description="The toolbox's credentials file (`copernicusmarine login`).")
    cmems_deadline_seconds: float = Field(default=120.0, gt=0, description="A CMEMS fetch that takes longer is abandoned (504).")
    max_field_cells: int = Field(default=250_000, ge=4, description="Cap on the native grid nodes of a gridded field (CMEMS or upload); a time window may hold 16 x this many values (nodes x steps), refused naming `time_end` before any value is read.")
    api_keys: str = Field(default="", description="Comma-separated API keys; when set, every POST/DELETE needs one as X-API-Key.")
    viewer_api_key: SecretStr | None = Field(
        default=None,
        description="The embedded viewer's own API key (accepted like FLOWROUTE_API_KEYS); unset with keys set = one generated per `serve` process.",
    )
    viewer: bool = Field(default=True, description="`flowroute serve` also starts the map viewer.")
    viewer_port: int = Field(default=8080, ge=1, le=65535, description="Port of the viewer started by `flowroute serve`.")
    demo_field: bool = Field(default=True, description="Create the paper's Exp 1 field on start-up.")
    demo_job: bool = Field(default=True, description="Queue a Q-learning job on the demo field when it has none (its first start).")

    @field_validator("database_url")
    @classmethod
    def _driver(cls, url: str) -> str:
        for plain in ("postgresql://", "postgres://"):
            if url.startswith(plain):
                return "postgresql+psycopg://" + url[len(plain) :]
        return url

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def api_key_set(self) -> frozenset[str]:
        """The configured API keys and the viewer's; empty = writes are open (the embedded default)."""
        keys = {key.strip() for key in self.api_keys.split(",") if key.strip()}
        if keys and self.viewer_api_key is not None:
            keys.add(self.viewer_api_key.get_secret_value())
        return frozenset(keys)


@lru_cache
def get_settings() -> Settings:
    """The process's settings, read once."""
    return Settings()
