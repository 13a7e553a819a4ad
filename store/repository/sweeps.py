"""Queries of the sweeper: queued jobs whose message may be lost, stalled and overdue stages."""

from __future__ import annotations

import dataclasses
import datetime as dt
import uuid

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from store.models import Job, JobStatus, StageOutcome, StageRun, utcnow
from store.repository._common import ACTIVE_VALUES, as_uuid, rowcount


def claim_stale_queued(session: Session, *, job_id: uuid.UUID | str, enqueued_before: dt.datetime) -> bool:
    """Take the right to re-enqueue a queued job (the sweeper); only one caller gets True."""
    now = utcnow()
    result = session.execute(update(Job).where(
        Job.id == as_uuid(job_id), Job.status == JobStatus.queued.value, _stale(enqueued_before)).values(
        enqueued_at=now, updated_at=now))
    return rowcount(result) == 1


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
        Job.id == as_uuid(job_id), Job.status == JobStatus.running.value,
        Job.updated_at < updated_before).values(updated_at=utcnow()))
    return rowcount(result) == 1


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
    closed = rowcount(session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.outcome == StageOutcome.running.value, token_matches,
        or_(StageRun.lease_expires_at.is_(None), StageRun.lease_expires_at < expired_before)).values(
        outcome=StageOutcome.lost.value, finished_at=now, error_code=error_code,
        lease_expires_at=None))) == 1
    if closed and token is not None:
        session.execute(update(Job).where(Job.id == as_uuid(job_id), Job.lease_token == token).values(
            lease_token=None, lease_expires_at=None, updated_at=now))
    return closed


def running_jobs_needing(session: Session, *, queue: str, stage: str, limit: int = 100) -> list[Job]:
    """Active jobs routed to ``queue`` whose ``stage`` has not finished (they still need a
    consumer of that queue)."""
    done = select(StageRun.id).where(
        StageRun.job_id == Job.id, StageRun.stage == stage,
        StageRun.outcome.in_([StageOutcome.succeeded.value, StageOutcome.skipped.value])).exists()
    return list(session.scalars(select(Job).where(Job.status.in_(ACTIVE_VALUES), Job.queue == queue, ~done)
                                .order_by(Job.created_at).limit(limit)))


def running_jobs_started_before(session: Session, *, started_before: dt.datetime, now: dt.datetime,
                                limit: int = 100) -> list[Job]:
    """Running jobs whose first stage started before the given time and whose lease is not live."""
    return list(session.scalars(select(Job).where(
        Job.status == JobStatus.running.value, Job.started_at < started_before,
        or_(Job.lease_token.is_(None), Job.lease_expires_at < now)).order_by(Job.started_at).limit(limit)))

