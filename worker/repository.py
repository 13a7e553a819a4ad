"""Every query the API and the tasks run against the job store.

Functions take an explicit `Session` and keyword-only arguments; they flush but never commit (the
caller's `session_scope` decides). State changes that can race (lease, progress, cancel, sweeper)
are single conditional UPDATEs, so two processes can never both win.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import hashlib
import json
import secrets
import uuid
from collections.abc import Iterable, Sequence

from sqlalchemy import (Connection, and_, bindparam, case, delete, func, literal_column, null, or_, select,
                        type_coerce, union_all, update)
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from worker.models import (ACTIVE_STATUSES, TERMINAL_STATUSES, ApiKey, Artifact, Job, JobStatus,
                           StageOutcome, StageRun, UTCDateTime, utcnow)

TOKEN_PREFIX = "s2m_"
_TERMINAL = [s.value for s in TERMINAL_STATUSES]
_ACTIVE = [s.value for s in ACTIVE_STATUSES]


class _AnyOwner:
    def __repr__(self) -> str:
        return "ANY_OWNER"


ANY_OWNER = _AnyOwner()  # internal callers (tasks, sweeper) that need no ownership check


class IdempotencyConflict(Exception):
    """The idempotency key was used before by the same owner for a different request."""

    def __init__(self, job: Job):
        super().__init__(f"idempotency key already used for job {job.id}")
        self.job = job


def _uuid(value: uuid.UUID | str) -> uuid.UUID:
    return value if isinstance(value, uuid.UUID) else uuid.UUID(str(value))


# --- api keys -------------------------------------------------------------------------------------

def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_api_key(session: Session, *, name: str = "") -> tuple[ApiKey, str]:
    """A new key; returns the row and the token, which is shown once and stored only hashed."""
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    key = ApiKey(name=name[:200], key_hash=hash_token(token), prefix=token[:12])
    session.add(key)
    session.flush()
    return key, token


def authenticate_api_key(session: Session, *, token: str, touch: bool = False) -> ApiKey | None:
    """The active (not revoked) key whose token this is, else None."""
    if not token:
        return None
    key = get_active_key(session, key_hash=hash_token(token))
    if key is None:
        return None
    if touch:
        key.last_used_at = utcnow()
        session.flush()
    return key


def get_active_key(session: Session, *, key_hash: str) -> ApiKey | None:
    """The active key whose token hashes to ``key_hash``, else None."""
    return session.scalar(select(ApiKey).where(ApiKey.key_hash == key_hash,
                                               ApiKey.revoked_at.is_(None)))


def get_api_key(session: Session, *, key_id: uuid.UUID | str) -> ApiKey | None:
    return session.get(ApiKey, _uuid(key_id))


def list_api_keys(session: Session, *, include_revoked: bool = True) -> list[ApiKey]:
    query = select(ApiKey).order_by(ApiKey.created_at, ApiKey.id)
    if not include_revoked:
        query = query.where(ApiKey.revoked_at.is_(None))
    return list(session.scalars(query))


def revoke_api_key(session: Session, *, key: str) -> ApiKey | None:
    """Revoke by id or by the displayed prefix (must be unambiguous); None when nothing matched."""
    try:
        found = [session.get(ApiKey, uuid.UUID(key))]
    except ValueError:
        found = list(session.scalars(select(ApiKey).where(ApiKey.prefix == key)))
    found = [k for k in found if k is not None]
    if len(found) != 1:
        return None
    if found[0].revoked_at is None:
        found[0].revoked_at = utcnow()
        session.flush()
    return found[0]


# --- creating and reading jobs ----------------------------------------------------------------------

def create_job(session: Session, *, owner_id: uuid.UUID | None, prompt: str, options: dict,
               input_kind: str, input_name: str, input_checksum: str, mask_name: str | None = None,
               idempotency_key: str | None = None, request_checksum: str | None = None,
               job_id: uuid.UUID | None = None) -> tuple[Job, bool]:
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
    owner = Job.owner_id.is_(None) if owner_id is None else Job.owner_id == _uuid(owner_id)
    return session.scalar(select(Job).where(owner, Job.idempotency_key == idempotency_key))


def get_job(session: Session, *, job_id: uuid.UUID | str, owner_id=ANY_OWNER) -> Job | None:
    """The job, or None when it does not exist or belongs to another owner (no id leaks)."""
    try:
        job = session.get(Job, _uuid(job_id), populate_existing=True)
    except ValueError:
        return None
    if job is None:
        return None
    if owner_id is not ANY_OWNER and (owner_id is None or job.owner_id != _uuid(owner_id)):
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
    owner = Job.owner_id.is_(None) if owner_id is None else Job.owner_id == _uuid(owner_id)
    query = select(Job).where(owner)
    if status is not None:
        statuses = [status] if isinstance(status, str) else list(status)
        query = query.where(Job.status.in_([JobStatus(s).value for s in statuses]))
    if cursor:
        created_at, last_id = decode_cursor(cursor)
        query = query.where(or_(Job.created_at < created_at,
                                and_(Job.created_at == created_at, Job.id < last_id)))
    rows = list(session.scalars(query.order_by(Job.created_at.desc(), Job.id.desc()).limit(limit + 1)))
    more = len(rows) > limit
    rows = rows[:limit]
    return JobPage(jobs=rows, next_cursor=_encode_cursor(rows[-1]) if more and rows else None)


def count_active_jobs(session: Session, *, owner_id: uuid.UUID) -> int:
    return session.scalar(select(func.count()).select_from(Job).where(
        Job.owner_id == _uuid(owner_id), Job.status.in_(_ACTIVE))) or 0


def count_jobs_by_status(session: Session) -> dict[str, int]:
    counts = {s.value: 0 for s in JobStatus}
    for status, count in session.execute(select(Job.status, func.count()).group_by(Job.status)):
        counts[status] = count
    return counts


def queue_position(session: Session, *, job: Job) -> int | None:
    """1 + the number of queued jobs created before this one; None unless it is queued."""
    if job.status != JobStatus.queued.value:
        return None
    ahead = session.scalar(select(func.count()).select_from(Job).where(
        Job.status == JobStatus.queued.value,
        or_(Job.created_at < job.created_at, and_(Job.created_at == job.created_at, Job.id < job.id))))
    return int(ahead or 0) + 1


def stage_history(session: Session, *, job_id: uuid.UUID | str) -> list[StageRun]:
    """Every stage attempt of the job, oldest first (per-stage timings for the API)."""
    return list(session.scalars(select(StageRun).where(StageRun.job_id == _uuid(job_id))
                                .order_by(StageRun.id)))


def list_artifacts(session: Session, *, job_id: uuid.UUID | str) -> list[Artifact]:
    return list(session.scalars(select(Artifact).where(Artifact.job_id == _uuid(job_id))
                                .order_by(Artifact.name)))


def get_artifact(session: Session, *, job_id: uuid.UUID | str, name: str) -> Artifact | None:
    return session.get(Artifact, (_uuid(job_id), name))


# --- changing jobs ---------------------------------------------------------------------------------

def cancel_job(session: Session, *, job_id: uuid.UUID | str, owner_id=ANY_OWNER) -> tuple[Job | None, bool]:
    """Mark a queued or running job canceled; returns (job, changed). A running stage notices at
    its next progress callback. Canceling a finished job changes nothing."""
    job = get_job(session, job_id=job_id, owner_id=owner_id)
    if job is None:
        return None, False
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == job.id, Job.status.in_(_ACTIVE)).values(
        status=JobStatus.canceled.value, message="canceled", finished_at=now, updated_at=now))
    changed = result.rowcount == 1
    session.refresh(job)
    return job, changed


def mark_enqueued(session: Session, *, job_id: uuid.UUID | str, task_ids: list[str], queue: str) -> None:
    now = utcnow()
    session.execute(update(Job).where(Job.id == _uuid(job_id)).values(
        task_ids=list(task_ids), queue=queue, enqueued_at=now, updated_at=now))


def claim_stale_queued(session: Session, *, job_id: uuid.UUID | str, enqueued_before: dt.datetime) -> bool:
    """Take the right to re-enqueue a queued job (the sweeper); only one caller gets True."""
    now = utcnow()
    result = session.execute(update(Job).where(
        Job.id == _uuid(job_id), Job.status == JobStatus.queued.value, _stale(enqueued_before)).values(
        enqueued_at=now, updated_at=now))
    return result.rowcount == 1


def stale_queued_jobs(session: Session, *, enqueued_before: dt.datetime, limit: int = 100) -> list[Job]:
    """Queued jobs enqueued (or, never enqueued, created) before the given time."""
    return list(session.scalars(select(Job).where(Job.status == JobStatus.queued.value,
                                                  _stale(enqueued_before))
                                .order_by(Job.created_at).limit(limit)))


def _stale(before: dt.datetime):
    # A row between its commit and its enqueue has no enqueued_at yet: judge it by its age.
    return or_(and_(Job.enqueued_at.is_(None), Job.created_at < before), Job.enqueued_at < before)


def stalled_running_jobs(session: Session, *, updated_before: dt.datetime, limit: int = 100) -> list[Job]:
    """Running jobs between stages (no attempt running, no live lease) untouched since the given
    time: their next stage's message may be lost."""
    now = utcnow()
    attempt_running = select(StageRun.id).where(StageRun.job_id == Job.id,
                                                StageRun.outcome == StageOutcome.running.value).exists()
    return list(session.scalars(select(Job).where(
        Job.status == JobStatus.running.value, Job.updated_at < updated_before,
        or_(Job.lease_token.is_(None), Job.lease_expires_at < now), ~attempt_running)
        .order_by(Job.updated_at).limit(limit)))


