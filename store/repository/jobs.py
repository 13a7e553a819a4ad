"""Job rows and their artifact rows: submitting, reading, listing, canceling, finishing, deleting."""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import json
import uuid
from collections.abc import Iterable, Sequence

from sqlalchemy import and_, delete, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, selectinload

from store.models import Artifact, Job, JobStatus, StageRun, utcnow
from store.repository._common import (ACTIVE_VALUES, ANY_OWNER, TERMINAL_VALUES, as_uuid, is_waiting,
                                      rowcount, waiting_ahead, waiting_clause)


class IdempotencyConflict(Exception):
    """The idempotency key was used before by the same owner for a different request."""

    def __init__(self, job: Job):
        super().__init__(f"idempotency key already used for job {job.id}")
        self.job = job


def create_job(session: Session, *, owner_id: uuid.UUID | None, prompt: str, options: dict,
               input_kind: str, input_name: str, input_checksum: str, mask_name: str | None = None,
               idempotency_key: str | None = None, request_checksum: str | None = None,
               job_id: uuid.UUID | None = None, source_job_id: uuid.UUID | None = None,
               mode: str = "new") -> tuple[Job, bool]:
    """Insert a queued job; returns (job, created).

    With an idempotency key already used by this owner, returns the original job and False when
    ``request_checksum`` matches, and raises `IdempotencyConflict` when it does not.
    """
    if idempotency_key is not None:
        existing = find_job_by_idempotency_key(session, owner_id=owner_id, idempotency_key=idempotency_key)
        if existing is not None:
            return _same_request(existing, request_checksum), False
    now = utcnow()
    job = Job(id=job_id or uuid.uuid4(), owner_id=owner_id, prompt=prompt, options=options,
              input_kind=input_kind, input_name=input_name, input_checksum=input_checksum,
              mask_name=mask_name, idempotency_key=idempotency_key, request_checksum=request_checksum,
              source_job_id=source_job_id, mode=mode,
              status=JobStatus.queued.value, progress=0.0, message="queued", attempts=0, task_ids=[],
              created_at=now, updated_at=now)
    try:
        with session.begin_nested():
            session.add(job)
    except IntegrityError:
        # Another request with the same key won the race between our SELECT and INSERT.
        if idempotency_key is None:
            raise
        existing = find_job_by_idempotency_key(session, owner_id=owner_id, idempotency_key=idempotency_key)
        if existing is None:
            raise
        return _same_request(existing, request_checksum), False
    return job, True


def _same_request(job: Job, request_checksum: str | None) -> Job:
    if job.request_checksum != request_checksum:
        raise IdempotencyConflict(job)
    return job


def find_job_by_idempotency_key(session: Session, *, owner_id: uuid.UUID | None,
                                idempotency_key: str) -> Job | None:
    owner = Job.owner_id.is_(None) if owner_id is None else Job.owner_id == as_uuid(owner_id)
    return session.scalar(select(Job).where(owner, Job.idempotency_key == idempotency_key))


def get_job(session: Session, *, job_id: uuid.UUID | str, owner_id=ANY_OWNER) -> Job | None:
    """The job, or None when it does not exist or belongs to another owner (no id leaks)."""
    try:
        job = session.get(Job, as_uuid(job_id), populate_existing=True)
    except ValueError:
        return None
    if job is None:
        return None
    if owner_id is not ANY_OWNER and (owner_id is None or job.owner_id != as_uuid(owner_id)):
        return None
    return job


@dataclasses.dataclass
class JobPage:
    jobs: list[Job]
    next_cursor: str | None


