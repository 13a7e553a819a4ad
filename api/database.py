"""The API's one way to the database.

Every read and write of a request runs on the threadpool while holding one of ``db_sessions``
slots, counted below the connection pool's size and waited for on the event loop. Without that
ration, under load every threadpool thread can end up blocked waiting for a pooled connection
while the requests holding the connections wait for a thread to run their next step: a deadlock
that only the pool timeout breaks.

Three shapes of work share the ration:

* `Database.session` — ``work(session, *args)`` in a session that commits when ``work`` returns
  and rolls back when it raises;
* `Database.read` — ``work(connection, *args)`` on a pooled autocommit connection: no
  BEGIN/ROLLBACK or liveness ping around single-snapshot reads (the polling hot path); a read
  whose connection turns out dead runs once more on a fresh one, so it must be a pure read;
* `Database.call` — ``work(*args)`` that opens its own sessions one at a time (`worker.jobs`).

Nothing else in `api` imports `store.db`'s engines or sessions (a test checks), and
`in_ration()` tells whether the current thread runs under a slot (the same test patches the
engine functions to insist on it).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi.concurrency import run_in_threadpool
from sqlalchemy.exc import DBAPIError

from store.db import read_only_engine, session_scope

T = TypeVar("T")
_ration = threading.local()


def in_ration() -> bool:
    """Whether this thread runs work handed to a `Database` (tests assert it at the engine)."""
    return getattr(_ration, "depth", 0) > 0


def _rationed(work: Callable[..., T], *args: Any) -> T:
    _ration.depth = getattr(_ration, "depth", 0) + 1
    try:
        return work(*args)
    finally:
        _ration.depth -= 1


def _in_session(url: str, work: Callable[..., T], *args: Any) -> T:
    with session_scope(url) as session:
        return work(session, *args)


def _on_connection(url: str, work: Callable[..., T], *args: Any) -> T:
    try:
        with read_only_engine(url).connect() as connection:
            return work(connection, *args)
    except DBAPIError as exc:  # a pooled connection the server closed (restart, idle timeout)
        if not exc.connection_invalidated:
            raise
    with read_only_engine(url).connect() as connection:
        return work(connection, *args)


class Database:
    """The job store as the API reaches it: ``slots`` concurrent units of work per process."""

    def __init__(self, url: str, slots: int):
        self.url = url
        self.slots = slots
        self._semaphores: dict[asyncio.AbstractEventLoop, asyncio.Semaphore] = {}

    def _slots(self) -> asyncio.Semaphore:
        # One semaphore per event loop (an app served by one loop; tests may start several).
        loop = asyncio.get_running_loop()
        semaphore = self._semaphores.get(loop)
        if semaphore is None:
            self._semaphores = {loop: asyncio.Semaphore(self.slots)}
            semaphore = self._semaphores[loop]
        return semaphore

    async def call(self, work: Callable[..., T], *args: Any) -> T:
        """``work(*args)`` on the threadpool under a slot; it may open sessions, one at a time."""
        async with self._slots():
            return await run_in_threadpool(_rationed, work, *args)

    async def session(self, work: Callable[..., T], *args: Any) -> T:
        """``work(session, *args)``; the session commits after ``work`` returns."""
        return await self.call(_in_session, self.url, work, *args)

    async def read(self, work: Callable[..., T], *args: Any) -> T:
        """``work(connection, *args)`` on an autocommit connection; ``work`` may run twice."""
        return await self.call(_on_connection, self.url, work, *args)

    def session_here(self, work: Callable[..., T], *args: Any) -> T:
        """``work(session, *args)`` on this thread, which must already run under a slot (inside
        `call`): for code called back from rationed work, such as the metrics collector."""
        if not in_ration():
            raise RuntimeError("database work outside the ration: hand it to Database.call")
        return _in_session(self.url, work, *args)