def claim_stalled_running(session: Session, *, job_id: uuid.UUID | str, updated_before: dt.datetime) -> bool:
    """Take the right to re-enqueue a stalled running job; only one caller gets True."""
    result = session.execute(update(Job).where(
        Job.id == _uuid(job_id), Job.status == JobStatus.running.value,
        Job.updated_at < updated_before).values(updated_at=utcnow()))
    return result.rowcount == 1


def finished_stages(session: Session, *, job_id: uuid.UUID | str) -> set[str]:
    """Stages with a succeeded (or skipped: already done) attempt."""
    return set(session.scalars(select(StageRun.stage).where(
        StageRun.job_id == _uuid(job_id),
        StageRun.outcome.in_([StageOutcome.succeeded.value, StageOutcome.skipped.value]))))


def acquire_lease(session: Session, *, job_id: uuid.UUID | str, token: str, seconds: float) -> bool:
    """Take the job's lease unless a live one is held by someone else or the job has ended."""
    now = utcnow()
    result = session.execute(update(Job).where(
        Job.id == _uuid(job_id), Job.status.not_in(_TERMINAL),
        or_(Job.lease_token.is_(None), Job.lease_token == token, Job.lease_expires_at < now)).values(
        lease_token=token, lease_expires_at=now + dt.timedelta(seconds=seconds), updated_at=now))
    return result.rowcount == 1


