"""Which queues have a live consumer: workers register in Redis with a heartbeat.

Each worker process adds its node name to one sorted set per queue it consumes, scored with the
time of its latest heartbeat (``ZADD``, every ``registry_interval_s``). A queue has a live
consumer when some score is newer than ``registry_stale_s``. The API asks before accepting a job
that needs the ``gpu`` queue (MoSDS guidance), and the sweeper fails such a job with
``guidance_unavailable`` once no consumer has been seen for ``routing_wait_s``, instead of
leaving it in a queue nobody reads.

Redis losing its data (a restart without persistence) forgets the registrations until the next
heartbeat, one interval later.
"""

from __future__ import annotations

import logging
import threading
import time

from store.settings import Settings

log = logging.getLogger(__name__)
KEY_PREFIX = "s2m:consumers:"


def consumers_key(queue: str) -> str:
    """The sorted set of the nodes consuming the broker queue ``queue`` (a full name)."""
    return KEY_PREFIX + queue


def heartbeat(client, queues: list[str], node: str, *, now: float | None = None,
              keep_s: float = 3600.0) -> None:
    """Record that ``node`` consumes ``queues`` now; entries older than ``keep_s`` are dropped."""
    now = time.time() if now is None else now
    pipe = client.pipeline()
    for queue in queues:
        key = consumers_key(queue)
        pipe.zadd(key, {node: now})
        pipe.zremrangebyscore(key, "-inf", now - keep_s)
        pipe.expire(key, int(keep_s))
    pipe.execute()


def unregister(client, queues: list[str], node: str) -> None:
    pipe = client.pipeline()
    for queue in queues:
        pipe.zrem(consumers_key(queue), node)
    pipe.execute()


def last_seen(client, queue: str) -> float | None:
    """Epoch seconds of the newest heartbeat of any consumer of ``queue`` (None: never seen)."""
    newest = client.zrevrange(consumers_key(queue), 0, 0, withscores=True)
    return float(newest[0][1]) if newest else None


def run_heartbeats(settings: Settings, queues: list[str], node: str, stop: threading.Event) -> None:
    """The worker's registration loop (a thread of `sketch2motion worker`)."""
    import redis

    client = redis.Redis.from_url(settings.broker_url, socket_timeout=5, socket_connect_timeout=5)
    try:
        while True:
            try:
                heartbeat(client, queues, node)
            except redis.RedisError:  # Redis away: the next beat registers again
                log.debug("consumer heartbeat failed", exc_info=True)
            if stop.wait(settings.registry_interval_s):
                break
        try:
            unregister(client, queues, node)
        except redis.RedisError:
            pass
    finally:
        client.close()
