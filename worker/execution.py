"""What one stage task does, apart from Celery: lease, history, progress, outcome.

A delivery of stage S for job J:
1. re-reads the row; a missing or finished job ends the chain here, a job past its wall-clock
   budget fails ``job_timeout``;
2. takes the job's lease (a live lease held by another delivery → try again later);
3. if S's artifacts already exist (a redelivered task), records a ``skipped`` attempt and lets the
   chain go on, unless a later stage has already started (then it is a stale duplicate: stop);
4. otherwise records a ``running`` attempt holding the delivery's lease token, and runs the stage
   (`StageContext.stages`: the `pipeline.stages.StageRunner` contract, `pipeline.stages` itself
   unless a test hands in a stand-in)
   in a private attempt directory (``.attempts/<run id>`` of the job directory, holding links to
   the job's files), writing progress to the row at most every ``progress_interval_s`` and
   raising `Canceled` inside the stage once the row says canceled;
5. commits: under the fence (`repository.fence_attempt`: the attempt still running under our
   token, the job's row locked) moves the outputs into the job directory and records them (size,
   media type, sha256) with the outcome; the last stage ends the job.

A heartbeat thread renews the job's and the attempt's lease while the stage runs, so a lost
host's attempt lapses after ``lease_seconds``; the sweeper then marks it lost and enqueues the
stage again. A first delivery that comes back late (it stalled, or lost the database for longer
than its lease) fails the fence and leaves the second delivery's files alone: results are
committed at most once per stage.

The database or broker being unreachable is waited out with back-off (`retry_transient`) up to the
stage's hard limit; progress writes that fail are skipped rather than stopping the stage.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import os
import random
import shutil
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from celery.exceptions import SoftTimeLimitExceeded

from pipeline import stages as pipeline_stages
from pipeline.errors import Canceled, ErrorCode, ExportError, InputError, SimulationDivergedError
from pipeline.stages import StageRunner, job_fraction
from store import repository as repo
from store.artifacts import ArtifactInfo, LocalArtifactStore, is_disk_full, media_type_for, sha256_file
from store.db import session_scope
from store.models import JobStatus, StageOutcome
from store.settings import STAGE_NAMES, Settings

log = logging.getLogger(__name__)
T = TypeVar("T")

# Failures that are not the user's and not transient, but common enough to name for clients.
PIPELINE_ERROR_CODES: dict[type[Exception], ErrorCode] = {
    SimulationDivergedError: ErrorCode.simulation_diverged, ExportError: ErrorCode.export_failed}
ATTEMPTS_DIR = ".attempts"
_LOW_DISK_BYTES = 1 << 20  # an error with less than this free on the job's disk is storage_full



class Outcome(str, enum.Enum):
    """What the task tells Celery to do next."""

    continue_chain = "continue"   # go on to the next stage
    stop_chain = "stop"           # job ended (or this delivery was a stale duplicate)
    retry_later = "retry"         # another delivery holds a live lease


class LeaseLost(Exception):
    """Our lease was taken over (we stalled past ``lease_seconds``): stop without writing."""


class JobOverBudget(Exception):
    """The job ran past its wall-clock budget (``max_job_wall_s``)."""


@dataclasses.dataclass
class StageContext:
    settings: Settings
    store: LocalArtifactStore
    worker_host: str
    task_id: str | None
    stages: StageRunner = dataclasses.field(default_factory=lambda: _process_stages)


# The stages this process runs: `pipeline.stages`, unless a test's launcher hands in a stand-in
# (`use_stages`) before the worker starts (its pool children fork with it).
_process_stages: StageRunner = pipeline_stages


def use_stages(runner: StageRunner) -> None:
    """Run this process's stage deliveries through ``runner`` instead of `pipeline.stages`."""
    global _process_stages
    _process_stages = runner


def process_stages() -> StageRunner:
    """The stage runner this process's deliveries use."""
    return _process_stages


def _transient_errors() -> tuple[type[BaseException], ...]:
    """Errors worth a retry with backoff: the database or the broker was briefly unreachable."""
    import redis.exceptions
    import sqlalchemy.exc

    return (sqlalchemy.exc.OperationalError, sqlalchemy.exc.InterfaceError,
            redis.exceptions.ConnectionError, redis.exceptions.TimeoutError)


TRANSIENT_ERRORS = _transient_errors()