def renew_lease(session: Session, *, job_id: uuid.UUID | str, token: str, seconds: float) -> bool:
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == _uuid(job_id), Job.lease_token == token).values(
        lease_expires_at=now + dt.timedelta(seconds=seconds)))
    return result.rowcount == 1


def release_lease(session: Session, *, job_id: uuid.UUID | str, token: str) -> None:
    session.execute(update(Job).where(Job.id == _uuid(job_id), Job.lease_token == token).values(
        lease_token=None, lease_expires_at=None))


def stage_attempts(session: Session, *, job_id: uuid.UUID | str, stage: str) -> int:
    return session.scalar(select(func.count()).select_from(StageRun).where(
        StageRun.job_id == _uuid(job_id), StageRun.stage == stage)) or 0


def unfinished_attempts(session: Session, *, job_id: uuid.UUID | str, stage: str) -> int:
    """Attempts of ``stage`` that never finished (their worker died or was killed)."""
    return session.scalar(select(func.count()).select_from(StageRun).where(
        StageRun.job_id == _uuid(job_id), StageRun.stage == stage,
        StageRun.outcome.in_([StageOutcome.running.value, StageOutcome.lost.value]))) or 0


def close_unfinished_attempts(session: Session, *, job_id: uuid.UUID | str, outcome: StageOutcome,
                              error_code: str) -> None:
    session.execute(update(StageRun).where(
        StageRun.job_id == _uuid(job_id), StageRun.outcome == StageOutcome.running.value).values(
        outcome=outcome.value, finished_at=utcnow(), error_code=error_code))


