"""The sweeper: repairs what the broker cannot.

* A job left ``queued`` longer than ``queued_timeout_s`` whose messages are nowhere in the broker
  (its enqueue failed after the row was committed) is enqueued again. Only one sweeper wins the
  conditional update, so several workers may sweep at once.
* A ``running`` job between stages (no attempt running, no live lease) untouched as long, whose
  messages are gone too (the chain's next step was never sent), gets its remaining stages
  enqueued again.
* A ``running`` job whose current attempt outlived its stage's hard limit, whose lease nobody
  renews (no live worker) and whose message had time to be redelivered, is failed with
  ``stage_timeout``.

`run_forever` is the loop `sketch2motion worker` starts in a thread; `gc` is retention.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import logging
import threading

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


def broker_task_ids(settings: Settings) -> set[str]:
    """Ids of every task message waiting in our queues or reserved (unacked) by a worker."""
    import redis

    client = redis.Redis.from_url(settings.broker_url, socket_timeout=5)
    try:
        ids: set[str] = set()
        for logical in ("cpu", "gpu"):
            base = settings.queue(logical)
            for key in [base] + [f"{base}{_PRIORITY_SEP}{p}" for p in _PRIORITY_STEPS]:
                for raw in client.lrange(key, 0, -1):
                    ids.update(_message_ids(raw))
        for raw in client.hvals("unacked"):
            try:
                ids.update(_message_ids(json.loads(raw)[0]))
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
    report.resumed = resume_stalled(settings, cutoff=cutoff, in_broker=in_broker if stale else None)
    report.timed_out = fail_overdue(settings, now=now)
    return report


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
    # A dead worker's message comes back after the visibility timeout; only when that chance has
    # passed too is the job given up on.
    redelivery = settings.broker_visibility_timeout_s + 2 * settings.broker_restore_interval_s
    limits = {stage: max(settings.hard_limit(stage), redelivery) for stage in settings.stage_time_limits}
    failed = []
    with session_scope(settings.database_url) as session:
        for job, run in repo.overdue_running_jobs(session, now=now, hard_limits=limits,
                                                  default_limit=max(3600.0, redelivery)):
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
            if report.requeued or report.resumed or report.timed_out:
                log.info("sweeper: requeued %s, resumed %s, timed out %s",
                         report.requeued, report.resumed, report.timed_out)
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
