"""What one stage task does, apart from Celery: lease, history, progress, outcome.

A delivery of stage S for job J:
1. re-reads the row; a missing or finished job ends the chain here;
2. takes the job's lease (a live lease held by another delivery → try again later);
3. if S's artifacts already exist (a redelivered task), records a ``skipped`` attempt and lets the
   chain go on, unless a later stage has already started (then it is a stale duplicate: stop);
4. otherwise runs the stage (`StageContext.stages`, the `pipeline.stages.StageRunner` contract:
   `pipeline.stages` itself unless a test hands in a stand-in), writing progress to the row at most every
   ``progress_interval_s`` and raising `Canceled` inside the stage once the row says canceled;
5. records artifacts (size, media type, sha256) and the outcome; the last stage ends the job.

A heartbeat thread renews the lease while the stage runs, so a killed worker's lease lapses after
``lease_seconds`` and the redelivered message can take over.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import threading
import time
import uuid
from pathlib import Path

from celery.exceptions import SoftTimeLimitExceeded

from pipeline import stages as pipeline_stages
from pipeline.errors import Canceled, ErrorCode, ExportError, InputError, SimulationDivergedError
from pipeline.stages import StageRunner, job_fraction
from store import repository as repo
from store.artifacts import ArtifactInfo, LocalArtifactStore, media_type_for, sha256_file
from store.db import session_scope
from store.models import JobStatus, StageOutcome
from store.settings import STAGE_NAMES, Settings

log = logging.getLogger(__name__)

# Failures that are not the user's and not transient, but common enough to name for clients.
PIPELINE_ERROR_CODES: dict[type[Exception], ErrorCode] = {
    SimulationDivergedError: ErrorCode.simulation_diverged, ExportError: ErrorCode.export_failed}



class Outcome(str, enum.Enum):
    """What the task tells Celery to do next."""

    continue_chain = "continue"   # go on to the next stage
    stop_chain = "stop"           # job ended (or this delivery was a stale duplicate)
    retry_later = "retry"         # another delivery holds a live lease


class LeaseLost(Exception):
    """Our lease was taken over (we stalled past ``lease_seconds``): stop without writing."""


@dataclasses.dataclass
class StageContext:
    settings: Settings
    store: LocalArtifactStore
    worker_host: str
    task_id: str | None
    stages: StageRunner = pipeline_stages


class _ProgressWriter:
    """The stage's progress callback: rate-limited row writes that double as cancel checks."""

    def __init__(self, ctx: StageContext, job_id: uuid.UUID, stage: str, token: str):
        self.ctx, self.job_id, self.stage, self.token = ctx, job_id, stage, token
        self.last_write = 0.0
        self.writes = 0
        self.seconds_in_writes = 0.0

    def __call__(self, fraction: float, message: str = "") -> None:
        now = time.monotonic()
        if now - self.last_write < self.ctx.settings.progress_interval_s and fraction < 1.0:
            return
        self.last_write = now
        status = self.write(job_fraction(self.stage, fraction), f"{self.stage}: {message}".rstrip(": "))
        if status != JobStatus.running.value:
            if status == "lease_lost":
                raise LeaseLost(str(self.job_id))
            raise Canceled(f"job {self.job_id} is {status}")

    def write(self, progress: float, message: str) -> str | None:
        t0 = time.perf_counter()
        with session_scope(self.ctx.settings.database_url) as session:
            status = repo.write_progress(session, job_id=self.job_id, token=self.token, progress=progress,
                                         message=message, lease_seconds=self.ctx.settings.lease_seconds)
        self.writes += 1
        self.seconds_in_writes += time.perf_counter() - t0
        return status


class _Heartbeat:
    """Renews the lease from a thread, so long steps without progress calls keep it."""

    def __init__(self, ctx: StageContext, job_id: uuid.UUID, token: str):
        self.ctx, self.job_id, self.token = ctx, job_id, token
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self.run, name=f"lease-{job_id}", daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop_event.set()
        self.thread.join(timeout=5)

    def run(self) -> None:
        interval = self.ctx.settings.lease_seconds / 3
        while not self.stop_event.wait(interval):
            try:
                with session_scope(self.ctx.settings.database_url) as session:
                    if not repo.renew_lease(session, job_id=self.job_id, token=self.token,
                                            seconds=self.ctx.settings.lease_seconds):
                        return
            except Exception:  # a missed renewal is retried; the stage itself decides the outcome
                log.warning("lease renewal failed for job %s", self.job_id, exc_info=True)


def _artifact_infos(workdir: Path, names: list[str]) -> list[ArtifactInfo]:
    infos = []
    for name in names:
        path = workdir / name
        st = path.stat()
        infos.append(ArtifactInfo(name=name, size=st.st_size, media_type=media_type_for(name),
                                  checksum=sha256_file(path), mtime=st.st_mtime))
    return infos


def _later_stages(stage: str) -> list[str]:
    return list(STAGE_NAMES[STAGE_NAMES.index(stage) + 1:])