def backoff_delay(failures: int, cap: float) -> float:
    """Seconds to wait after the ``failures``-th consecutive failure: 0.25 s doubling up to
    ``cap``, with ±25 % jitter so many waiting workers do not retry in step."""
    return min(cap, 0.25 * 2 ** max(failures - 1, 0)) * random.uniform(0.75, 1.25)


def retry_transient(fn: Callable[[], T], *, deadline: float, cap: float, what: str) -> T:
    """``fn()``, retried with back-off while it raises a transient error, until ``deadline``
    (``time.monotonic()``); the last error is raised once the deadline has passed."""
    failures = 0
    while True:
        try:
            return fn()
        except TRANSIENT_ERRORS:
            failures += 1
            delay = backoff_delay(failures, cap)
            if time.monotonic() + delay > deadline:
                raise
            if failures == 1:
                log.warning("%s: database or broker unreachable; retrying", what)
            time.sleep(delay)



def _wall_deadline(job, settings: Settings) -> float | None:
    """Epoch seconds at which the job's wall-clock budget ends (None: no budget or not started)."""
    if settings.max_job_wall_s <= 0 or job.started_at is None:
        return None
    return job.started_at.timestamp() + settings.max_job_wall_s


class _ProgressWriter:
    """The stage's progress callback: rate-limited row writes that double as cancel checks.

    A write the database refuses is skipped (the stage goes on; the heartbeat keeps the lease or
    the sweeper takes the attempt back), so an outage shorter than the lease costs nothing."""

    def __init__(self, ctx: StageContext, job_id: uuid.UUID, stage: str, token: str,
                 wall_deadline: float | None = None):
        self.ctx, self.job_id, self.stage, self.token = ctx, job_id, stage, token
        self.wall_deadline = wall_deadline
        self.last_write = 0.0
        self.writes = 0
        self.seconds_in_writes = 0.0

    def __call__(self, fraction: float, message: str = "") -> None:
        if self.wall_deadline is not None and time.time() > self.wall_deadline:
            raise JobOverBudget(str(self.job_id))
        now = time.monotonic()
        if now - self.last_write < self.ctx.settings.progress_interval_s and fraction < 1.0:
            return
        self.last_write = now
        try:
            status = self.write(job_fraction(self.stage, fraction), f"{self.stage}: {message}".rstrip(": "))
        except TRANSIENT_ERRORS:
            log.info("progress of job %s not written: database unreachable", self.job_id)
            return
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
    """Renews the job's and the attempt's lease from a thread, so long steps without progress
    calls keep them; stops once the lease was taken away."""

    def __init__(self, ctx: StageContext, job_id: uuid.UUID, token: str, run_id: int | None = None):
        self.ctx, self.job_id, self.token, self.run_id = ctx, job_id, token, run_id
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
                    if not repo.renew_attempt_lease(session, job_id=self.job_id, run_id=self.run_id,
                                                    token=self.token,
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


# --- attempt directories --------------------------------------------------------------------------

def _stage_outputs(stages, stage: str) -> set[str]:
    outputs = getattr(stages, "STAGE_OUTPUTS", None) or {}
    return set(outputs.get(stage, ()))


def _link_or_copy(source: Path, target: Path) -> None:
    try:
        os.link(source, target)
    except OSError:  # a file system without hard links
        shutil.copy2(source, target)


def make_attempt_dir(workdir: Path, run_id: int, skip: set[str]) -> Path:
    """A private directory for one attempt: links to the job's files (inputs, earlier stages'
    outputs, markers) except the names in ``skip`` (this stage's outputs, which the attempt
    writes afresh, so it can never write into a file the job directory still serves)."""
    scratch = workdir / ATTEMPTS_DIR / str(run_id)
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    for entry in workdir.iterdir():
        if entry.name == ATTEMPTS_DIR or entry.name in skip:
            continue
        if entry.is_dir():
            (scratch / entry.name).mkdir()
            for inner in entry.iterdir():
                if inner.is_file():
                    _link_or_copy(inner, scratch / entry.name / inner.name)
        elif entry.is_file():
            _link_or_copy(entry, scratch / entry.name)
    return scratch


def _move_outputs(scratch: Path, workdir: Path, names: list[str]) -> None:
    """Rename the attempt's outputs, then its new or changed markers, into the job directory."""
    for name in names:
        source = scratch / name
        if source.exists():  # absent: moved by an earlier try of this commit
            os.replace(source, workdir / name)
    for marker in sorted((scratch / ".stages").glob("*")) if (scratch / ".stages").is_dir() else []:
        target = workdir / ".stages" / marker.name
        if target.exists() and os.path.samefile(marker, target):
            continue  # a link to the job's own marker: nothing new
        target.parent.mkdir(exist_ok=True)
        os.replace(marker, target)


def _remove_other_attempt_dirs(workdir: Path, keep: Path) -> None:
    """Leftovers of attempts taken back (a lost host's partial outputs); a late one still running
    there fails, fenced, without touching the job."""
    for other in (workdir / ATTEMPTS_DIR).iterdir():
        if other != keep:
            shutil.rmtree(other, ignore_errors=True)


def remove_attempt_dir(workdir: Path, run_id: int) -> None:
    shutil.rmtree(Path(workdir) / ATTEMPTS_DIR / str(run_id), ignore_errors=True)


# --- one delivery ---------------------------------------------------------------------------------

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
        wall_deadline = _wall_deadline(job, settings)
        if wall_deadline is not None and time.time() > wall_deadline:
            repo.mark_failed(session, job_id=job_uuid, code="job_timeout",
                             message=_over_budget_message(settings))
            return Outcome.stop_chain
        if not repo.acquire_lease(session, job_id=job_uuid, token=token, seconds=settings.lease_seconds):
            return Outcome.retry_later
    try:
        with ctx.store.workdir(job_uuid) as workdir:
            return _run_with_lease(ctx, stages, stage, job_uuid, token, workdir)
    finally:
        try:
            with session_scope(settings.database_url) as session:
                repo.release_lease(session, job_id=job_uuid, token=token)
        except TRANSIENT_ERRORS:  # it lapses by itself
            log.warning("could not release the lease of job %s", job_uuid)


def _over_budget_message(settings: Settings) -> str:
    return f"the job ran past its wall-clock budget of {settings.max_job_wall_s:.0f} s"


def _run_with_lease(ctx: StageContext, stages: StageRunner, stage: str, job_id: uuid.UUID, token: str,
                    workdir: Path) -> Outcome:
    settings = ctx.settings
    deadline = time.monotonic() + settings.hard_limit(stage)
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
                             message=f"the {stage} stage lost its worker {crashed} times")
            repo.close_unfinished_attempts(session, job_id=job_id, outcome=StageOutcome.lost,
                                           error_code="worker_lost")
            return Outcome.stop_chain
        run = repo.start_stage(session, job_id=job_id, stage=stage, worker_host=ctx.worker_host,
                               task_id=ctx.task_id, progress=job_fraction(stage, 1.0 if done else 0.0),
                               token=token, skipped=done)
        run_id = run.id
        if not done:
            repo.set_attempt_lease(session, run_id=run_id, token=token, seconds=settings.lease_seconds)
        job = repo.get_job(session, job_id=job_id)
        wall_deadline = _wall_deadline(job, settings) if job is not None else None
    scratch = None
    try:
        if done:
            names = stages.run_stage(stage, workdir)  # returns the recorded names without work
            return _commit(ctx, stage, job_id, run_id, token, workdir, None, names,
                           StageOutcome.skipped, deadline)
        scratch = make_attempt_dir(workdir, run_id, _stage_outputs(stages, stage))
        progress = _ProgressWriter(ctx, job_id, stage, token, wall_deadline)
        with _Heartbeat(ctx, job_id, token, run_id):
            names = stages.run_stage(stage, scratch, progress)
        return _commit(ctx, stage, job_id, run_id, token, workdir, scratch, names,
                       StageOutcome.succeeded, deadline)
    except Canceled:
        _close(settings, run_id, StageOutcome.canceled, None, deadline)
        return Outcome.stop_chain
    except LeaseLost:
        _close(settings, run_id, StageOutcome.lost, "lease_lost", deadline, token=token)
        return Outcome.stop_chain
    except JobOverBudget:
        _fail(settings, job_id, run_id, token, "job_timeout", _over_budget_message(settings), deadline)
        return Outcome.stop_chain
    except InputError as exc:
        _fail(settings, job_id, run_id, token, exc.code, exc.message, deadline)
        return Outcome.stop_chain
    except SoftTimeLimitExceeded:
        _fail(settings, job_id, run_id, token, "stage_timeout",
              f"the {stage} stage ran past its limit of {settings.soft_limit(stage):.0f} s", deadline)
        return Outcome.stop_chain
    except TRANSIENT_ERRORS:
        _close(settings, run_id, StageOutcome.failed, "transient", deadline)
        raise
    except Exception as exc:
        if is_disk_full(exc) or shutil.disk_usage(workdir).free < _LOW_DISK_BYTES:
            log.warning("stage %s of job %s: the artifact disk is full", stage, job_id)
            if scratch is not None:     # the space is free again by the time the failure is seen
                remove_attempt_dir(workdir, run_id)
            _fail(settings, job_id, run_id, token, "storage_full",
                  f"the {stage} stage's outputs do not fit on the artifact disk", deadline)
            return Outcome.stop_chain
        log.exception("stage %s of job %s failed", stage, job_id)
        code = PIPELINE_ERROR_CODES.get(type(exc), ErrorCode.internal_error)
        _fail(settings, job_id, run_id, token, code, f"the {stage} stage failed ({type(exc).__name__})", deadline)
        return Outcome.stop_chain
    finally:
        if scratch is not None:
            remove_attempt_dir(workdir, run_id)