def later_stage_started(session: Session, *, job_id: uuid.UUID | str, stages: Iterable[str]) -> bool:
    """Whether any of ``stages`` (those after the caller's) has a recorded attempt."""
    stages = list(stages)
    if not stages:
        return False
    return bool(session.scalar(select(func.count()).select_from(StageRun).where(
        StageRun.job_id == _uuid(job_id), StageRun.stage.in_(stages))))


def start_stage(session: Session, *, job_id: uuid.UUID | str, stage: str, worker_host: str,
                task_id: str | None, progress: float, token: str, skipped: bool = False) -> StageRun:
    """Record a stage attempt and show the job running it. The caller holds the lease.

    ``skipped`` records a delivery that found the stage's artifacts already there: it is history
    (finished at once), not work, and does not count as an attempt of the job.
    """
    job_uuid = _uuid(job_id)
    now = utcnow()
    # An attempt that never finished belonged to a worker that died: say so in the history.
    session.execute(update(StageRun).where(
        StageRun.job_id == job_uuid, StageRun.outcome == StageOutcome.running.value).values(
        outcome=StageOutcome.lost.value, finished_at=now, error_code="worker_lost"))
    attempt = stage_attempts(session, job_id=job_uuid, stage=stage) + 1
    session.execute(update(Job).where(Job.id == job_uuid, Job.lease_token == token).values(
        status=JobStatus.running.value, stage=stage, progress=progress,
        message=f"{stage}: already done" if skipped else f"{stage}: starting",
        attempts=Job.attempts + (0 if skipped else 1), started_at=func.coalesce(Job.started_at, now),
        updated_at=now))
    run = StageRun(job_id=job_uuid, stage=stage, attempt=attempt, worker_host=worker_host[:200],
                   task_id=task_id, started_at=now, finished_at=now if skipped else None,
                   outcome=(StageOutcome.skipped if skipped else StageOutcome.running).value)
    session.add(run)
    session.flush()
    return run


def finish_stage(session: Session, *, run_id: int, outcome: StageOutcome,
                 error_code: str | None = None) -> None:
    session.execute(update(StageRun).where(StageRun.id == run_id).values(
        outcome=outcome.value, error_code=error_code, finished_at=utcnow()))


def write_progress(session: Session, *, job_id: uuid.UUID | str, token: str, progress: float,
                   message: str, lease_seconds: float) -> str | None:
    """Store progress (and renew the lease) while the job is running under ``token``; returns the
    job's current status, so the caller learns about a cancel from the same round trip, or
    ``"lease_lost"`` when another delivery now holds the lease (None: the job was deleted)."""
    job_uuid = _uuid(job_id)
    now = utcnow()
    result = session.execute(update(Job).where(
        Job.id == job_uuid, Job.lease_token == token, Job.status == JobStatus.running.value).values(
        progress=min(max(float(progress), 0.0), 1.0), message=message[:200], updated_at=now,
        lease_expires_at=now + dt.timedelta(seconds=lease_seconds)))
    if result.rowcount == 1:
        return JobStatus.running.value
    status = session.scalar(select(Job.status).where(Job.id == job_uuid))
    # Still running, but under another delivery's lease: ours lapsed and was taken over.
    return "lease_lost" if status == JobStatus.running.value else status


