"""Celery tasks: one thin task per stage, chained with immutable signatures.

Tasks take only the job id; everything else is re-read from the row (see `worker.execution`).
`enqueue_job` is called after the job row is committed; it routes optimize to the ``gpu`` queue
when the job asks for MoSDS guidance and everything else to ``cpu``.
"""

from __future__ import annotations

import logging
import socket
import time
import uuid

from celery import Task, chain

from store import repository as repo
from store.artifacts import store_from_settings
from store.db import session_scope
from store.settings import STAGE_NAMES, Settings, get_settings
from worker.celery_app import StageRequest, app, stage_task_name
from worker.execution import TRANSIENT_ERRORS, Outcome, StageContext, backoff_delay, run_stage_delivery

log = logging.getLogger(__name__)
# No autoretry: `_deliver` retries transient errors itself, on a time budget rather than a count.
_TASK_OPTIONS = dict(bind=True, ignore_result=True, acks_late=True, max_retries=None, Request=StageRequest)


def _deliver(task: Task, stage: str, job_id: str, transient_since: float | None) -> str:
    settings = get_settings()
    ctx = StageContext(settings=settings, store=store_from_settings(settings),
                       worker_host=task.request.hostname or socket.gethostname(), task_id=task.request.id)
    try:
        outcome = run_stage_delivery(ctx, stage, job_id)
    except TRANSIENT_ERRORS:
        since = transient_since if transient_since is not None else time.time()
        waited = time.time() - since
        if waited >= settings.hard_limit(stage):
            _give_up(settings, job_id, stage)
            return Outcome.stop_chain.value
        # Wait on the broker (not in the worker): back off, within the stage's time limit.
        failures = int(task.request.retries or 0) + 1
        countdown = min(backoff_delay(failures, settings.transient_backoff_max_s),
                        settings.hard_limit(stage) - waited)
        raise task.retry(countdown=max(countdown, 0.1), max_retries=None,
                         kwargs={"transient_since": since}) from None
    if outcome is Outcome.retry_later:
        # Another delivery holds a live lease; look again once it may have lapsed.
        raise task.retry(countdown=max(0.5, settings.lease_seconds / 3), max_retries=None,
                         kwargs={"transient_since": transient_since})
    if outcome is Outcome.stop_chain:
        task.request.chain = None
        task.request.callbacks = None
    return outcome.value


def _give_up(settings: Settings, job_id: str, stage: str) -> None:
    """Out of time for a transient error: fail the job rather than leave it running."""
    try:
        with session_scope(settings.database_url) as session:
            repo.mark_failed(session, job_id=job_id, code="service_unavailable",
                             message=f"the {stage} stage could not reach the database or broker "
                                     f"within its limit of {settings.hard_limit(stage):.0f} s")
    except Exception:  # still unreachable: the sweeper's lease checks are the last line
        log.warning("could not mark job %s failed", job_id, exc_info=True)


@app.task(name=stage_task_name("init"), **_TASK_OPTIONS)
def init_stage(self: Task, job_id: str, transient_since: float | None = None) -> str:
    return _deliver(self, "init", job_id, transient_since)


@app.task(name=stage_task_name("optimize"), **_TASK_OPTIONS)
def optimize_stage(self: Task, job_id: str, transient_since: float | None = None) -> str:
    return _deliver(self, "optimize", job_id, transient_since)


@app.task(name=stage_task_name("secondary"), **_TASK_OPTIONS)
def secondary_stage(self: Task, job_id: str, transient_since: float | None = None) -> str:
    return _deliver(self, "secondary", job_id, transient_since)


@app.task(name=stage_task_name("render"), **_TASK_OPTIONS)
def render_stage(self: Task, job_id: str, transient_since: float | None = None) -> str:
    return _deliver(self, "render", job_id, transient_since)


STAGE_TASKS = {"init": init_stage, "optimize": optimize_stage, "secondary": secondary_stage,
               "render": render_stage}


def wants_gpu(options: dict) -> bool:
    """Whether the job's optimize stage needs the GPU queue (MoSDS guidance)."""
    guidance = (options or {}).get("guidance") or {}
    return isinstance(guidance, dict) and guidance.get("backend") == "mosds"


def stage_queue(stage: str, options: dict, settings: Settings) -> str:
    return settings.queue("gpu" if stage == "optimize" and wants_gpu(options) else "cpu")


def stage_signatures(job_id: uuid.UUID | str, options: dict, settings: Settings,
                     stages: tuple[str, ...] = STAGE_NAMES) -> list:
    """Immutable, frozen (id-assigned) signatures of ``stages`` for one job."""
    signatures = []
    for stage in stages:
        signature = STAGE_TASKS[stage].si(str(job_id)).set(
            queue=stage_queue(stage, options, settings),
            time_limit=settings.hard_limit(stage), soft_time_limit=settings.soft_limit(stage))
        signature.freeze()
        signatures.append(signature)
    return signatures


def enqueue_job(job_id: uuid.UUID | str, *, settings: Settings | None = None,
                stages: tuple[str, ...] = STAGE_NAMES) -> list[str]:
    """Send the job's stage chain (all stages, or the given remaining ones) to the broker and
    record its task ids on the row.

    Call only after the row is committed, so the worker is sure to find it.
    """
    settings = settings or get_settings()
    with session_scope(settings.database_url) as session:
        job = repo.get_job(session, job_id=job_id)
        if job is None:
            raise LookupError(f"no job {job_id}")
        options = dict(job.options or {})
    signatures = stage_signatures(job_id, options, settings, stages)
    chain(*signatures).apply_async()
    task_ids = [s.id for s in signatures]
    with session_scope(settings.database_url) as session:
        repo.mark_enqueued(session, job_id=job_id, task_ids=task_ids,
                           queue=stage_queue("optimize", options, settings))
    return task_ids


def revoke_job_tasks(task_ids: list[str]) -> None:
    """Stop the job's messages that have not started (a running stage sees the canceled row)."""
    if task_ids:
        app.control.revoke(list(task_ids))
