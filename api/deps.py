"""Dependencies shared by the routes, as ``Annotated`` aliases.

`CurrentKey` authenticates the bearer token and counts the request against the key's rate limit;
`OwnedJob` is the one ownership check: a job of another key is answered exactly like a job that
does not exist (404), so ids do not leak.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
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


def get_session(settings: SettingsDep) -> Iterator[Session]:
    """One session per request; routes that write commit explicitly."""
    session = get_session_factory(settings.database_url)()
    try:
        yield session
    finally:
        session.rollback()
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]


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


def owned_job(job_id: Annotated[uuid.UUID, Path(description="the job's id")], key: CurrentKey,
              session: SessionDep) -> Job:
    job = repository.get_job(session, job_id=job_id, owner_id=key.id)
    if job is None:
        raise not_found("job")
    return job


OwnedJob = Annotated[Job, Depends(owned_job)]