def _commit(ctx: StageContext, stage: str, job_id: uuid.UUID, run_id: int, token: str, workdir: Path,
            scratch: Path | None, names: list[str], outcome: StageOutcome, deadline: float) -> Outcome:
    """Move the attempt's outputs in and record them, under the fence, retrying while the
    database is away; raises `LeaseLost` when the attempt was taken back meanwhile (`Canceled`
    when the job was canceled)."""
    settings = ctx.settings

    def once() -> Outcome:
        with session_scope(settings.database_url) as session:
            fenced_run = run_id if outcome is StageOutcome.succeeded else None  # skipped: finished
            if not repo.fence_attempt(session, job_id=job_id, run_id=fenced_run, token=token,
                                      seconds=settings.lease_seconds):
                job = repo.get_job(session, job_id=job_id)
                if job is not None and job.status == JobStatus.canceled.value:
                    raise Canceled(f"job {job_id} was canceled")
                raise LeaseLost(str(job_id))
            if scratch is not None:
                _move_outputs(scratch, workdir, names)
                _remove_other_attempt_dirs(workdir, keep=scratch)
            repo.record_artifacts(session, job_id=job_id, stage=stage, infos=_artifact_infos(workdir, names))
            repo.finish_stage(session, run_id=run_id, outcome=outcome)
            if stage == STAGE_NAMES[-1]:
                repo.mark_succeeded(session, job_id=job_id)
                return Outcome.stop_chain
            job = repo.get_job(session, job_id=job_id)
            return Outcome.stop_chain if job is None or job.is_terminal else Outcome.continue_chain

    return retry_transient(once, deadline=deadline, cap=settings.transient_backoff_max_s,
                           what=f"committing {stage} of job {job_id}")