def record_artifacts(session: Session, *, job_id: uuid.UUID | str, stage: str | None, infos) -> None:
    """Insert or update artifact rows from `ArtifactInfo`s."""
    job_uuid = _uuid(job_id)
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
    result = session.execute(update(Job).where(Job.id == _uuid(job_id), Job.status.not_in(_TERMINAL)).values(
        status=JobStatus.succeeded.value, progress=1.0, message="done", finished_at=now, updated_at=now,
        lease_token=None, lease_expires_at=None))
    return result.rowcount == 1


def mark_failed(session: Session, *, job_id: uuid.UUID | str, code: str, message: str) -> bool:
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == _uuid(job_id), Job.status.not_in(_TERMINAL)).values(
        status=JobStatus.failed.value, error_code=code[:64], error_message=message[:2000],
        message=f"failed: {code}"[:200], finished_at=now, updated_at=now,
        lease_token=None, lease_expires_at=None))
    return result.rowcount == 1


def overdue_running_jobs(session: Session, *, now: dt.datetime, hard_limits: dict[str, float],
                         default_limit: float) -> list[tuple[Job, StageRun]]:
    """Running jobs whose current attempt has outlived its stage's hard limit and whose lease is not
    being renewed (no live worker holds it)."""
    rows = session.execute(select(Job, StageRun).join(StageRun, StageRun.job_id == Job.id).where(
        Job.status == JobStatus.running.value, StageRun.outcome == StageOutcome.running.value,
        or_(Job.lease_expires_at.is_(None), Job.lease_expires_at < now)))
    overdue = []
    for job, run in rows:
        limit = float(hard_limits.get(run.stage, default_limit))
        if (now - run.started_at).total_seconds() > limit:
            overdue.append((job, run))
    return overdue


def jobs_created_before(session: Session, *, cutoff: dt.datetime, statuses: Iterable[str] | None = None,
                        limit: int = 500) -> list[Job]:
    query = select(Job).where(Job.created_at < cutoff)
    if statuses is not None:
        query = query.where(Job.status.in_(list(statuses)))
    return list(session.scalars(query.order_by(Job.created_at).limit(limit)))


def delete_job(session: Session, *, job_id: uuid.UUID | str) -> None:
    job_uuid = _uuid(job_id)
    session.execute(delete(Artifact).where(Artifact.job_id == job_uuid))
    session.execute(delete(StageRun).where(StageRun.job_id == job_uuid))
    session.execute(delete(Job).where(Job.id == job_uuid))


def existing_job_ids(session: Session, *, job_ids: Iterable[str]) -> set[str]:
    ids = [_uuid(j) for j in job_ids]
    found: set[str] = set()
    for start in range(0, len(ids), 500):
        chunk = ids[start:start + 500]
        found.update(str(j) for j in session.scalars(select(Job.id).where(Job.id.in_(chunk))))
    return found


# --- used by the API ---

def ping(session: Session) -> None:
    """One round trip to the database (readiness checks); raises when it is unreachable."""
    session.execute(select(1))


def finished_stage_seconds(session: Session, *, since: dt.datetime,
                           limit: int = 10000) -> dict[str, list[float]]:
    """Wall seconds of stage runs that succeeded since ``since``, per stage (for metrics)."""
    rows = session.execute(select(StageRun.stage, StageRun.started_at, StageRun.finished_at).where(
        StageRun.outcome == StageOutcome.succeeded.value, StageRun.finished_at.is_not(None),
        StageRun.finished_at >= since).order_by(StageRun.id.desc()).limit(limit))
    seconds: dict[str, list[float]] = {}
    for stage, started, finished in rows:
        seconds.setdefault(stage, []).append((finished - started).total_seconds())
    return seconds


@dataclasses.dataclass(frozen=True, slots=True)
class ArtifactRecord:
    name: str
    size: int
    media_type: str
    checksum: str