def run_stage_delivery(ctx: StageContext, stage: str, job_id: str) -> Outcome:
    """Handle one delivery of ``stage`` for ``job_id`` (see the module docstring)."""
    settings = ctx.settings
    job_uuid = uuid.UUID(str(job_id))
    token = uuid.uuid4().hex
    stages = ctx.stages
    with session_scope(settings.database_url) as session:
        job = repo.get_job(session, job_id=job_uuid)
        if job is None or job.is_terminal:
            return Outcome.stop_chain
        if not repo.acquire_lease(session, job_id=job_uuid, token=token, seconds=settings.lease_seconds):
            return Outcome.retry_later
    try:
        with ctx.store.workdir(job_uuid) as workdir:
            return _run_with_lease(ctx, stages, stage, job_uuid, token, workdir)
    finally:
        with session_scope(settings.database_url) as session:
            repo.release_lease(session, job_id=job_uuid, token=token)


def _run_with_lease(ctx: StageContext, stages: StageRunner, stage: str, job_id: uuid.UUID, token: str,
                    workdir: Path) -> Outcome:
    settings = ctx.settings
    try:
        done = stages.stage_is_done(stage, workdir)
    except Exception:  # job.json or inputs gone (deleted under a queued job): nothing can run
        log.exception("job %s: cannot read the job directory", job_id)
        with session_scope(settings.database_url) as session:
            repo.mark_failed(session, job_id=job_id, code="internal_error",
                             message="the job's files are missing or unreadable")
        return Outcome.stop_chain
    with session_scope(settings.database_url) as session:
        if done and repo.later_stage_started(session, job_id=job_id, stages=_later_stages(stage)):
            return Outcome.stop_chain  # a stale duplicate: the chain already moved on
        crashed = repo.unfinished_attempts(session, job_id=job_id, stage=stage)
        if not done and crashed >= settings.max_stage_attempts:
            repo.mark_failed(session, job_id=job_id, code="worker_lost",
                             message=f"the {stage} stage stopped its worker {crashed} times")
            repo.close_unfinished_attempts(session, job_id=job_id, outcome=StageOutcome.lost,
                                           error_code="worker_lost")
            return Outcome.stop_chain
        run = repo.start_stage(session, job_id=job_id, stage=stage, worker_host=ctx.worker_host,
                               task_id=ctx.task_id, progress=job_fraction(stage, 1.0 if done else 0.0),
                               token=token, skipped=done)
        run_id = run.id
    if done:
        names = stages.run_stage(stage, workdir)  # returns the recorded names without work
        return _finish(ctx, stage, job_id, run_id, workdir, names, StageOutcome.skipped)

    progress = _ProgressWriter(ctx, job_id, stage, token)
    try:
        with _Heartbeat(ctx, job_id, token):
            names = stages.run_stage(stage, workdir, progress)
    except Canceled:
        _close(settings, run_id, StageOutcome.canceled, None)
        return Outcome.stop_chain
    except LeaseLost:
        _close(settings, run_id, StageOutcome.lost, "lease_lost")
        return Outcome.stop_chain
    except InputError as exc:
        _fail(settings, job_id, run_id, exc.code, exc.message)
        return Outcome.stop_chain
    except SoftTimeLimitExceeded:
        _fail(settings, job_id, run_id, "stage_timeout",
              f"the {stage} stage ran past its limit of {settings.soft_limit(stage):.0f} s")
        return Outcome.stop_chain
    except TRANSIENT_ERRORS:
        _close(settings, run_id, StageOutcome.failed, "transient")
        raise
    except Exception as exc:
        log.exception("stage %s of job %s failed", stage, job_id)
        code = PIPELINE_ERROR_CODES.get(type(exc), ErrorCode.internal_error)
        _fail(settings, job_id, run_id, code, f"the {stage} stage failed ({type(exc).__name__})")
        return Outcome.stop_chain
    return _finish(ctx, stage, job_id, run_id, workdir, names, StageOutcome.succeeded)


def _finish(ctx: StageContext, stage: str, job_id: uuid.UUID, run_id: int, workdir: Path,
            names: list[str], outcome: StageOutcome) -> Outcome:
    infos = _artifact_infos(workdir, names)
    with session_scope(ctx.settings.database_url) as session:
        repo.record_artifacts(session, job_id=job_id, stage=stage, infos=infos)
        repo.finish_stage(session, run_id=run_id, outcome=outcome)
        if stage == STAGE_NAMES[-1]:
            repo.mark_succeeded(session, job_id=job_id)
            return Outcome.stop_chain
        job = repo.get_job(session, job_id=job_id)
        return Outcome.stop_chain if job is None or job.is_terminal else Outcome.continue_chain


def _close(settings: Settings, run_id: int, outcome: StageOutcome, code: str | None) -> None:
    with session_scope(settings.database_url) as session:
        repo.finish_stage(session, run_id=run_id, outcome=outcome, error_code=code)


def _fail(settings: Settings, job_id: uuid.UUID, run_id: int, code: str, message: str) -> None:
    with session_scope(settings.database_url) as session:
        repo.finish_stage(session, run_id=run_id, outcome=StageOutcome.failed, error_code=code)
        repo.mark_failed(session, job_id=job_id, code=code, message=message)


def _transient_errors() -> tuple[type[BaseException], ...]:
    """Errors worth a retry with backoff: the database or the broker was briefly unreachable."""
    import redis.exceptions
    import sqlalchemy.exc

    return (sqlalchemy.exc.OperationalError, sqlalchemy.exc.InterfaceError,
            redis.exceptions.ConnectionError, redis.exceptions.TimeoutError)


TRANSIENT_ERRORS = _transient_errors()
