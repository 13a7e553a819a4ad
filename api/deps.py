"""Dependencies shared by the routes, as ``Annotated`` aliases.

`CurrentKey` authenticates the bearer token and counts the request against the key's rate limit;
`OwnedJob` is the one ownership check: a job of another key is answered exactly like a job that
does not exist (404), so ids do not leak.
"""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from api.config import ApiSettings
from api.errors import ApiError, not_found
from api.ratelimit import RateLimiter
from worker import repository
from worker.db import get_session_factory
from worker.models import ApiKey, Job

_bearer = HTTPBearer(auto_error=False, description="an API key from `sketch2motion keys create`")


def get_settings(request: Request) -> ApiSettings:
    return request.app.state.settings


SettingsDep = Annotated[ApiSettings, Depends(get_settings)]


def _db_slots(request: Request) -> asyncio.Semaphore:
    """At most ``db_sessions`` request sessions per process (one semaphore per event loop)."""
    loop = asyncio.get_running_loop()
    slots = getattr(request.app.state, "db_slots", None)
    if slots is None or slots[0] is not loop:
        slots = (loop, asyncio.Semaphore(request.app.state.settings.db_sessions))
        request.app.state.db_slots = slots
    return slots[1]


async def get_session(request: Request, settings: SettingsDep) -> AsyncIterator[Session]:
    """One session per request, closed as soon as the route returns; writes commit explicitly.

    Sessions are rationed below the connection pool's size, waiting on the event loop. Without
    that, under load every threadpool thread can end up blocked waiting for a pooled connection
    while the requests holding the connections wait for a thread to run their next step: a
    deadlock that only the pool timeout breaks. The clean-up runs on the event loop for the
    same reason (closing returns the connection: one local round trip).
    """
    slots = _db_slots(request)
    await slots.acquire()
    session = get_session_factory(settings.database_url)()
    try:
        yield session
    finally:
        session.close()
        slots.release()


SessionDep = Annotated[Session, Depends(get_session, scope="function")]


def _unauthorized(code: str, message: str) -> ApiError:
    return ApiError(401, code, message, headers={"WWW-Authenticate": "Bearer"})


def authenticate(session: SessionDep,
                 credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> ApiKey:
    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials:
        raise _unauthorized("unauthorized", "send `Authorization: Bearer <api key>`")
    try:
        key = repository.authenticate_api_key(session, token=credentials.credentials)
    except OperationalError:
        raise ApiError(503, "service_unavailable", "the database is unreachable; try again shortly",
                       headers={"Retry-After": "5"}) from None
    if key is None:
        raise _unauthorized("invalid_api_key", "the API key is unknown or revoked")
    session.expunge(key)
    return key


async def rate_limited_key(request: Request, key: Annotated[ApiKey, Depends(authenticate)]) -> ApiKey:
    limiter: RateLimiter = request.app.state.rate_limiter
    bucket = "read" if request.method in ("GET", "HEAD") else "write"
    await limiter.hit(str(key.id), bucket)
    return key


CurrentKey = Annotated[ApiKey, Depends(rate_limited_key)]


def owned_job(job_id: Annotated[uuid.UUID, Path(description="the job's id", openapi_examples={
        "job": {"value": "0b9a2c3e-5d1f-4f6a-9c1e-2a7f3d4b5c6d"}})], key: CurrentKey,
              session: SessionDep) -> Job:
    job = repository.get_job_details(session, job_id=job_id, owner_id=key.id)
    if job is None:
        raise not_found("job")
    return job


OwnedJob = Annotated[Job, Depends(owned_job)]