@dataclasses.dataclass(frozen=True, slots=True)
class StageRunRecord:
    id: int
    stage: str
    attempt: int
    outcome: str
    started_at: dt.datetime
    finished_at: dt.datetime | None

    @property
    def seconds(self) -> float | None:
        return None if self.finished_at is None else (self.finished_at - self.started_at).total_seconds()


@dataclasses.dataclass(frozen=True, slots=True)
class JobRecord:
    """What the API shows of a job: plain values read without the ORM (the polling hot path
    pays for SQL, not for object identity), with its artifacts and stage runs."""

    id: uuid.UUID
    owner_id: uuid.UUID | None
    status: str
    stage: str | None
    progress: float
    message: str
    prompt: str
    input_kind: str
    options: dict
    attempts: int
    error_code: str | None
    error_message: str | None
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    queue_position: int | None  # 1-based while queued, else None
    artifacts: tuple[ArtifactRecord, ...]
    stage_runs: tuple[StageRunRecord, ...]  # oldest first

    @property
    def is_terminal(self) -> bool:
        return JobStatus(self.status).is_terminal

    @classmethod
    def from_job(cls, job: Job, queue_position: int | None, *, with_history: bool = True) -> "JobRecord":
        """From an ORM row (paths that already hold one: listing, submit, cancel)."""
        runs = sorted(job.stage_runs, key=lambda r: r.id) if with_history else []
        return cls(**{f: getattr(job, f) for f in _JOB_FIELDS}, queue_position=queue_position,
                   artifacts=tuple(ArtifactRecord(a.name, a.size, a.media_type, a.checksum)
                                   for a in job.artifacts),
                   stage_runs=tuple(StageRunRecord(r.id, r.stage, r.attempt, r.outcome,
                                                   r.started_at, r.finished_at) for r in runs))


_JOB_FIELDS = ("id", "owner_id", "status", "stage", "progress", "message", "prompt", "input_kind",
               "options", "attempts", "error_code", "error_message", "created_at", "started_at",
               "finished_at")


def _owned_job_statements():
    """The three statements of `read_owned_job`, built once (building is most of a small
    statement's cost; execution then reuses the compiled form)."""
    jobs, keys = Job.__table__, ApiKey.__table__
    artifacts, runs = Artifact.__table__, StageRun.__table__
    ahead = jobs.alias("ahead")
    queued_before = (select(func.count()).select_from(ahead).where(
        ahead.c.status == JobStatus.queued.value,
        or_(ahead.c.created_at < jobs.c.created_at,
            and_(ahead.c.created_at == jobs.c.created_at, ahead.c.id < jobs.c.id)))
        .correlate(jobs).scalar_subquery())
    position = case((jobs.c.status == JobStatus.queued.value, queued_before + 1), else_=None)
    active_key = and_(keys.c.key_hash == bindparam("key_hash"), keys.c.revoked_at.is_(None))
    job = (select(*(jobs.c[f] for f in _JOB_FIELDS), position.label("queue_position"))
           .join_from(jobs, keys, keys.c.id == jobs.c.owner_id)
           .where(jobs.c.id == bindparam("job_id"), active_key))
    key = select(keys.c.id).where(active_key)
    # Artifacts and stage runs in one statement: a UNION ALL of rows shaped
    # (kind, id, name|stage, size|attempt, media_type|outcome, checksum, started_at, finished_at).
    no_time = type_coerce(null(), UTCDateTime)
    files = select(literal_column("'artifact'").label("kind"), literal_column("0").label("id"),
                   artifacts.c.name,
                   artifacts.c.size, artifacts.c.media_type, artifacts.c.checksum,
                   no_time.label("started_at"), no_time.label("finished_at")
                   ).where(artifacts.c.job_id == bindparam("job_id"))
    history = select(literal_column("'run'"), runs.c.id, runs.c.stage, runs.c.attempt,
                     runs.c.outcome, literal_column("''"), runs.c.started_at, runs.c.finished_at
                     ).where(runs.c.job_id == bindparam("job_id"))
    return job, key, union_all(files, history)


