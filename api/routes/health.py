"""``/healthz`` (the process answers), ``/readyz`` (database and broker answer; free space on the
artifact disk), ``/metrics``."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from api.database import Database
from api.schemas import Health, Readiness
from api.submit import free_bytes
from store import repository

router = APIRouter(tags=["operations"])


@router.get("/healthz", response_model=Health, summary="Liveness: the process is up")
async def healthz() -> Health:
    return Health()


async def _database_ok(db: Database) -> tuple[bool, str]:
    try:
        await db.session(repository.ping)
        return True, ""
    except Exception as exc:  # any failure means "not ready"; say which
        return False, type(exc).__name__


async def _broker_ok(redis) -> tuple[bool, str]:
    try:
        await redis.ping()
        return True, ""
    except Exception as exc:  # connection refused, timeout, auth...
        return False, type(exc).__name__


def _storage_check(settings) -> dict:
    try:
        free = free_bytes(settings)
    except OSError as exc:
        return {"ok": False, "detail": type(exc).__name__, "free_bytes": None}
    ok = free >= settings.min_free_bytes
    return {"ok": ok, "detail": "" if ok else f"under {settings.min_free_bytes} bytes free",
            "free_bytes": free}


@router.get("/readyz", response_model=Readiness, summary="Readiness: database and broker reachable",
            responses={503: {"model": Readiness, "description": "a dependency is unreachable"}})
async def readyz(request: Request):
    settings = request.app.state.settings
    timeout = settings.ready_timeout_s

    async def bounded(coro):
        try:
            return await asyncio.wait_for(coro, timeout)
        except asyncio.TimeoutError:
            return False, "timeout"

    database, broker, storage = await asyncio.gather(
        bounded(_database_ok(request.app.state.db)),
        bounded(_broker_ok(request.app.state.redis)),
        run_in_threadpool(_storage_check, settings))
    checks = {"database": {"ok": database[0], "detail": database[1]},
              "broker": {"ok": broker[0], "detail": broker[1]},
              "storage": storage}
    # A full disk still serves reads and downloads, so it shows here without making the API
    # unready; submissions answer 507 meanwhile.
    ready = database[0] and broker[0]
    body = Readiness(status="ready" if ready else "not_ready", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503,
                        headers=None if ready else {"Retry-After": "5"})


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}},
                             "description": "text exposition format"}})
async def metrics(request: Request) -> Response:
    # The service collector reads the job store while this renders: under a database slot.
    data = await request.app.state.db.call(generate_latest, request.app.state.metrics.registry)
    return Response(data, media_type=CONTENT_TYPE_LATEST)