def _close(settings: Settings, run_id: int, outcome: StageOutcome, code: str | None, deadline: float,
           token: str | None = None) -> None:
    def once() -> None:
        with session_scope(settings.database_url) as session:
            if token is None:
                repo.finish_stage(session, run_id=run_id, outcome=outcome, error_code=code)
            else:  # only if the sweeper has not closed it already
                repo.finish_running_stage(session, run_id=run_id, token=token, outcome=outcome,
                                          error_code=code)

    retry_transient(once, deadline=deadline, cap=settings.transient_backoff_max_s,
                    what=f"closing stage attempt {run_id}")


def _fail(settings: Settings, job_id: uuid.UUID, run_id: int, token: str, code: str, message: str,
          deadline: float) -> None:
    """Fail the job, fenced like a commit: a delivery whose attempt was taken back (it came back
    late) fails nothing but its own attempt, never the job another delivery is running."""
    def once() -> None:
        with session_scope(settings.database_url) as session:
            if not repo.fence_attempt(session, job_id=job_id, run_id=run_id, token=token,
                                      seconds=settings.lease_seconds):
                log.info("job %s: attempt %s was taken back; not failing the job", job_id, run_id)
                return
            repo.finish_stage(session, run_id=run_id, outcome=StageOutcome.failed, error_code=code)
            repo.mark_failed(session, job_id=job_id, code=code, message=message)

    retry_transient(once, deadline=deadline, cap=settings.transient_backoff_max_s,
                    what=f"failing job {job_id}")
