"""The sweeper: repairs what the broker cannot.

* A job left ``queued`` longer than ``queued_timeout_s`` whose messages are nowhere in the broker
  (its enqueue failed after the row was committed, a Redis restart lost them, or a dead worker
  had reserved them) is enqueued again. Only one sweeper wins the
  conditional update, so several workers may sweep at once.
* A ``running`` job between stages (no attempt running, no live lease) untouched as long, whose
  messages are gone too (the chain's next step was never sent), gets its remaining stages
  enqueued again.
* A running attempt whose lease lapsed more than ``lease_grace_s`` ago (its worker host died,
  or lost the database for longer than the lease) is marked ``lost`` and its stage enqueued
  again, judged from the database alone: the broker would hand the dead worker's message back
  only after its visibility timeout (hours). An attempt that had already run past its stage's
  hard limit fails the job with ``stage_timeout`` instead, and a stage lost
  ``max_stage_attempts`` times fails it with ``worker_lost``.
* A ``running`` job whose current attempt outlived its stage's hard limit and whose lease nobody
  renews (no live worker) is failed with ``stage_timeout``.
* A job that needs the ``gpu`` queue (MoSDS guidance) when no worker has consumed it for
  ``routing_wait_s`` fails with ``guidance_unavailable`` (`worker.registry`).
* A running job past its wall-clock budget (``max_job_wall_s``) with no live lease fails with
  ``job_timeout``.

`run_forever` is the loop `sketch2motion worker` starts in a thread; `gc` is retention.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import logging
import threading
import time

from store import repository as repo
from store.artifacts import store_from_settings
from store.db import session_scope
from store.models import TERMINAL_STATUSES, StageOutcome, utcnow
from store.settings import STAGE_NAMES, Settings

log = logging.getLogger(__name__)
# kombu's Redis transport keeps messages of priority p > 0 under "<queue>\x06\x16<p>".
_PRIORITY_SEP = "\x06\x16"
_PRIORITY_STEPS = (3, 6, 9)


@dataclasses.dataclass
class SweepReport:
    requeued: list[str] = dataclasses.field(default_factory=list)
    timed_out: list[str] = dataclasses.field(default_factory=list)
    still_in_broker: list[str] = dataclasses.field(default_factory=list)
    resumed: list[str] = dataclasses.field(default_factory=list)
    recovered: list[str] = dataclasses.field(default_factory=list)   # lost attempts re-enqueued
    failed: list[str] = dataclasses.field(default_factory=list)      # given up (typed codes)

    @property
    def changed(self) -> bool:
        return bool(self.requeued or self.resumed or self.timed_out or self.recovered or self.failed)


def broker_task_ids(settings: Settings, *, now: float | None = None) -> set[str]:
    """Ids of every task message waiting in our queues or reserved (unacked) by a worker recently.

    A message reserved longer ago than ``queued_timeout_s`` whose job still waits is taken to be
    a dead worker's: kombu would hand it back only after the visibility timeout (hours), so it does
    not count as being in the broker. (A live worker's is at worst delivered twice, which the
    lease and the stage markers make harmless.)"""
    import redis

    client = redis.Redis.from_url(settings.broker_url, socket_timeout=5)
    now = time.time() if now is None else now
    try:
        ids: set[str] = set()
        for logical in ("cpu", "gpu"):
            base = settings.queue(logical)
            for key in [base] + [f"{base}{_PRIORITY_SEP}{p}" for p in _PRIORITY_STEPS]:
                for raw in client.lrange(key, 0, -1):
                    ids.update(_message_ids(raw))
        recent: list = list(client.zrangebyscore("unacked_index", now - settings.queued_timeout_s, "+inf"))
        reserved: list = list(client.hmget("unacked", recent)) if recent else []
        for entry in reserved:
            try:
                ids.update(_message_ids(json.loads(entry)[0]))
            except (ValueError, IndexError, TypeError, KeyError):
                continue
        return ids
    finally:
        client.close()


def _message_ids(message: bytes | str | dict) -> set[str]:
    try:
        decoded = message if isinstance(message, dict) else json.loads(message)
        task_id = decoded.get("headers", {}).get("id")
    except (ValueError, AttributeError):
        return set()
    return {task_id} if task_id else set()


def sweep_once(settings: Settings, *, now: dt.datetime | None = None) -> SweepReport:
    from worker.tasks import enqueue_job

    now = now or utcnow()
    report = SweepReport()
    cutoff = now - dt.timedelta(seconds=settings.queued_timeout_s)
    with session_scope(settings.database_url) as session:
        stale = [(job.id, list(job.task_ids or [])) for job in
                 repo.stale_queued_jobs(session, enqueued_before=cutoff)]
    in_broker = broker_task_ids(settings) if stale else set()
    for job_id, task_ids in stale:
        if in_broker.intersection(task_ids):
            report.still_in_broker.append(str(job_id))  # waiting its turn behind other jobs
            continue
        with session_scope(settings.database_url) as session:
            claimed = repo.claim_stale_queued(session, job_id=job_id, enqueued_before=cutoff)
        if claimed:
            enqueue_job(job_id, settings=settings)
            report.requeued.append(str(job_id))
    report.timed_out = fail_overdue(settings, now=now)
    report.recovered, report.failed = recover_lost_attempts(settings, now=now)
    report.resumed = resume_stalled(settings, cutoff=cutoff, in_broker=in_broker if stale else None)
    report.failed += fail_unroutable(settings, now=now) + fail_over_budget(settings, now=now)
    return report


def _remaining_stages(session, job_id) -> tuple[str, ...]:
    done = repo.finished_stages(session, job_id=job_id)
    return tuple(s for s in STAGE_NAMES if s not in done)


def recover_lost_attempts(settings: Settings, *, now: dt.datetime) -> tuple[list[str], list[str]]:
    """Take back attempts whose lease lapsed; returns (re-enqueued job ids, failed job ids)."""
    from worker.tasks import enqueue_job

    expired_before = now - dt.timedelta(seconds=settings.lease_grace_s)
    recovered: list[str] = []
    failed: list[str] = []
    with session_scope(settings.database_url) as session:
        lapsed = repo.lapsed_attempts(session, expired_before=expired_before)
    for attempt in lapsed:
        job_id = str(attempt.job_id)
        ran_for = (now - attempt.started_at).total_seconds()
        with session_scope(settings.database_url) as session:
            if not repo.mark_attempt_lost(session, job_id=attempt.job_id, run_id=attempt.run_id,
                                          token=attempt.token, expired_before=expired_before):
                continue  # another sweeper, or the worker came back and closed it
            lost = repo.unfinished_attempts(session, job_id=attempt.job_id, stage=attempt.stage)
            remaining = _remaining_stages(session, attempt.job_id)
            give_up = _give_up_reason(settings, attempt.stage, ran_for, lost)
            if give_up is not None:
                if repo.mark_failed(session, job_id=attempt.job_id, code=give_up[0], message=give_up[1]):
                    failed.append(job_id)
                continue
        if remaining:
            enqueue_job(attempt.job_id, settings=settings, stages=remaining)
            recovered.append(job_id)
    return recovered, failed


def _give_up_reason(settings: Settings, stage: str, ran_for: float, lost: int) -> tuple[str, str] | None:
    """(code, message) when a lost attempt's stage should not be tried again, else None."""
    if ran_for >= settings.hard_limit(stage):
        return "stage_timeout", f"the {stage} stage exceeded its limit of {settings.hard_limit(stage):.0f} s"
    if lost >= settings.max_stage_attempts:
        return "worker_lost", f"the {stage} stage lost its worker {lost} times"
    return None


