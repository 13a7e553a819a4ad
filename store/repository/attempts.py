"""Stage attempts and the job lease: what a worker records while it runs a stage."""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Iterable

from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from store.models import Job, JobStatus, StageOutcome, StageRun, utcnow
from store.repository._common import TERMINAL_VALUES, as_uuid, rowcount


def stage_history(session: Session, *, job_id: uuid.UUID | str) -> list[StageRun]:
    """Every stage attempt of the job, oldest first (per-stage timings for the API)."""
    return list(session.scalars(select(StageRun).where(StageRun.job_id == as_uuid(job_id))
                                .order_by(StageRun.id)))


def finished_stages(session: Session, *, job_id: uuid.UUID | str) -> set[str]:
    """Stages with a succeeded (or skipped: already done) attempt."""
    return set(session.scalars(select(StageRun.stage).where(
        StageRun.job_id == as_uuid(job_id),
        StageRun.outcome.in_([StageOutcome.succeeded.value, StageOutcome.skipped.value]))))


def acquire_lease(session: Session, *, job_id: uuid.UUID | str, token: str, seconds: float) -> bool:
    """Take the job's lease unless a live one is held by someone else or the job has ended."""
    now = utcnow()
    result = session.execute(update(Job).where(
        Job.id == as_uuid(job_id), Job.status.not_in(TERMINAL_VALUES),
        or_(Job.lease_token.is_(None), Job.lease_token == token, Job.lease_expires_at < now)).values(
        lease_token=token, lease_expires_at=now + dt.timedelta(seconds=seconds), updated_at=now))
    return rowcount(result) == 1


def renew_lease(session: Session, *, job_id: uuid.UUID | str, token: str, seconds: float) -> bool:
    now = utcnow()
    result = session.execute(update(Job).where(Job.id == as_uuid(job_id), Job.lease_token == token).values(
        lease_expires_at=now + dt.timedelta(seconds=seconds)))
    return rowcount(result) == 1


def release_lease(session: Session, *, job_id: uuid.UUID | str, token: str) -> None:
    session.execute(update(Job).where(Job.id == as_uuid(job_id), Job.lease_token == token).values(
        lease_token=None, lease_expires_at=None))


def stage_attempts(session: Session, *, job_id: uuid.UUID | str, stage: str) -> int:
    return session.scalar(select(func.count()).select_from(StageRun).where(
        StageRun.job_id == as_uuid(job_id), StageRun.stage == stage)) or 0


def unfinished_attempts(session: Session, *, job_id: uuid.UUID | str, stage: str) -> int:
    """Attempts of ``stage`` that never finished (their worker died or was killed)."""
    return session.scalar(select(func.count()).select_from(StageRun).where(
        StageRun.job_id == as_uuid(job_id), StageRun.stage == stage,
        StageRun.outcome.in_([StageOutcome.running.value, StageOutcome.lost.value]))) or 0


def close_unfinished_attempts(session: Session, *, job_id: uuid.UUID | str, outcome: StageOutcome,
                              error_code: str) -> None:
    session.execute(update(StageRun).where(
        StageRun.job_id == as_uuid(job_id), StageRun.outcome == StageOutcome.running.value).values(
        outcome=outcome.value, finished_at=utcnow(), error_code=error_code))


def later_stage_started(session: Session, *, job_id: uuid.UUID | str, stages: Iterable[str]) -> bool:
    """Whether any of ``stages`` (those after the caller's) has a recorded attempt."""
    stages = list(stages)
    if not stages:
        return False
    return bool(session.scalar(select(func.count()).select_from(StageRun).where(
        StageRun.job_id == as_uuid(job_id), StageRun.stage.in_(stages))))


def start_stage(session: Session, *, job_id: uuid.UUID | str, stage: str, worker_host: str,
                task_id: str | None, progress: float, token: str, skipped: bool = False) -> StageRun:
    """Record a stage attempt and show the job running it. The caller holds the lease.

    ``skipped`` records a delivery that found the stage's artifacts already there: it is history
    (finished at once), not work, and does not count as an attempt of the job.
    """
    job_uuid = as_uuid(job_id)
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
    job_uuid = as_uuid(job_id)
    now = utcnow()
    result = session.execute(update(Job).where(
        Job.id == job_uuid, Job.lease_token == token, Job.status == JobStatus.running.value).values(
        progress=min(max(float(progress), 0.0), 1.0), message=message[:200], updated_at=now,
        lease_expires_at=now + dt.timedelta(seconds=lease_seconds)))
    if rowcount(result) == 1:
        return JobStatus.running.value
    status = session.scalar(select(Job.status).where(Job.id == job_uuid))
    # Still running, but under another delivery's lease: ours lapsed and was taken over.
    return "lease_lost" if status == JobStatus.running.value else status


def set_attempt_lease(session: Session, *, run_id: int, token: str, seconds: float) -> None:
    """Give a new attempt the delivery's lease (called right after `start_stage`)."""
    session.execute(update(StageRun).where(StageRun.id == run_id).values(
        lease_token=token, lease_expires_at=utcnow() + dt.timedelta(seconds=seconds)))


def renew_attempt_lease(session: Session, *, job_id: uuid.UUID | str, run_id: int | None, token: str,
                        seconds: float) -> bool:
    """The heartbeat: extend the job's lease and its running attempt's; False once either was
    taken away (the sweeper declared the attempt lost, or another delivery took the job)."""
    expires = utcnow() + dt.timedelta(seconds=seconds)
    held = rowcount(session.execute(update(Job).where(Job.id == as_uuid(job_id), Job.lease_token == token).values(
        lease_expires_at=expires))) == 1
    if run_id is None:
        return held
    attempt = rowcount(session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.lease_token == token,
        StageRun.outcome == StageOutcome.running.value).values(lease_expires_at=expires))) == 1
    return held and attempt


def fence_attempt(session: Session, *, job_id: uuid.UUID | str, run_id: int | None, token: str,
                  seconds: float) -> bool:
    """The commit fence: True while the attempt is still running under ``token`` and the job is
    still running under the same lease. The UPDATE locks the job's row (PostgreSQL; SQLite locks
    the database) until the caller's transaction ends, so no other delivery can take the lease
    while this one moves its files in and records them."""
    expires = utcnow() + dt.timedelta(seconds=seconds)
    job = rowcount(session.execute(update(Job).where(
        Job.id == as_uuid(job_id), Job.lease_token == token, Job.status == JobStatus.running.value).values(
        lease_expires_at=expires, updated_at=utcnow()))) == 1
    if not job or run_id is None:
        return job
    return rowcount(session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.lease_token == token,
        StageRun.outcome == StageOutcome.running.value).values(lease_expires_at=expires))) == 1


def finish_running_stage(session: Session, *, run_id: int, token: str, outcome: StageOutcome,
                         error_code: str | None = None) -> bool:
    """Close the attempt if it is still running under ``token`` (not already closed as lost)."""
    return rowcount(session.execute(update(StageRun).where(
        StageRun.id == run_id, StageRun.lease_token == token,
        StageRun.outcome == StageOutcome.running.value).values(
        outcome=outcome.value, error_code=error_code, finished_at=utcnow()))) == 1
