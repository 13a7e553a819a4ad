"""The FastAPI application: `create_app(settings=None)`.

Nothing is built at import time; ``uvicorn --factory api.main:create_app`` and the tests each get
an app wired to their own settings. The app holds, in ``app.state``: settings, the artifact store,
an async Redis client (rate limits, readiness), the Prometheus registry, and two callables into
the worker, ``enqueue(job_id)``, which tests may replace.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
from pathlib import Path

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from redis import Redis
from redis import asyncio as aioredis

from api.config import ApiSettings, as_api_settings
from api.database import Database
from api.errors import install_error_handlers
from api.metrics import Metrics, MetricsMiddleware, ServiceCollector
from api.ratelimit import FailedAuthLimiter, RateLimiter, SubmitLock
from api.routes import artifacts, health, jobs, page_support
from api.security import SecurityHeadersMiddleware, content_security_policy
from store import repository
from store.artifacts import store_from_settings
from store.db import upgrade_database
from store.settings import Settings

log = logging.getLogger(__name__)
STATIC_DIR = Path(__file__).resolve().parent / "static"

DESCRIPTION = """Turn a drawing (or a mesh) and a sentence into an animated, skinned glTF (GLB)
and a preview MP4.

1. `POST /v1/jobs` with a `sketch` or a `mesh` and a `prompt` → 202 and a `Location`.
2. Follow `GET /v1/jobs/{id}` (or the server-sent events of `/v1/jobs/{id}/events`).
3. Download `animation.glb` and `preview.mp4` from `/v1/jobs/{id}/artifacts/{name}`.

Every `/v1` route needs `Authorization: Bearer <api key>`. Every error is
`{"code", "message", "field"}` with a stable `code`.
"""


def _worker_enqueue(settings: Settings):
    def enqueue(job_id) -> None:
        from worker import jobs

        jobs.try_enqueue(job_id, settings=settings)  # logs, never raises: the sweeper retries

    return enqueue


def _service_collector(settings: ApiSettings, db: Database) -> ServiceCollector:
    # Called while /metrics renders, which holds a database slot (`Database.call`).
    def jobs_by_status() -> dict[str, int]:
        return db.session_here(repository.count_jobs_by_status)

    def queue_depths() -> dict[str, int]:
        client = Redis.from_url(settings.broker_url, socket_timeout=1, socket_connect_timeout=1)
        try:
            return {q: int(client.llen(settings.queue(q))) for q in ("cpu", "gpu")}
        finally:
            client.close()

    def stage_durations() -> dict[str, list[float]]:
        since = dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=1)
        return db.session_here(lambda session: repository.finished_stage_seconds(session, since=since))

    return ServiceCollector(jobs_by_status, queue_depths, stage_durations)


def _mount_web_page(app: FastAPI) -> None:
    """The web page lives in api/static; serve it at / when it is there."""
    if not STATIC_DIR.is_dir():
        return
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    index = STATIC_DIR / "index.html"

    @app.get("/", include_in_schema=False)
    def web_page():
        return FileResponse(index, media_type="text/html")


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = as_api_settings(settings)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.migrate_on_start:
            await run_in_threadpool(upgrade_database, settings.database_url)
        try:
            yield
        finally:
            await app.state.redis.aclose()

    app = FastAPI(title="Sketch2Motion", version="1.0.0", description=DESCRIPTION,
                  lifespan=lifespan, docs_url="/docs", redoc_url=None)
    redis = aioredis.from_url(settings.broker_url, socket_timeout=2, socket_connect_timeout=1,
                              health_check_interval=30)
    db = Database(settings.database_url, settings.db_sessions)
    metrics = Metrics()
    metrics.add_service_collector(_service_collector(settings, db))
    app.state.settings = settings
    app.state.db = db
    app.state.store = store_from_settings(settings)
    app.state.redis = redis
    app.state.metrics = metrics
    app.state.rate_limiter = RateLimiter(
        redis, {"read": settings.rate_limit_reads_per_minute,
                "write": settings.rate_limit_writes_per_minute}, settings.rate_limit_window_s)
    app.state.submit_lock = SubmitLock(redis)
    app.state.failed_auth = FailedAuthLimiter(redis, settings.rate_limit_failed_auth_per_minute,
                                              settings.rate_limit_window_s)
    app.state.enqueue = _worker_enqueue(settings)

    install_error_handlers(app)
    for router in (jobs.router, artifacts.router, page_support.router, page_support.public_router,
                   health.router):
        app.include_router(router)
    _mount_web_page(app)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Authorization", "Content-Type", "Idempotency-Key",
                                          "Range", "If-None-Match", "Last-Event-ID"],
                           expose_headers=["Location", "ETag", "Content-Range", "Retry-After",
                                           "Idempotent-Replayed"])
    app.add_middleware(SecurityHeadersMiddleware, csp=content_security_policy(STATIC_DIR / "index.html"))
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    return app
