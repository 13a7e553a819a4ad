"""Service settings (environment variables with the prefix ``S2M_``), read once through `get_settings()`.

Nothing reads the environment at import time: tests and the CLI set variables first, then call
`get_settings.cache_clear()` if they change them later.
"""

from __future__ import annotations

import functools
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from pipeline.io.limits import InputLimits
from pipeline.stages import STAGES

STAGE_NAMES = STAGES  # the stage list is the pipeline's (`pipeline.stages.STAGE_INFO`)


class Settings(BaseSettings, InputLimits):
    """The service's settings. The input limits are `InputLimits`' fields (``S2M_MAX_VERTICES``,
    ...): the API checks uploads against them and each job carries them in its job.json."""

    model_config = SettingsConfigDict(env_prefix="S2M_", extra="ignore", frozen=False)

    # Where things live. The embedded defaults need nothing but a local Redis.
    database_url: str = Field("sqlite:///var/sketch2motion.db",
                              description="SQLAlchemy URL; postgresql+psycopg://... in production")
    broker_url: str = Field("redis://127.0.0.1:6379/0", description="Celery broker (Redis)")
    artifact_root: Path = Field(Path("var/artifacts"), description="shared volume of job directories")

    # Queue names; a prefix keeps parallel deployments (or test runs) on one Redis apart.
    queue_prefix: str = ""
    cpu_queue: str = "cpu"
    gpu_queue: str = "gpu"

    # Per-stage time limits in seconds (hard: the process is killed; soft: the task is told first).
    stage_time_limits: dict[str, float] = Field(
        default_factory=lambda: {"init": 600.0, "optimize": 3600.0, "secondary": 900.0, "render": 1200.0})
    soft_limit_fraction: float = Field(0.9, gt=0.0, le=1.0)
    max_stage_attempts: int = Field(3, ge=1,
                                    description="a stage whose worker is lost this often fails the job")
    # The database or broker unreachable: a task waits and retries, backing off up to this, for
    # as long as the stage's hard limit allows (its own budget, not Celery's retry count).
    transient_backoff_max_s: float = Field(15.0, gt=0.0)
    # The whole job's wall-clock budget from its first stage's start (0: none).
    max_job_wall_s: float = Field(3600.0, ge=0.0)

    # A running stage holds a lease on its job row, renewed by a heartbeat; a duplicate delivery
    # waits while the lease is live, and takes over once the holder stopped renewing it.
    lease_seconds: float = Field(30.0, gt=0.0)
    # An attempt whose lease lapsed this long ago is lost: the sweeper re-enqueues its stage.
    lease_grace_s: float = Field(10.0, ge=0.0)
    progress_interval_s: float = Field(0.25, ge=0.0, description="least time between progress writes")
    # Unacknowledged messages are handed to another worker after this long (Redis transport); it
    # must exceed the longest stage, or a live stage is redelivered (harmless, but wasted polling).
    broker_visibility_timeout_s: float = Field(7200.0, gt=0.0)
    broker_restore_interval_s: float = Field(10.0, gt=0.0, description="how often workers look for them")

    # Sweeper: re-enqueue queued jobs whose message is missing, fail stages past their hard limit.
    sweep_interval_s: float = Field(30.0, ge=0.0, description="0 disables the sweeper in `worker`")
    queued_timeout_s: float = Field(60.0, gt=0.0)

    # Workers register the queues they consume in Redis (`worker.registry`); a job needing a queue
    # nobody has consumed for `routing_wait_s` fails with guidance_unavailable.
    registry_interval_s: float = Field(5.0, gt=0.0)
    registry_stale_s: float = Field(20.0, gt=0.0, description="a consumer older than this is gone")
    routing_wait_s: float = Field(120.0, gt=0.0)

    # The worker's consumer watchdog (`worker.watchdog`): a control ping of its own node every
    # interval (0: off); silent this long with the broker up, the worker exits and its supervisor
    # starts a fresh one.
    watchdog_interval_s: float = Field(5.0, ge=0.0)
    watchdog_stall_s: float = Field(60.0, gt=0.0)

    # Retention (`sketch2motion gc`).
    retention_days: float = Field(30.0, gt=0.0)

    def input_limits(self) -> InputLimits:
        return InputLimits.from_fields(self)

    def queue(self, logical: str) -> str:
        """The broker queue name of a logical queue (``cpu`` or ``gpu``)."""
        names = {"cpu": self.cpu_queue, "gpu": self.gpu_queue}
        if logical not in names:
            raise ValueError(f"unknown queue {logical!r}; valid: cpu, gpu")
        return self.queue_prefix + names[logical]

    @field_validator("stage_time_limits")
    @classmethod
    def _limits_name_stages(cls, limits: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(limits) - set(STAGES))
        if unknown:
            raise ValueError(f"unknown stage {unknown[0]!r} in stage_time_limits; valid: {', '.join(STAGES)}")
        return limits

    def hard_limit(self, stage: str) -> float:
        return float(self.stage_time_limits.get(stage, 3600.0))

    def soft_limit(self, stage: str) -> float:
        return self.hard_limit(stage) * self.soft_limit_fraction


@functools.lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings, read from the environment on first use."""
    return Settings()
