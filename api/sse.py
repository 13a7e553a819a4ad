"""Server-sent events of one job: ``progress`` while it changes, then one final ``status``.

The SQL row is the source of truth, so the stream re-reads it (a primary-key read) and sends an
event only when status, stage, progress or message changed. It re-reads every ``poll_s`` while
the job changes; once it has not changed for a second, each read that finds nothing new waits
half as long again, up to ``poll_max_s``: a stream on a job that sits queued or stuck costs one
read every ``poll_max_s``, not 1/poll_s reads a second for as long as the client stays. A comment
line is sent as a heartbeat so proxies keep the connection open; the stream ends after the job
reached a terminal status or when the client goes away.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable

from pipeline.io.jsonio import dumps

TERMINAL = ("succeeded", "failed", "canceled")
_WATCHED = ("status", "stage", "progress", "message")
_QUIET_S = 1.0  # a job unchanged this long is re-read less and less often


def format_event(event: str, data: dict, event_id: int | None = None) -> str:
    """One SSE frame (data is one JSON line, so no multi-line splitting is needed)."""
    lines = [f"event: {event}"]
    if event_id is not None:
        lines.append(f"id: {event_id}")
    lines.append("data: " + dumps(data, compact=True))
    return "\n".join(lines) + "\n\n"


async def job_events(load: Callable[[], Awaitable[dict | None]],
                     is_disconnected: Callable[[], Awaitable[bool]],
                     poll_s: float = 0.1, heartbeat_s: float = 15.0,
                     retry_ms: int = 2000, poll_max_s: float = 2.0) -> AsyncIterator[str]:
    """Yield SSE frames for the job that ``load()`` returns (None: the job is gone)."""
    yield f"retry: {retry_ms}\n\n"
    last: tuple | None = None
    event_id = 0
    last_sent = last_change = time.monotonic()
    interval = poll_s
    while True:
        snapshot = await load()
        if snapshot is None:
            event_id += 1
            yield format_event("error", {"code": "not_found", "message": "job not found",
                                         "field": None}, event_id)
            return
        key = tuple(snapshot.get(name) for name in _WATCHED)
        if snapshot["status"] in TERMINAL:
            event_id += 1
            yield format_event("status", snapshot, event_id)
            return
        if key != last:
            last = key
            event_id += 1
            last_sent = last_change = time.monotonic()
            interval = poll_s
            yield format_event("progress", snapshot, event_id)
        else:
            if time.monotonic() - last_change > _QUIET_S:
                interval = min(interval * 1.5, max(poll_max_s, poll_s))
            if time.monotonic() - last_sent > heartbeat_s:
                last_sent = time.monotonic()
                yield ": keep-alive\n\n"
        if await is_disconnected():
            return
        await asyncio.sleep(interval)
