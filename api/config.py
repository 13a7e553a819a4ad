"""API settings: the worker's `Settings` (input limits included) plus what only the HTTP side
uses (``S2M_``)."""

from __future__ import annotations

import functools

from pydantic import Field

from store.db import POOL_SIZE
from store.settings import Settings


class ApiSettings(Settings):
    # 0 switches a limit off. Reads are cheap and polled; writes start work.
    rate_limit_reads_per_minute: int = Field(1200, ge=0)
    rate_limit_writes_per_minute: int = Field(60, ge=0)
    rate_limit_window_s: float = Field(60.0, gt=0)
    max_active_jobs: int = Field(4, ge=0, description="queued + running jobs per key")
    idempotency_ttl_s: float = Field(24 * 3600.0, gt=0, description="an Idempotency-Key older than "
                                     "this makes a new job")
    max_job_cost_s: float = Field(600.0, ge=0, description="estimated worker seconds a job may ask "
                                  "for (pipeline.cost); 0 switches the check off")
    min_free_bytes: int = Field(256 * 1024 * 1024, ge=0, description="free artifact-disk space kept "
                                "after an upload; below it submissions answer 507 storage_full")
    cors_origins: list[str] = Field(default_factory=list, description='JSON list, e.g. ["https://app.example"]')
    events_poll_s: float = Field(0.1, gt=0, description="how often an SSE stream first re-reads its job")
    events_poll_max_s: float = Field(2.0, gt=0, description="the longest wait between re-reads of a "
                                     "job that stopped changing (the interval grows towards it)")
    events_heartbeat_s: float = Field(15.0, gt=0)
    ready_timeout_s: float = Field(2.0, gt=0)
    db_sessions: int = Field(8, ge=1, le=POOL_SIZE,
                             description="concurrent database reads and sessions per process, "
                                         "within the connection pool (store.db.POOL_SIZE)")
    # Slow clients (`api.timeouts`): 0 switches a timeout off.
    header_timeout_s: float = Field(10.0, ge=0, description="request line and headers must arrive within this")
    body_timeout_s: float = Field(30.0, ge=0, description="longest silence inside a request body")
    # Failed authentication per client address and window (guessing keys); 0 switches it off.
    rate_limit_failed_auth_per_minute: int = Field(30, ge=0)
    migrate_on_start: bool = Field(True, description="run `alembic upgrade head` when the app starts")


def as_api_settings(settings: Settings | None) -> ApiSettings:
    """Accept the worker's settings too (the API fields then come from the environment)."""
    if settings is None:
        return get_api_settings()
    if isinstance(settings, ApiSettings):
        return settings
    return ApiSettings(**settings.model_dump())


@functools.lru_cache(maxsize=1)
def get_api_settings() -> ApiSettings:
    return ApiSettings()
