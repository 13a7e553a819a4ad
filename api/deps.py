"""Dependencies shared by the routes, as ``Annotated`` aliases.

`CurrentKey` authenticates the bearer token and counts the request against the key's rate limit.
`OwnedJob` is the one ownership check of every ``/v1/jobs/{id}`` route: the token, the key's
revocation and the job's owner are checked by the same query that reads the job (the hot path of
polling clients: two statements on one autocommit connection, one threadpool hop, one Redis
call), and a job of another key is answered exactly like a job that does not exist (404), so ids
do not leak. `DatabaseDep` is the app's `api.database.Database`, the only way to the job store.
"""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import Awaitable
from typing import Annotated, TypeVar

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import Connection
from sqlalchemy.orm import Session

from api.config import ApiSettings
from api.database import Database
from api.errors import ApiError, not_found
from api.ratelimit import RateLimiter
from store import repository
from store.models import ApiKey
from store.repository import JobRecord

T = TypeVar("T")
_bearer = HTTPBearer(auto_error=False, description="an API key from `sketch2motion keys create`")


def get_settings(request: Request) -> ApiSettings:
    return request.app.state.settings


def get_database(request: Request) -> Database:
    return request.app.state.db


SettingsDep = Annotated[ApiSettings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]


def _unauthorized(code: str, message: str) -> ApiError:
    return ApiError(401, code, message, headers={"WWW-Authenticate": "Bearer"})


Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _token_hash(credentials: HTTPAuthorizationCredentials | None) -> str:
    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials:
        raise _unauthorized("unauthorized", "send `Authorization: Bearer <api key>`")
    return repository.hash_token(credentials.credentials)


def _invalid_key() -> ApiError:
    return _unauthorized("invalid_api_key", "the API key is unknown or revoked")


async def _count_request(request: Request, key_id) -> None:
    limiter: RateLimiter = request.app.state.rate_limiter
    bucket = "read" if request.method in ("GET", "HEAD") else "write"
    await limiter.hit(str(key_id), bucket)


def _read_key(session: Session, key_hash: str) -> ApiKey | None:
    key = repository.get_active_key(session, key_hash=key_hash)
    if key is not None:
        session.expunge(key)
    return key


def _client_address(request: Request) -> str:
    return request.client.host if request.client else "unknown"


async def _authenticated(request: Request, lookup: Awaitable[T]) -> T:
    """Await the key lookup while checking that the caller's address is not locked out for
    failed authentications (one Redis read, overlapped with the database read)."""
    check = asyncio.ensure_future(request.app.state.failed_auth.check(_client_address(request)))
    try:
        result = await lookup
    finally:
        await check  # 429 for a locked-out address, even when this key is right
    return result


async def _refuse_key(request: Request) -> ApiError:
    await request.app.state.failed_auth.failed(_client_address(request))
    return _invalid_key()


async def authenticate(request: Request, credentials: Credentials, db: DatabaseDep) -> ApiKey:
    """The caller's active key (401 otherwise), counted against its rate limit."""
    key = await _authenticated(request, db.session(_read_key, _token_hash(credentials)))
    if key is None:
        raise await _refuse_key(request)
    await _count_request(request, key.id)
    return key


CurrentKey = Annotated[ApiKey, Depends(authenticate)]


def _read_owned_job(connection: Connection, job_id: uuid.UUID, key_hash: str):
    return repository.read_owned_job(connection, job_id=job_id, key_hash=key_hash)


JobId = Annotated[str, Path(description="the job's id (a UUID)", json_schema_extra={"format": "uuid"},
                            openapi_examples={
    "job": {"value": "0b9a2c3e-5d1f-4f6a-9c1e-2a7f3d4b5c6d"}})]


def _malformed_job_id() -> ApiError:
    return ApiError(422, "invalid_request", "job_id: not a valid UUID", field="job_id")


async def owned_job(request: Request, job_id: JobId, credentials: Credentials,
                    db: DatabaseDep) -> JobRecord:
    """The caller's job (its artifacts, stage runs and queue position included); 401 for a bad
    key, 404 for a job that does not exist or belongs to another key (after counting the
    request against the key's rate limit, like every authenticated request). The id is checked
    after the key, so a caller without a valid key learns nothing from the id's shape."""
    key_hash = _token_hash(credentials)
    try:
        job_uuid = uuid.UUID(job_id)
    except ValueError:
        job_uuid = None
    if job_uuid is None:
        key = await _authenticated(request, db.session(_read_key, key_hash))
        if key is None:
            raise await _refuse_key(request)
        await _count_request(request, key.id)
        raise _malformed_job_id()
    owner_id, job = await _authenticated(request, db.read(_read_owned_job, job_uuid, key_hash))
    if owner_id is None:
        raise await _refuse_key(request)
    await _count_request(request, owner_id)
    if job is None:
        raise not_found("job")
    return job


OwnedJob = Annotated[JobRecord, Depends(owned_job)]