_OWNED_JOB, _ACTIVE_KEY_ID, _JOB_CHILDREN = _owned_job_statements()


def read_owned_job(connection: Connection, *, job_id: uuid.UUID,
                   key_hash: str) -> tuple[uuid.UUID | None, JobRecord | None]:
    """The job when the active key whose token hashes to ``key_hash`` owns it.

    Returns (the key's id or None when no active key has that hash, the record or None when that
    key owns no such job): authentication and the ownership check in one query, then the
    artifacts and stage runs in a second. Core statements on a plain connection: this is the
    read every polling client repeats, and the ORM's per-row work was most of its cost.
    """
    row = connection.execute(_OWNED_JOB, {"job_id": job_id, "key_hash": key_hash}).first()
    if row is None:
        return connection.scalar(_ACTIVE_KEY_ID, {"key_hash": key_hash}), None
    artifacts, runs = [], []
    for kind, run_id, name, number, label, checksum, started, finished in connection.execute(
            _JOB_CHILDREN, {"job_id": job_id}):
        if kind == "artifact":
            artifacts.append(ArtifactRecord(name, number, label, checksum))
        else:
            runs.append(StageRunRecord(run_id, name, number, label, started, finished))
    record = JobRecord(**row._mapping, artifacts=tuple(sorted(artifacts, key=lambda a: a.name)),
                       stage_runs=tuple(sorted(runs, key=lambda r: r.id)))
    return record.owner_id, record


def get_job_details(session: Session, *, job_id: uuid.UUID | str, owner_id=ANY_OWNER) -> Job | None:
    """Like `get_job`, with its artifacts and stage runs joined into the same query (one round
    trip for the API's most frequent read)."""
    from sqlalchemy.orm import joinedload

    try:
        query = select(Job).where(Job.id == _uuid(job_id))
    except ValueError:
        return None
    if owner_id is not ANY_OWNER:
        if owner_id is None:
            return None
        query = query.where(Job.owner_id == _uuid(owner_id))
    query = query.options(joinedload(Job.artifacts), joinedload(Job.stage_runs))
    result = session.execute(query.execution_options(populate_existing=True))
    return result.unique().scalar_one_or_none()


# --- attempt leases and recovery -------------------------------------------------------------------

def set_attempt_lease(session: Session, *, run_id: int, token: str, seconds: float) -> None:
    """Give a new attempt the delivery's lease (called right after `start_stage`)."""
    session.execute(update(StageRun).where(StageRun.id == run_id).values(
        lease_token=token, lease_expires_at=utcnow() + dt.timedelta(seconds=seconds)))


def renew_attempt_lease(session: Session, *, job_id: uuid.UUID | str, run_id: int | None, token: str,
                        seconds: float) -> bool:
    """The heartbeat: extend the job's lease and its running attempt's; False once either was
    taken away (the sweeper declared the attempt lost, or another delivery took the job)."""
    expires = utcnow() + dt.timedelta(seconds=seconds)
    held = session.execute(update(Job).where(Job.id == _uuid(job_id), Job.lease_token == token).values(
        lease_expires_at=expires)).rowcount == 1
    if run_id is None:
        return held
    attempt = session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.lease_token == token,
        StageRun.outcome == StageOutcome.running.value).values(lease_expires_at=expires)).rowcount == 1
    return held and attempt


def fence_attempt(session: Session, *, job_id: uuid.UUID | str, run_id: int | None, token: str,
                  seconds: float) -> bool:
    """The commit fence: True while the attempt is still running under ``token`` and the job is
    still running under the same lease. The UPDATE locks the job's row (PostgreSQL; SQLite locks
    the database) until the caller's transaction ends, so no other delivery can take the lease
    while this one moves its files in and records them."""
    expires = utcnow() + dt.timedelta(seconds=seconds)
    job = session.execute(update(Job).where(
        Job.id == _uuid(job_id), Job.lease_token == token, Job.status == JobStatus.running.value).values(
        lease_expires_at=expires, updated_at=utcnow())).rowcount == 1
    if not job or run_id is None:
        return job
    return session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.lease_token == token,
        StageRun.outcome == StageOutcome.running.value).values(lease_expires_at=expires)).rowcount == 1


