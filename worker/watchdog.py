"""The consumer watchdog: a worker whose Celery consumer stopped taking tasks exits, so that its
supervisor (`worker.supervisor`, the `sketch2motion worker` process itself) starts a fresh one.

Why: a broker restart has left Celery consumers alive but deaf for good (kombu acknowledging a
task on the channel of the lost connection; `worker.celery_app.StageRequest` now avoids that
failure, the watchdog is the safety net for this and any other wedge). A thread of the worker's
main process asks its own node for a control ping every ``watchdog_interval_s``; the answer goes
through the broker and the consumer's event loop, so it proves the consumer is connected and
running. The watchdog arms at the first answer (start-up is slow and Celery waits for the
broker itself). Silence counts only while the broker accepts the ping: a broker outage is waited
out by Celery, and the clock starts again once the broker is back. After ``watchdog_stall_s`` of
silence the watchdog kills the pool processes (their attempts' leases lapse, the sweeper
re-enqueues the stages, and the commit fence keeps a late result from landing twice) and exits
the process with `WEDGED_EXIT_CODE`.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)
WEDGED_EXIT_CODE = 75  # EX_TEMPFAIL: the supervisor starts a fresh worker


def ping_node(app, node: str, timeout: float) -> bool | None:
    """Whether the Celery node ``node`` answers a control ping within ``timeout`` seconds:
    True it did, False the broker took the ping but the node kept silent, None the broker is
    unreachable (nothing can be said about the node)."""
    try:
        with app.connection_for_write() as connection:
            connection.ensure_connection(max_retries=1, interval_start=0, interval_step=0, timeout=timeout)
            replies = app.control.ping(destination=[node], timeout=timeout, connection=connection)
    except Exception:  # any broker or transport error: an outage Celery waits out on its own
        log.debug("watchdog ping could not reach the broker", exc_info=True)
        return None
    return any(node in reply for reply in replies)


@dataclasses.dataclass
class ConsumerWatchdog:
    """Decides, one ping at a time, whether the consumer is wedged."""

    ping: Callable[[], bool | None]  # see `ping_node`
    stall_s: float
    clock: Callable[[], float] = time.monotonic
    armed: bool = False              # the node has answered at least once
    silent_since: float | None = None

    def check(self) -> bool:
        """Ping once; True when the armed node has been silent, with the broker up, for
        ``stall_s`` seconds or more."""
        answered = self.ping()
        now = self.clock()
        if answered:
            self.armed, self.silent_since = True, None
            return False
        if answered is None or not self.armed:
            self.silent_since = None  # broker away (or still starting): not the consumer's fault
            return False
        if self.silent_since is None:
            self.silent_since = now
        return now - self.silent_since >= self.stall_s

    def silent_for(self) -> float:
        return 0.0 if self.silent_since is None else self.clock() - self.silent_since


def kill_pool_processes() -> list[int]:
    """SIGKILL every descendant of this process (the Celery pool); returns their pids."""
    import psutil

    killed = []
    for child in psutil.Process().children(recursive=True):
        try:
            child.send_signal(signal.SIGKILL)
            killed.append(child.pid)
        except psutil.Error:
            pass
    return killed


def exit_wedged(node: str, silent_s: float) -> None:
    log.critical("consumer of %s has not answered for %.0f s with the broker up: stopping the worker "
                 "(pool processes %s killed) for a fresh one", node, silent_s, kill_pool_processes())
    for handler in logging.getLogger().handlers:
        handler.flush()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(WEDGED_EXIT_CODE)  # a wedged main loop may never run a clean shutdown


def run_watchdog(app, node: str, interval_s: float, stall_s: float, stop: threading.Event,
                 on_wedged: Callable[[str, float], None] = exit_wedged) -> None:
    """The watchdog loop (a daemon thread of the worker's main process)."""
    timeout = max(0.5, min(interval_s, 3.0))
    watchdog = ConsumerWatchdog(ping=lambda: ping_node(app, node, timeout), stall_s=stall_s)
    while not stop.wait(interval_s):
        if watchdog.check():
            on_wedged(node, watchdog.silent_for())
            return
