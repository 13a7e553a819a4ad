"""``/v1/jobs``: submit, list, read, cancel, follow (server-sent events)."""

from __future__ import annotations

import functools
import shutil
import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session

from api.deps import CurrentKey, DatabaseDep, OwnedJob, SettingsDep
from api.errors import ApiError, not_found
from api.schemas import AUTH_ERRORS, CREATE_JOB_BODY, JobList, JobOut, JobStatusName, error_responses
from api.serialize import job_out, job_snapshot, job_url
from api.sse import job_events
from api.derived import check_corrections, check_derived_form, check_source, is_derived
from api.submit import JobRequest, check_contents, check_form, submit
from api.uploads import read_job_form
from store import repository
from store.repository import JobRecord
from worker import jobs

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

# One server-sent event; `data` is a JSON object like the `JobOut` fields status, stage, progress,
# message, queue_position and error.
SSE_EVENT_SCHEMA = {"type": "object", "required": ["event", "data"], "properties": {
    "event": {"type": "string", "enum": ["progress", "status", "error"]},
    "id": {"type": "string"},
    "data": {"type": "string", "contentMediaType": "application/json"}}}
_IDEMPOTENCY_PATTERN = r"^[\x21-\x7e]{1,200}$"


@router.post(
    "", status_code=202, response_model=JobOut, summary="Submit a drawing or a mesh",
    openapi_extra={"requestBody": CREATE_JOB_BODY},
    responses={202: {"description": "Accepted; poll the Location header",
                     "headers": {"Location": {"description": "the job's URL",
                                              "schema": {"type": "string"}}}},
               **error_responses(400, 404, 409, 413, 415, 422, 507, *AUTH_ERRORS)})
async def create_job(
    request: Request, response: Response, key: CurrentKey, settings: SettingsDep, db: DatabaseDep,
    idempotency_key: Annotated[str | None, Header(
        alias="Idempotency-Key", pattern=_IDEMPOTENCY_PATTERN,
        description="retry-safe submission: the same key and body return the original job",
        openapi_examples={"order": {"value": "order-2026-12-14-0042"}})] = None,
) -> JobOut:
    """Multipart form with `sketch` (PNG/JPEG/WebP) **or** `mesh` (GLB/glTF/OBJ/PLY), optional
    `mask`, a `prompt` and optional JSON `options`. Everything is checked before anything is
    stored; the job then runs init → optimize → secondary → render on the workers.

    With `from_job` (one of this key's succeeded jobs) instead of an upload: a **remix** (a new
    `prompt`, the same rig, no rigging) or, with a corrected `mask` and/or `joints` (the job's
    joints.json edited), a **correction** (its drawing rigged again). `options` left out are
    the source job's."""
    limits = settings.input_limits()
    tmpdir = Path(tempfile.mkdtemp(prefix="s2m-upload-"))
    try:
        form = await read_job_form(request, tmpdir, limits)
        checked: JobRequest
        if is_derived(form):
            checked = derived = check_derived_form(form, limits)
            await db.session(check_source, key, derived)
            await run_in_threadpool(check_corrections, derived, settings)
        else:
            checked = upload = check_form(form, limits)
            await run_in_threadpool(check_contents, upload)
        state = request.app.state
        result = await submit(db, settings, state.submit_lock, state.enqueue, key, checked,
                              idempotency_key, state.redis)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    body = await db.session(_read_job_out, result.job_id)
    response.headers["Location"] = job_url(result.job_id)
    if not result.created:
        response.headers["Idempotent-Replayed"] = "true"
    return body


def _read_job_out(session: Session, job_id) -> JobOut:
    job = repository.get_job_details(session, job_id=job_id)
    if job is None:  # deleted between the submit and this read
        raise not_found("job")
    return job_out(JobRecord.from_job(job, repository.queue_position(session, job=job)))


def _job_page(session: Session, owner_id, status, limit: int, cursor: str | None) -> JobList:
    try:
        page = repository.list_jobs(session, owner_id=owner_id, status=status, limit=limit,
                                    cursor=cursor)
    except ValueError:
        raise ApiError(422, "invalid_cursor", "the cursor is not one this API returned",
                       field="cursor") from None
    # With each job's stage runs: a reloaded page shows the stage times, not just "done".
    return JobList(data=[job_out(JobRecord.from_job(job, repository.queue_position(session, job=job)))
                         for job in page.jobs],
                   next_cursor=page.next_cursor)


@router.get("", response_model=JobList, summary="List this key's jobs, newest first",
            responses=error_responses(422, *AUTH_ERRORS))
async def list_jobs(
    key: CurrentKey, db: DatabaseDep,
    status: Annotated[list[JobStatusName] | None, Query(
        description="only these statuses (repeat the parameter for several)",
        openapi_examples={"active": {"value": ["queued", "running"]},
                          "done": {"value": ["succeeded"]}})] = None,
    limit: Annotated[int, Query(ge=1, le=100, openapi_examples={"page": {"value": 20}})] = 20,
    cursor: Annotated[str | None, Query(
        max_length=512, description="`next_cursor` of the previous page",
        openapi_examples={"next page": {"value": "WyIyMDI2LTEyLTE0VDA1OjAwOjAwKzAwOjAwIiwgIjBiOWEi"
                                                 "XQ"}})] = None,
) -> JobList:
    return await db.session(_job_page, key.id, status, limit, cursor)


@router.get("/{job_id}", response_model=JobOut, summary="Status, progress, timings, artifacts",
            responses=error_responses(404, 422, *AUTH_ERRORS))
async def get_job(job: OwnedJob) -> JobOut:
    return job_out(job)


@router.delete("/{job_id}", response_model=JobOut, summary="Cancel a job",
               responses=error_responses(404, 422, *AUTH_ERRORS))
async def cancel_job(job: OwnedJob, settings: SettingsDep, db: DatabaseDep) -> JobOut:
    """A queued job never starts; a running one stops at its next progress report. Canceling a
    finished job changes nothing and answers its current state."""
    await db.call(functools.partial(jobs.cancel, job_id=job.id, owner_id=job.owner_id, settings=settings))
    return await db.session(_read_job_out, job.id)


@router.get("/{job_id}/events", summary="Server-sent events of progress until the job ends",
            response_class=StreamingResponse,
            responses={200: {"description": "`progress` events while the job changes, then one "
                             "`status` event with the final state",
                             "content": {"text/event-stream": {
                                 "schema": SSE_EVENT_SCHEMA,
                                 "example": 'event: progress\nid: 1\ndata: {"status":"running",'
                                            '"stage":"optimize","progress":0.42}\n\n'}}},
                       **error_responses(404, 422, *AUTH_ERRORS)})
async def job_events_stream(job: OwnedJob, request: Request, settings: SettingsDep, db: DatabaseDep):
    job_id = job.id

    def read(session: Session) -> dict | None:
        row = repository.get_job(session, job_id=job_id)
        return None if row is None else job_snapshot(session, row)

    stream = job_events(lambda: db.session(read), request.is_disconnected,
                        poll_s=settings.events_poll_s, heartbeat_s=settings.events_heartbeat_s,
                        poll_max_s=settings.events_poll_max_s)
    return StreamingResponse(stream, media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
