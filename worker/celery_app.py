"""The Celery application: Redis broker, no result backend (the SQL row is the truth).

The configuration is a promise evaluated on first use, so importing this module reads no
settings; ``celery -A worker.celery_app:app worker`` and `sketch2motion worker` both work.
"""

from __future__ import annotations

import logging

from celery import Celery
from celery.signals import worker_init, worker_process_init
from celery.worker.consumer import Consumer
from celery.worker.request import Request

from store.settings import STAGE_NAMES, Settings, get_settings

log = logging.getLogger(__name__)
STAGE_TASK_PREFIX = "sketch2motion.stage."


def stage_task_name(stage: str) -> str:
    return STAGE_TASK_PREFIX + stage


def celery_config(settings: Settings) -> dict:
    """Celery settings derived from ours (see STYLE.md's notes on Celery task design)."""
    return {
        "broker_url": settings.broker_url,
        "broker_connection_retry_on_startup": True,
        "broker_transport_options": {
            "visibility_timeout": settings.broker_visibility_timeout_s,
            # Scan for messages of dead workers every interval (kombu would otherwise look only
            # every tenth interval).
            "unacked_restore_interval": settings.broker_restore_interval_s,
            "unacked_restore_throttle": 1,
        },
        "result_backend": None,
        "task_ignore_result": True,
        "task_serializer": "json",
        "accept_content": ["json"],
        # A stage is idempotent, so it is acknowledged only when it has finished, and a worker that
        # dies mid-stage hands the message back instead of losing it.
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,
        "worker_prefetch_multiplier": 1,
        # A broker restart must not cancel a running stage: its result goes to the database,
        # and the sweeper re-sends whatever message the restart lost.
        "worker_cancel_long_running_tasks_on_connection_loss": False,
        "broker_connection_max_retries": None,  # wait out a broker outage of any length
        # After a reconnect Celery would lower the prefetch count by the tasks still running and
        # raise it again as they finish; with Redis that restoration can leave a worker that no
        # longer takes tasks. With a prefetch of one per process there is nothing to save.
        "worker_enable_prefetch_count_reduction": False,
        "worker_send_task_events": False,
        "task_default_queue": settings.queue("cpu"),
        "task_annotations": {
            stage_task_name(stage): {"time_limit": settings.hard_limit(stage),
                                     "soft_time_limit": settings.soft_limit(stage)}
            for stage in STAGE_NAMES
        },
        "worker_hijack_root_logger": False,
        # A pool child warms up (sentence model, OpenGL) before it reports itself alive; under
        # load that takes longer than Celery's default 4 s.
        "worker_proc_alive_timeout": 120.0,
        "worker_consumer": "worker.celery_app:StageConsumer",
    }


def channel_is_gone(channel) -> bool:
    """Whether a message's channel was closed with its broker connection (a reconnect since)."""
    transport = getattr(channel, "connection", None)
    return bool(getattr(channel, "closed", False)) or transport is None or getattr(transport, "client", None) is None


class StageRequest(Request):
    """A stage task's request that does not acknowledge (or reject) on a dead channel.

    A task that finishes after the broker connection was lost and re-established would be
    acknowledged on the old connection's channel; kombu's Redis transport then fails with
    ``AttributeError: 'NoneType' object has no attribute 'hostname'`` (the closed connection
    has no client), which is not a connection error, so it escapes the consumer's loop and the
    worker's shutdown hangs: a worker that never takes tasks again. The message belonged to the
    lost connection: Redis hands it back after the visibility timeout (the stage is then found
    committed and skipped) or lost it in the restart (the sweeper resends from the database).
    """

    acknowledged: bool

    def acknowledge(self) -> None:
        if not self._settled_on_dead_channel("acknowledged"):
            super().acknowledge()

    def reject(self, requeue: bool = False) -> None:
        if not self._settled_on_dead_channel("rejected"):
            super().reject(requeue=requeue)

    def _settled_on_dead_channel(self, what: str) -> bool:
        if self.acknowledged or not channel_is_gone(self._message.channel):
            return False
        log.warning("task %s ended after its broker connection was lost; not %s", self.id, what)
        self.acknowledged = True
        return True


class StageConsumer(Consumer):
    """Celery's consumer, able to let go of a lost broker connection.

    On a connection loss Celery first collects the connection (which drops its transport's
    link to it) and then closes it; closing the Redis channel hands its unacknowledged messages
    back, which needs a new client, built from the link just dropped: ``AttributeError:
    'NoneType' object has no attribute 'hostname'``. That is not a connection error, so it
    escaped the reconnect and stopped the worker ("Unrecoverable error"). Here a close that
    fails so is logged and the reconnect goes on; the messages it could not hand back stay in
    Redis's unacknowledged set, restored after the visibility timeout (and, when the restart
    lost them, the sweeper resends the stages from the database).
    """

    def on_connection_error_after_connected(self, exc: Exception) -> None:
        if self.connection is not None:
            self.connection.close = _close_ignoring_a_dropped_transport(self.connection.close)
        super().on_connection_error_after_connected(exc)


def _close_ignoring_a_dropped_transport(close):
    def close_lost_connection() -> None:
        try:
            close()
        except AttributeError as exc:
            log.warning("the lost broker connection could not hand its unacknowledged messages back "
                        "(%r); reconnecting", exc)

    return close_lost_connection


def create_app() -> Celery:
    app = Celery("sketch2motion", include=["worker.tasks"])
    app.add_defaults(lambda: celery_config(get_settings()))
    return app


app = create_app()


def reconfigure(settings: Settings) -> None:
    """Apply new settings to the already-configured app (tests and embedding change the broker
    after first use); pooled broker connections to the old URL are dropped."""
    app.conf.update(celery_config(settings))
    pool = app._pool  # Celery keeps no public way to reset its connection pool
    if pool is not None:
        pool.force_close_all()
        app._pool = None
    app.amqp._producer_pool = None


@worker_init.connect
def _preload_pipeline(**_) -> None:
    # Import the stage code (and torch) once in the main process, so every pool child forks
    # with it loaded instead of paying seconds of imports on its first task.
    import torch  # noqa: F401

    import pipeline.stages  # noqa: F401


@worker_process_init.connect
def _fresh_connections_in_child(**_) -> None:
    # Pooled database connections must not be shared across fork.
    from sqlalchemy.orm import configure_mappers

    from store.db import forget_engines_after_fork, get_engine

    forget_engines_after_fork()
    # Pay the one-off costs (mapper set-up, the first connection) now, not in the first task's
    # latency.
    configure_mappers()
    try:
        with get_engine(get_settings().database_url).connect():
            pass
    except Exception:  # the database may be down at start; tasks retry on their own
        pass
    _warm_up_stages()


def _warm_up_stages() -> None:
    """Let this process's stage runner pay its one-off costs (the sentence model, OpenGL) now,
    so the first job is as fast as the next; a stand-in runner without `warm_up` skips it."""
    from worker import execution

    warm_up = getattr(execution.process_stages(), "warm_up", None)
    if warm_up is not None:
        seconds = warm_up()
        logging.getLogger(__name__).info("stages warmed up: %s",
                                         ", ".join(f"{k} {v:.2f} s" for k, v in seconds.items()))


def warm_up_producer() -> None:
    """Open the broker connection a sender uses, so its first job is not slower (API start-up)."""
    with app.producer_or_acquire() as producer:
        producer.connection.ensure_connection(max_retries=1)
