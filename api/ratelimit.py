"""Per-key limits kept in Redis, so they hold across API processes and machines.

* Request rate: a fixed window per key and bucket (``read`` for GET, ``write`` for the rest),
  counted with one atomic Lua call; over the limit → 429 with ``Retry-After`` = seconds until the
  window ends.
* Failed authentication: per client address and window; an address over the limit gets 429 for
  every request until the window ends, whether its next key is right or not, so keys cannot be
  guessed at the speed of the server.
* Concurrently active jobs: submissions of one key are serialised by a short Redis lock; under
  the lock the active jobs are counted from the SQL rows (the source of truth, so the count cannot
  drift when a worker dies), and the new row is committed before the lock is released.

Redis being unreachable is a server-side condition: it answers 503, never 500 and never "allow".
"""

from __future__ import annotations

import asyncio
import math
import secrets
import time
from contextlib import asynccontextmanager

from redis import asyncio as aioredis
from redis.exceptions import RedisError

from api.errors import ApiError

_WINDOW_SCRIPT = """
local count = redis.call('INCR', KEYS[1])
if count == 1 then redis.call('PEXPIRE', KEYS[1], ARGV[1]) end
local ttl = redis.call('PTTL', KEYS[1])
if ttl < 0 then redis.call('PEXPIRE', KEYS[1], ARGV[1]); ttl = tonumber(ARGV[1]) end
return {count, ttl}
"""

_RELEASE_SCRIPT = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""


def unavailable(what: str) -> ApiError:
    return ApiError(503, "service_unavailable", f"{what} is unreachable; try again shortly",
                    headers={"Retry-After": "5"})


class RateLimiter:
    """Fixed-window request counter per (key, bucket)."""

    def __init__(self, redis: aioredis.Redis, limits: dict[str, int], window_s: float = 60.0,
                 prefix: str = "s2m:rl"):
        self.redis = redis
        self.limits = limits
        self.window_ms = int(window_s * 1000)
        self.prefix = prefix
        self._script = redis.register_script(_WINDOW_SCRIPT)

    async def hit(self, key_id: str, bucket: str) -> None:
        """Count one request; raise 429 when the key is over its limit in this window."""
        limit = self.limits.get(bucket, 0)
        if limit <= 0:  # 0 switches the limit off
            return
        window = int(time.time() * 1000) // self.window_ms
        name = f"{self.prefix}:{bucket}:{key_id}:{window}"
        try:
            count, ttl_ms = await self._script(keys=[name], args=[self.window_ms])
        except (RedisError, OSError):
            raise unavailable("the rate limiter") from None
        if int(count) > limit:
            retry = max(1, math.ceil(int(ttl_ms) / 1000))
            raise ApiError(429, "rate_limited", f"more than {limit} {bucket} requests in "
                           f"{self.window_ms // 1000} s; retry in {retry} s",
                           headers={"Retry-After": str(retry)})


class FailedAuthLimiter:
    """Counts 401s per client address; `check` refuses an address over ``limit`` in the window."""

    def __init__(self, redis: aioredis.Redis, limit: int, window_s: float = 60.0,
                 prefix: str = "s2m:authfail"):
        self.redis = redis
        self.limit = limit
        self.window_ms = int(window_s * 1000)
        self.prefix = prefix
        self._script = redis.register_script(_WINDOW_SCRIPT)

    def _name(self, address: str) -> tuple[str, int]:
        now_ms = int(time.time() * 1000)
        window = now_ms // self.window_ms
        return f"{self.prefix}:{address}:{window}", (window + 1) * self.window_ms - now_ms

    async def check(self, address: str) -> None:
        """429 when ``address`` failed to authenticate more than ``limit`` times this window."""
        if self.limit <= 0:
            return
        name, left_ms = self._name(address)
        try:
            count = await self.redis.get(name)
        except (RedisError, OSError):
            raise unavailable("the rate limiter") from None
        if count is not None and int(count) >= self.limit:
            retry = max(1, math.ceil(left_ms / 1000))
            raise ApiError(429, "rate_limited", f"more than {self.limit} failed authentications from "
                           f"this address in {self.window_ms // 1000} s; retry in {retry} s",
                           headers={"Retry-After": str(retry)})

    async def failed(self, address: str) -> None:
        if self.limit <= 0:
            return
        name, _ = self._name(address)
        try:
            await self._script(keys=[name], args=[self.window_ms])
        except (RedisError, OSError):
            pass  # the 401 stands; counting is best effort while Redis is away


class SubmitLock:
    """A per-key mutex in Redis around "count active jobs, then create one"."""

    def __init__(self, redis: aioredis.Redis, ttl_s: float = 30.0, wait_s: float = 10.0,
                 prefix: str = "s2m:submit"):
        self.redis = redis
        self.ttl_ms = int(ttl_s * 1000)
        self.wait_s = wait_s
        self.prefix = prefix
        self._release = redis.register_script(_RELEASE_SCRIPT)

    @asynccontextmanager
    async def hold(self, key_id: str):
        name = f"{self.prefix}:{key_id}"
        token = secrets.token_hex(16)
        deadline = time.monotonic() + self.wait_s
        try:
            while not await self.redis.set(name, token, nx=True, px=self.ttl_ms):
                if time.monotonic() > deadline:
                    raise ApiError(429, "too_many_active_jobs", "another submission of this key "
                                   "is still being processed", headers={"Retry-After": "1"})
                await asyncio.sleep(0.02)
        except (RedisError, OSError):
            raise unavailable("the job queue") from None
        try:
            yield
        finally:
            try:
                await self._release(keys=[name], args=[token])
            except (RedisError, OSError):
                pass  # the lock expires by itself after ttl


def active_jobs_exceeded(active: int, limit: int) -> ApiError:
    return ApiError(429, "too_many_active_jobs", f"this key already has {active} active jobs "
                    f"(limit {limit}); wait for one to finish or cancel one",
                    headers={"Retry-After": "10"})