def fail_unroutable(settings: Settings, *, now: dt.datetime) -> list[str]:
    """Fail jobs waiting for the gpu queue when no worker has consumed it for ``routing_wait_s``."""
    import redis

    from worker.registry import last_seen

    gpu_queue = settings.queue("gpu")
    with session_scope(settings.database_url) as session:
        waiting = [job.id for job in repo.running_jobs_needing(session, queue=gpu_queue, stage="optimize")]
    if not waiting:
        return []
    client = redis.Redis.from_url(settings.broker_url, socket_timeout=5)
    try:
        seen = last_seen(client, gpu_queue)
    finally:
        client.close()
    if seen is not None and now.timestamp() - seen < settings.routing_wait_s:
        return []
    failed = []
    with session_scope(settings.database_url) as session:
        for job_id in waiting:
            job = repo.get_job(session, job_id=job_id)
            if job is None or (now - job.created_at).total_seconds() < settings.routing_wait_s:
                continue  # give a fresh job the same wait a GPU worker restart would need
            if repo.mark_failed(session, job_id=job_id, code="guidance_unavailable",
                                message=f"no GPU worker for MoSDS guidance has been seen for "
                                        f"{settings.routing_wait_s:.0f} s"):
                repo.close_unfinished_attempts(session, job_id=job_id, outcome=StageOutcome.lost,
                                               error_code="guidance_unavailable")
                failed.append(str(job_id))
    return failed


