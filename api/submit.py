"""Creating a job from a checked upload: idempotency, the active-job limit, then the worker.

`worker.jobs.submit_job` writes the job directory and commits the row; the API enqueues after
that through ``app.state.enqueue`` (a lost enqueue leaves a queued row that the worker's sweeper
re-enqueues). The active-job count and the insert happen under a per-key Redis lock, so two
parallel submissions cannot both squeeze under the limit.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

from fastapi.concurrency import run_in_threadpool

from api.config import ApiSettings
from api.errors import ApiError
from api.ratelimit import SubmitLock, active_jobs_exceeded
from api.uploads import CheckedUpload
from store import repository
from store.db import session_scope
from store.models import ApiKey
from worker import jobs


@dataclass
class Submitted:
    job_id: uuid.UUID
    created: bool


def _conflict(key: str) -> ApiError:
    return ApiError(409, "idempotency_conflict", f"Idempotency-Key {key[:60]!r} was already "
                    "used with a different request body", field="Idempotency-Key")


def find_replay(settings: ApiSettings, owner: ApiKey, idempotency_key: str | None,
                fingerprint: str) -> uuid.UUID | None:
    """The job an earlier identical request made under this key (409 if the body differs)."""
    if idempotency_key is None:
        return None
    with session_scope(settings.database_url) as session:
        job = repository.find_job_by_idempotency_key(session, owner_id=owner.id,
                                                     idempotency_key=idempotency_key)
        if job is None:
            return None
        if job.request_checksum != fingerprint:
            raise _conflict(idempotency_key)
        return job.id


def _create(settings: ApiSettings, owner: ApiKey, checked: CheckedUpload,
            idempotency_key: str | None, fingerprint: str) -> Submitted:
    if settings.max_active_jobs > 0:
        with session_scope(settings.database_url) as session:
            active = repository.count_active_jobs(session, owner_id=owner.id)
        if active >= settings.max_active_jobs:
            raise active_jobs_exceeded(active, settings.max_active_jobs)
    try:
        job, created = jobs.submit_job(
            upload=checked.upload.path, kind=checked.kind, prompt=checked.prompt,
            options=checked.options, owner_id=owner.id,
            mask=checked.mask.path if checked.mask else None, idempotency_key=idempotency_key,
            request_checksum=fingerprint, settings=settings, enqueue=False)
    except repository.IdempotencyConflict:
        raise _conflict(idempotency_key or "") from None
    return Submitted(job.id, created)


async def submit(settings: ApiSettings, lock: SubmitLock, enqueue, owner: ApiKey,
                 checked: CheckedUpload, idempotency_key: str | None) -> Submitted:
    fingerprint = checked.fingerprint()
    replay = await run_in_threadpool(find_replay, settings, owner, idempotency_key, fingerprint)
    if replay is not None:
        return Submitted(replay, False)
    async with lock.hold(str(owner.id)):
        result = await run_in_threadpool(_create, settings, owner, checked, idempotency_key,
                                         fingerprint)
    if result.created:
        await run_in_threadpool(enqueue, result.job_id)
    return result
