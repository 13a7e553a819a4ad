"""Helpers shared by the repository modules."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any, cast

from sqlalchemy import ColumnElement, CursorResult, Result, and_, case, func, or_, select

from store.models import ACTIVE_STATUSES, TERMINAL_STATUSES, JobStatus

TERMINAL_VALUES = [s.value for s in TERMINAL_STATUSES]


ACTIVE_VALUES = [s.value for s in ACTIVE_STATUSES]


class _AnyOwner:
    def __repr__(self) -> str:
        return "ANY_OWNER"


ANY_OWNER = _AnyOwner()  # internal callers (tasks, sweeper) that need no ownership check


def as_uuid(value: uuid.UUID | str) -> uuid.UUID:
    return value if isinstance(value, uuid.UUID) else uuid.UUID(str(value))


def rowcount(result: Result[Any]) -> int:
    """Rows matched by an UPDATE or DELETE (`Session.execute` is typed as returning any result)."""
    return cast(CursorResult[Any], result).rowcount


# --- waiting for a worker ---------------------------------------------------------------------
# A job's row says `running` from its first stage until its last, also while its next stage
# waits in the broker behind other jobs (one worker: job B's init runs while job A's optimize
# waits). What a client is shown is the truth: a job is *waiting* when it is queued, or running
# with no live lease (no worker is on it: between stages, or its worker was lost). The API shows
# waiting jobs as `queued`, with their place in line by when they began waiting.

def is_waiting(status: str, lease_token: str | None, lease_expires_at: dt.datetime | None,
               now: dt.datetime) -> bool:
    """Whether a job (by its row's values) waits for a worker; see above."""
    if status == JobStatus.queued.value:
        return True
    return status == JobStatus.running.value and (
        lease_token is None or lease_expires_at is None or lease_expires_at < now)


def waiting_clause(jobs: Any, now: Any) -> ColumnElement[bool]:
    """SQL form of `is_waiting` over a jobs table (or alias) ``jobs`` at time ``now``."""
    no_worker = or_(jobs.c.lease_token.is_(None), jobs.c.lease_expires_at.is_(None),
                    jobs.c.lease_expires_at < now)
    return or_(jobs.c.status == JobStatus.queued.value,
               and_(jobs.c.status == JobStatus.running.value, no_worker))


def waiting_since(jobs: Any) -> ColumnElement[Any]:
    """When a waiting job began waiting: its creation while queued, else its row's last update
    (its previous stage's end, or its lost worker's last report)."""
    return case((jobs.c.status == JobStatus.queued.value, jobs.c.created_at), else_=jobs.c.updated_at)


def waiting_ahead(jobs: Any, ahead: Any, now: Any) -> ColumnElement[int]:
    """Scalar subquery: how many waiting jobs (alias ``ahead``) began waiting before ``jobs``'s row."""
    mine, theirs = waiting_since(jobs), waiting_since(ahead)
    return (select(func.count()).select_from(ahead).where(
        waiting_clause(ahead, now),
        or_(theirs < mine, and_(theirs == mine, ahead.c.id < jobs.c.id)))
        .correlate(jobs).scalar_subquery())