def fail_over_budget(settings: Settings, *, now: dt.datetime) -> list[str]:
    """Fail running jobs past their wall-clock budget that no live delivery is running (a live
    one fails itself at its next progress report)."""
    if settings.max_job_wall_s <= 0:
        return []
    started_before = now - dt.timedelta(seconds=settings.max_job_wall_s)
    failed = []
    with session_scope(settings.database_url) as session:
        for job in repo.running_jobs_started_before(session, started_before=started_before, now=now):
            if repo.mark_failed(session, job_id=job.id, code="job_timeout",
                                message=f"the job ran past its wall-clock budget of "
                                        f"{settings.max_job_wall_s:.0f} s"):
                repo.close_unfinished_attempts(session, job_id=job.id, outcome=StageOutcome.lost,
                                               error_code="job_timeout")
                failed.append(str(job.id))
    return failed


def resume_stalled(settings: Settings, *, cutoff: dt.datetime, in_broker: set[str] | None) -> list[str]:
    """Re-enqueue the remaining stages of running jobs whose next message went missing."""
    from worker.tasks import enqueue_job

    with session_scope(settings.database_url) as session:
        stalled = [(job.id, list(job.task_ids or []), repo.finished_stages(session, job_id=job.id))
                   for job in repo.stalled_running_jobs(session, updated_before=cutoff)]
    if not stalled:
        return []
    in_broker = broker_task_ids(settings) if in_broker is None else in_broker
    resumed = []
    for job_id, task_ids, done in stalled:
        remaining = tuple(s for s in STAGE_NAMES if s not in done)
        if not remaining or in_broker.intersection(task_ids):
            continue
        with session_scope(settings.database_url) as session:
            claimed = repo.claim_stalled_running(session, job_id=job_id, updated_before=cutoff)
        if claimed:
            enqueue_job(job_id, settings=settings, stages=remaining)
            resumed.append(str(job_id))
    return resumed


def fail_overdue(settings: Settings, *, now: dt.datetime) -> list[str]:
    limits = {stage: settings.hard_limit(stage) for stage in settings.stage_time_limits}
    failed = []
    with session_scope(settings.database_url) as session:
        for job, run in repo.overdue_running_jobs(session, now=now, hard_limits=limits,
                                                  default_limit=3600.0):
            limit = settings.hard_limit(run.stage)
            if repo.mark_failed(session, job_id=job.id, code="stage_timeout",
                                message=f"the {run.stage} stage exceeded its limit of {limit:.0f} s "
                                        "and no worker is running it"):
                failed.append(str(job.id))
            repo.finish_stage(session, run_id=run.id, outcome=StageOutcome.lost, error_code="stage_timeout")
    return failed


def run_forever(settings: Settings, stop: threading.Event) -> None:
    """Sweep every ``sweep_interval_s`` until ``stop`` is set; errors are logged, not fatal."""
    while not stop.wait(settings.sweep_interval_s):
        try:
            report = sweep_once(settings)
            if report.changed:
                log.info("sweeper: requeued %s, resumed %s, recovered %s, timed out %s, failed %s",
                         report.requeued, report.resumed, report.recovered, report.timed_out,
                         report.failed)
        except Exception:
            log.warning("sweep failed", exc_info=True)


@dataclasses.dataclass
class GcReport:
    jobs_deleted: int = 0
    orphan_dirs_deleted: int = 0


def gc(settings: Settings, *, older_than_days: float, now: dt.datetime | None = None) -> GcReport:
    """Delete finished jobs created more than ``older_than_days`` ago, rows and artifacts, and
    job directories that have no row (an interrupted submit) once they are that old too."""
    now = now or utcnow()
    cutoff = now - dt.timedelta(days=older_than_days)
    store = store_from_settings(settings)
    report = GcReport()
    terminal = {s.value for s in TERMINAL_STATUSES}
    while True:
        with session_scope(settings.database_url) as session:
            batch = [job.id for job in repo.jobs_created_before(session, cutoff=cutoff, statuses=terminal)]
            for job_id in batch:
                repo.delete_job(session, job_id=job_id)
        for job_id in batch:  # rows first: a reader never sees a row without its files
            store.delete(job_id)
        report.jobs_deleted += len(batch)
        if not batch:
            break
    on_disk = store.job_ids()
    with session_scope(settings.database_url) as session:
        known = repo.existing_job_ids(session, job_ids=on_disk)
    for dir_id in on_disk:
        if dir_id not in known and store.modified_at(dir_id) < cutoff.timestamp():
            store.delete(dir_id)
            report.orphan_dirs_deleted += 1
    return report
