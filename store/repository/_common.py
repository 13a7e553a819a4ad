"""Helpers shared by the repository modules."""

from __future__ import annotations

import uuid
from typing import Any, cast

from sqlalchemy import CursorResult, Result

from store.models import ACTIVE_STATUSES, TERMINAL_STATUSES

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
