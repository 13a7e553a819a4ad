"""The API's read models: plain records of a job, read in as few round trips as possible, and
the small reads behind readiness and metrics."""

from __future__ import annotations

import dataclasses
import datetime as dt
import uuid

from sqlalchemy import (Connection, and_, bindparam, case, literal_column, null, select,
                        type_coerce, union_all)
from sqlalchemy.orm import Session

from store.models import ApiKey, Artifact, Job, JobStatus, StageOutcome, StageRun, UTCDateTime, utcnow
from store.repository._common import ANY_OWNER, as_uuid, is_waiting, waiting_ahead, waiting_clause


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
        if finished is not None:  # filtered above; the row type does not know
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
    source_job_id: uuid.UUID | None  # the job a remix or correction was made from
    mode: str  # new | remix | correction
    queue_position: int | None  # 1-based while waiting for a worker, else None
    artifacts: tuple[ArtifactRecord, ...]
    stage_runs: tuple[StageRunRecord, ...]  # oldest first
    waiting: bool = False  # no worker is on it (queued, or between stages): `_common.is_waiting`

    @property
    def shown_status(self) -> str:
        """The status a client sees: ``queued`` while the job waits for a worker."""
        return JobStatus.queued.value if self.waiting else self.status

    @property
    def is_terminal(self) -> bool:
        return JobStatus(self.status).is_terminal

    @classmethod
    def from_job(cls, job: Job, queue_position: int | None, *, with_history: bool = True) -> "JobRecord":
        """From an ORM row (paths that already hold one: listing, submit, cancel)."""
        runs = sorted(job.stage_runs, key=lambda r: r.id) if with_history else []
        waiting = is_waiting(job.status, job.lease_token, job.lease_expires_at, utcnow())
        return cls(**{f: getattr(job, f) for f in _JOB_FIELDS}, queue_position=queue_position,
                   waiting=waiting,
                   artifacts=tuple(ArtifactRecord(a.name, a.size, a.media_type, a.checksum)
                                   for a in job.artifacts),
                   stage_runs=tuple(StageRunRecord(r.id, r.stage, r.attempt, r.outcome,
                                                   r.started_at, r.finished_at) for r in runs))


_JOB_FIELDS = ("id", "owner_id", "status", "stage", "progress", "message", "prompt", "input_kind",
               "options", "attempts", "error_code", "error_message", "created_at", "started_at",
               "finished_at", "source_job_id", "mode")


def _owned_job_statements():
    """The three statements of `read_owned_job`, built once (building is most of a small
    statement's cost; execution then reuses the compiled form)."""
    jobs, keys = Job.__table__, ApiKey.__table__
    artifacts, runs = Artifact.__table__, StageRun.__table__
    now = bindparam("now", type_=UTCDateTime)
    waiting = waiting_clause(jobs, now)
    position = case((waiting, waiting_ahead(jobs, jobs.alias("ahead"), now) + 1), else_=None)
    active_key = and_(keys.c.key_hash == bindparam("key_hash"), keys.c.revoked_at.is_(None))
    job = (select(*(jobs.c[f] for f in _JOB_FIELDS), position.label("queue_position"),
                  waiting.label("waiting"))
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
    row = connection.execute(_OWNED_JOB, {"job_id": job_id, "key_hash": key_hash,
                                          "now": utcnow()}).first()
    if row is None:
        return connection.scalar(_ACTIVE_KEY_ID, {"key_hash": key_hash}), None
    artifacts, runs = [], []
    for kind, run_id, name, number, label, checksum, started, finished in connection.execute(
            _JOB_CHILDREN, {"job_id": job_id}):
        if kind == "artifact":
            artifacts.append(ArtifactRecord(name, number, label, checksum))
        else:
            runs.append(StageRunRecord(run_id, name, number, label, started, finished))
    record = JobRecord(**{**row._mapping, "waiting": bool(row.waiting)},
                       artifacts=tuple(sorted(artifacts, key=lambda a: a.name)),
                       stage_runs=tuple(sorted(runs, key=lambda r: r.id)))
    return record.owner_id, record


def get_job_details(session: Session, *, job_id: uuid.UUID | str, owner_id=ANY_OWNER) -> Job | None:
    """Like `get_job`, with its artifacts and stage runs joined into the same query (one round
    trip for the API's most frequent read)."""
    from sqlalchemy.orm import joinedload

    try:
        query = select(Job).where(Job.id == as_uuid(job_id))
    except ValueError:
        return None
    if owner_id is not ANY_OWNER:
        if owner_id is None:
            return None
        query = query.where(Job.owner_id == as_uuid(owner_id))
    query = query.options(joinedload(Job.artifacts), joinedload(Job.stage_runs))
    result = session.execute(query.execution_options(populate_existing=True))
    return result.unique().scalar_one_or_none()