@dataclasses.dataclass(frozen=True, slots=True)
class LostAttempt:
    job_id: uuid.UUID
    run_id: int
    stage: str
    token: str | None
    started_at: dt.datetime
    options: dict


def lapsed_attempts(session: Session, *, expired_before: dt.datetime, limit: int = 100) -> list[LostAttempt]:
    """Running attempts of running jobs whose lease lapsed before the given time (their worker
    stopped renewing: the host died, or lost the database for longer than the lease)."""
    rows = session.execute(select(StageRun.job_id, StageRun.id, StageRun.stage, StageRun.lease_token,
                                  StageRun.started_at, Job.options)
                           .join(Job, Job.id == StageRun.job_id).where(
        StageRun.outcome == StageOutcome.running.value, Job.status == JobStatus.running.value,
        or_(StageRun.lease_expires_at < expired_before,
            and_(StageRun.lease_expires_at.is_(None), StageRun.started_at < expired_before)))
        .order_by(StageRun.id).limit(limit))
    return [LostAttempt(*row) for row in rows]


def mark_attempt_lost(session: Session, *, job_id: uuid.UUID | str, run_id: int, token: str | None,
                      expired_before: dt.datetime, error_code: str = "lease_expired") -> bool:
    """Close a lapsed attempt as lost and free the job's lease if its delivery still held it;
    only one caller gets True (the attempt must still be running with the same lapsed lease)."""
    now = utcnow()
    token_matches = StageRun.lease_token.is_(None) if token is None else StageRun.lease_token == token
    closed = session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.outcome == StageOutcome.running.value, token_matches,
        or_(StageRun.lease_expires_at.is_(None), StageRun.lease_expires_at < expired_before)).values(
        outcome=StageOutcome.lost.value, finished_at=now, error_code=error_code,
        lease_expires_at=None)).rowcount == 1
    if closed and token is not None:
        session.execute(update(Job).where(Job.id == _uuid(job_id), Job.lease_token == token).values(
            lease_token=None, lease_expires_at=None, updated_at=now))
    return closed


def running_jobs_needing(session: Session, *, queue: str, stage: str, limit: int = 100) -> list[Job]:
    """Active jobs routed to ``queue`` whose ``stage`` has not finished (they still need a
    consumer of that queue)."""
    done = select(StageRun.id).where(
        StageRun.job_id == Job.id, StageRun.stage == stage,
        StageRun.outcome.in_([StageOutcome.succeeded.value, StageOutcome.skipped.value])).exists()
    return list(session.scalars(select(Job).where(Job.status.in_(_ACTIVE), Job.queue == queue, ~done)
                                .order_by(Job.created_at).limit(limit)))


def release_idempotency_key(session: Session, *, job_id: uuid.UUID | str) -> None:
    """Forget a job's idempotency key (it outlived ``idempotency_ttl_s``): the key may be reused."""
    session.execute(update(Job).where(Job.id == _uuid(job_id)).values(idempotency_key=None))


def finish_running_stage(session: Session, *, run_id: int, token: str, outcome: StageOutcome,
                         error_code: str | None = None) -> bool:
    """Close the attempt if it is still running under ``token`` (not already closed as lost)."""
    return session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.lease_token == token,
        StageRun.outcome == StageOutcome.running.value).values(
        outcome=outcome.value, error_code=error_code, finished_at=utcnow())).rowcount == 1


def running_jobs_started_before(session: Session, *, started_before: dt.datetime, now: dt.datetime,
                                limit: int = 100) -> list[Job]:
    """Running jobs whose first stage started before the given time and whose lease is not live."""
    return list(session.scalars(select(Job).where(
        Job.status == JobStatus.running.value, Job.started_at < started_before,
        or_(Job.lease_token.is_(None), Job.lease_expires_at < now)).order_by(Job.started_at).limit(limit)))