def _encode_cursor(job: Job) -> str:
    raw = json.dumps([job.created_at.isoformat(), str(job.id)]).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[dt.datetime, uuid.UUID]:
    """Raises ValueError for a cursor this module did not make."""
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        created, job_id = json.loads(raw)
        created_at = dt.datetime.fromisoformat(created)
        if created_at.tzinfo is None:
            raise ValueError("naive time")
        return created_at, uuid.UUID(job_id)
    except (ValueError, TypeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError("invalid cursor") from exc


def list_jobs(session: Session, *, owner_id: uuid.UUID | None, status: str | Sequence[str] | None = None,
              limit: int = 20, cursor: str | None = None) -> JobPage:
    """The owner's jobs, newest first, ``limit`` at a time; pass ``next_cursor`` back for more."""
    limit = max(1, min(int(limit), 200))
    owner = Job.owner_id.is_(None) if owner_id is None else Job.owner_id == as_uuid(owner_id)
    # Artifacts and stage runs in two more statements, not two per job.
    query = select(Job).where(owner).options(selectinload(Job.artifacts), selectinload(Job.stage_runs))
    if status is not None:
        statuses = [status] if isinstance(status, str) else list(status)
        query = query.where(or_(*(_shown_status_is(JobStatus(s)) for s in statuses)))
    if cursor:
        created_at, last_id = decode_cursor(cursor)
        query = query.where(or_(Job.created_at < created_at,
                                and_(Job.created_at == created_at, Job.id < last_id)))
    rows = list(session.scalars(query.order_by(Job.created_at.desc(), Job.id.desc()).limit(limit + 1)))
    more = len(rows) > limit
    rows = rows[:limit]
    return JobPage(jobs=rows, next_cursor=_encode_cursor(rows[-1]) if more and rows else None)


def _shown_status_is(status: JobStatus):
    """SQL: the job's status as the API shows it is ``status`` (waiting jobs show queued)."""
    waiting = waiting_clause(Job.__table__, utcnow())
    if status is JobStatus.queued:
        return waiting
    if status is JobStatus.running:
        return and_(Job.status == status.value, ~waiting)
    return Job.status == status.value


def count_active_jobs(session: Session, *, owner_id: uuid.UUID) -> int:
    return session.scalar(select(func.count()).select_from(Job).where(
        Job.owner_id == as_uuid(owner_id), Job.status.in_(ACTIVE_VALUES))) or 0


def count_jobs_by_status(session: Session) -> dict[str, int]:
    counts = {s.value: 0 for s in JobStatus}
    for status, count in session.execute(select(Job.status, func.count()).group_by(Job.status)):
        counts[status] = count
    return counts


def queue_position(session: Session, *, job: Job) -> int | None:
    """1 + the number of jobs waiting for a worker that began waiting before this one; None
    unless it waits (`_common.is_waiting`: queued, or running between stages)."""
    now = utcnow()
    if not is_waiting(job.status, job.lease_token, job.lease_expires_at, now):
        return None
    jobs = Job.__table__
    mine = select(jobs).where(jobs.c.id == job.id).subquery("mine")
    ahead = session.scalar(select(waiting_ahead(mine, jobs.alias("ahead"), now)).select_from(mine))
    return int(ahead or 0) + 1


def list_artifacts(session: Session, *, job_id: uuid.UUID | str) -> list[Artifact]:
    return list(session.scalars(select(Artifact).where(Artifact.job_id == as_uuid(job_id))
                                .order_by(Artifact.name)))


def get_artifact(session: Session, *, job_id: uuid.UUID | str, name: str) -> Artifact | None:
    return session.get(Artifact, (as_uuid(job_id), name))


def cancel_job(session: Session, *, job_id: uuid.UUID | str, owner_id=ANY_OWNER) -> tuple[Job | None, bool]:
    """Mark a queued or running job canceled; returns (job, changed). A running stage notices at
    its next progress callback. Canceling a finished job changes nothing."""
    job = get_job(session, job_id=job_id, owner_id=owner_id)
    if job is None:
        return None, False
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == job.id, Job.status.in_(ACTIVE_VALUES)).values(
        status=JobStatus.canceled.value, message="canceled", finished_at=now, updated_at=now))
    changed = rowcount(result) == 1
    session.refresh(job)
    return job, changed


def mark_enqueued(session: Session, *, job_id: uuid.UUID | str, task_ids: list[str], queue: str) -> None:
    now = utcnow()
    session.execute(update(Job).where(Job.id == as_uuid(job_id)).values(
        task_ids=list(task_ids), queue=queue, enqueued_at=now, updated_at=now))


def record_artifacts(session: Session, *, job_id: uuid.UUID | str, stage: str | None, infos) -> None:
    """Insert or update artifact rows from `ArtifactInfo`s."""
    job_uuid = as_uuid(job_id)
    for info in infos:
        row = session.get(Artifact, (job_uuid, info.name))
        if row is None:
            row = Artifact(job_id=job_uuid, name=info.name)
            session.add(row)
        row.stage, row.size, row.media_type, row.checksum = stage, info.size, info.media_type, info.checksum
        row.created_at = utcnow()
    session.flush()


def mark_succeeded(session: Session, *, job_id: uuid.UUID | str) -> bool:
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == as_uuid(job_id), Job.status.not_in(TERMINAL_VALUES)).values(
        status=JobStatus.succeeded.value, progress=1.0, message="done", finished_at=now, updated_at=now,
        lease_token=None, lease_expires_at=None))
    return rowcount(result) == 1


def mark_failed(session: Session, *, job_id: uuid.UUID | str, code: str, message: str) -> bool:
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == as_uuid(job_id), Job.status.not_in(TERMINAL_VALUES)).values(
        status=JobStatus.failed.value, error_code=code[:64], error_message=message[:2000],
        message=f"failed: {code}"[:200], finished_at=now, updated_at=now,
        lease_token=None, lease_expires_at=None))
    return rowcount(result) == 1


def jobs_created_before(session: Session, *, cutoff: dt.datetime, statuses: Iterable[str] | None = None,
                        limit: int = 500) -> list[Job]:
    query = select(Job).where(Job.created_at < cutoff)
    if statuses is not None:
        query = query.where(Job.status.in_(list(statuses)))
    return list(session.scalars(query.order_by(Job.created_at).limit(limit)))


def delete_job(session: Session, *, job_id: uuid.UUID | str) -> None:
    job_uuid = as_uuid(job_id)
    session.execute(delete(Artifact).where(Artifact.job_id == job_uuid))
    session.execute(delete(StageRun).where(StageRun.job_id == job_uuid))
    session.execute(delete(Job).where(Job.id == job_uuid))


def existing_job_ids(session: Session, *, job_ids: Iterable[str]) -> set[str]:
    ids = [as_uuid(j) for j in job_ids]
    found: set[str] = set()
    for start in range(0, len(ids), 500):
        chunk = ids[start:start + 500]
        found.update(str(j) for j in session.scalars(select(Job.id).where(Job.id.in_(chunk))))
    return found


def release_idempotency_key(session: Session, *, job_id: uuid.UUID | str) -> None:
    """Forget a job's idempotency key (it outlived ``idempotency_ttl_s``): the key may be reused."""
    session.execute(update(Job).where(Job.id == as_uuid(job_id)).values(idempotency_key=None))
