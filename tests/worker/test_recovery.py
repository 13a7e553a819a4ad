"""Recovery in-process, with the fake stages: the sweeper takes back an attempt whose lease
lapsed (from the database alone), a late first delivery cannot overwrite or fail what the second
one committed, outages are waited out inside a delivery, and the routing and budget checks fail
jobs with their codes. Real processes and real faults are in tests/faults."""

from __future__ import annotations

import datetime as dt
import errno
import threading
import time
import uuid

import pytest
import sqlalchemy.exc
from sqlalchemy import update

from tests.worker import fake_stages
from tests.worker.test_execution import _history, _job, _queued_job
from store import repository as repo
from store.artifacts import is_disk_full, sha256_file
from store.db import session_scope
from store.models import Job, StageRun, utcnow
from worker import execution, sweeper
from worker.execution import Outcome, retry_transient, run_stage_delivery


@pytest.fixture
def enqueued(monkeypatch):
    """Record what the sweeper enqueues instead of sending it to a broker."""
    from worker import tasks

    calls = []
    monkeypatch.setattr(tasks, "enqueue_job", lambda job_id, settings=None, stages=None:
                        calls.append((str(job_id), tuple(stages or ()))))
    return calls


def _expire_leases(ctx, job_id, seconds_ago: float = 3600) -> None:
    past = utcnow() - dt.timedelta(seconds=seconds_ago)
    with session_scope(ctx.settings.database_url) as s:
        s.execute(update(Job).where(Job.id == job_id).values(lease_expires_at=past))
        s.execute(update(StageRun).where(StageRun.job_id == job_id).values(lease_expires_at=past))


def _stalled_delivery(ctx, monkeypatch, job_id, stage: str, release: threading.Event, content: bytes):
    """Start a delivery of ``stage`` whose stage blocks until ``release`` and whose heartbeat is
    dead (a stalled or partitioned host), then writes ``content`` to its outputs (empty: fails
    with an I/O error)."""
    real_run_stage = fake_stages.run_stage
    started = threading.Event()
    result: dict = {}

    def stalled(stage_name, workdir, progress=None):
        if threading.current_thread().name != "stalled":
            return real_run_stage(stage_name, workdir, progress)
        started.set()
        release.wait(10)
        if not content:
            raise OSError(errno.EIO, "input/output error")
        for name in fake_stages.OUTPUTS[stage_name]:
            (workdir / name).write_bytes(content)
        (workdir / ".stages").mkdir(exist_ok=True)
        (workdir / ".stages" / f"{stage_name}.json").write_text("{}")
        return list(fake_stages.OUTPUTS[stage_name])

    monkeypatch.setattr(fake_stages, "run_stage", stalled)
    real_heartbeat = execution._Heartbeat.run
    monkeypatch.setattr(execution._Heartbeat, "run", lambda self: None
                        if threading.current_thread().name.startswith("lease-") and
                        self.token == result.get("token") else real_heartbeat(self))
    real_acquire = repo.acquire_lease

    def remember_token(session, *, job_id, token, seconds):
        if threading.current_thread().name == "stalled":
            result["token"] = token
        return real_acquire(session, job_id=job_id, token=token, seconds=seconds)

    monkeypatch.setattr(repo, "acquire_lease", remember_token)

    def deliver():
        result["outcome"] = run_stage_delivery(ctx, stage, str(job_id))

    thread = threading.Thread(target=deliver, name="stalled")
    thread.start()
    assert started.wait(10)
    return thread, result


def test_a_lapsed_attempt_is_taken_back_and_a_late_first_delivery_changes_nothing(ctx, monkeypatch,
                                                                                    enqueued):
    job_id = _queued_job(ctx)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain
    release = threading.Event()
    first, result = _stalled_delivery(ctx, monkeypatch, job_id, "optimize", release, b"late first")
    _expire_leases(ctx, job_id)
    # The sweeper, from the database alone: the attempt is lost, the remaining stages go out again.
    recovered, failed = sweeper.recover_lost_attempts(ctx.settings, now=utcnow())
    assert (recovered, failed) == ([str(job_id)], [])
    assert enqueued == [(str(job_id), ("optimize", "secondary", "render"))]
    assert _history(ctx, job_id)[-1] == ("optimize", 1, "lost")
    # The second delivery runs the stage and commits its files.
    assert run_stage_delivery(ctx, "optimize", str(job_id)) is Outcome.continue_chain
    motion = ctx.store.job_dir(job_id) / "motion.npz"
    second = motion.read_bytes()
    assert second == b"optimize:motion.npz:a dog running"
    # The first delivery comes back: its commit is fenced off, its files never reach the job.
    release.set()
    first.join(10)
    assert result["outcome"] is Outcome.stop_chain
    assert motion.read_bytes() == second
    with session_scope(ctx.settings.database_url) as s:
        recorded = repo.get_artifact(s, job_id=job_id, name="motion.npz")
        assert recorded.checksum == sha256_file(motion)
    assert _job(ctx, job_id).status == "running" and _job(ctx, job_id).error_code is None
    assert [h for h in _history(ctx, job_id) if h[0] == "optimize"] == [
        ("optimize", 1, "lost"), ("optimize", 2, "succeeded")]
    assert not list((ctx.store.job_dir(job_id) / ".attempts").iterdir())
    # ... and the job still finishes normally.
    for stage in ("secondary", "render"):
        run_stage_delivery(ctx, stage, str(job_id))
    assert _job(ctx, job_id).status == "succeeded"


def test_a_late_first_delivery_that_fails_does_not_fail_the_job(ctx, monkeypatch, enqueued):
    job_id = _queued_job(ctx)
    release = threading.Event()
    first, result = _stalled_delivery(ctx, monkeypatch, job_id, "init", release, b"")
    _expire_leases(ctx, job_id)
    assert sweeper.recover_lost_attempts(ctx.settings, now=utcnow()) == ([str(job_id)], [])
    release.set()  # its stage now fails (an I/O error): fenced, the job is not failed
    first.join(10)
    assert result["outcome"] is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("running", None)


def test_live_leases_are_left_alone_and_a_stage_lost_too_often_fails_the_job(ctx, enqueued):
    job_id = _queued_job(ctx)
    for attempt in range(ctx.settings.max_stage_attempts):
        token = f"dead-{attempt}"
        with session_scope(ctx.settings.database_url) as s:
            assert repo.acquire_lease(s, job_id=job_id, token=token, seconds=30)
            run = repo.start_stage(s, job_id=job_id, stage="init", worker_host="h", task_id=None,
                                   progress=0.0, token=token)
            repo.set_attempt_lease(s, run_id=run.id, token=token, seconds=30)
        assert sweeper.recover_lost_attempts(ctx.settings, now=utcnow()) == ([], [])  # alive
        _expire_leases(ctx, job_id, seconds_ago=ctx.settings.lease_grace_s + 1)
        recovered, failed = sweeper.recover_lost_attempts(ctx.settings, now=utcnow())
        last = attempt == ctx.settings.max_stage_attempts - 1
        assert (recovered, failed) == (([], [str(job_id)]) if last else ([str(job_id)], []))
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("failed", "worker_lost")
    assert len(enqueued) == ctx.settings.max_stage_attempts - 1


def test_an_attempt_lost_past_its_hard_limit_fails_with_stage_timeout(ctx, enqueued):
    job_id = _queued_job(ctx)
    with session_scope(ctx.settings.database_url) as s:
        repo.acquire_lease(s, job_id=job_id, token="t", seconds=30)
        run = repo.start_stage(s, job_id=job_id, stage="init", worker_host="h", task_id=None,
                               progress=0.0, token="t")
        run.started_at = utcnow() - dt.timedelta(seconds=ctx.settings.hard_limit("init") + 5)
    _expire_leases(ctx, job_id)
    assert sweeper.recover_lost_attempts(ctx.settings, now=utcnow()) == ([], [str(job_id)])
    assert _job(ctx, job_id).error_code == "stage_timeout" and enqueued == []


def test_a_database_outage_inside_the_commit_is_waited_out(ctx, monkeypatch):
    job_id = _queued_job(ctx)
    real = repo.record_artifacts
    failures = []

    def flaky(session, **kwargs):
        if len(failures) < 3:
            failures.append(time.monotonic())
            raise sqlalchemy.exc.OperationalError("INSERT", {}, Exception("server closed the connection"))
        return real(session, **kwargs)

    monkeypatch.setattr(repo, "record_artifacts", flaky)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.continue_chain
    assert len(failures) == 3
    assert _history(ctx, job_id) == [("init", 1, "succeeded")]
    assert (ctx.store.job_dir(job_id) / "rig.glb").read_bytes() == b"init:rig.glb:a dog running"


def test_retry_transient_gives_up_at_its_deadline():
    calls = []

    def down():
        calls.append(time.monotonic())
        raise sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("refused"))

    start = time.monotonic()
    with pytest.raises(sqlalchemy.exc.OperationalError):
        retry_transient(down, deadline=start + 1.0, cap=0.3, what="test")
    assert 0.5 < time.monotonic() - start <= 1.05 and len(calls) >= 3
    with pytest.raises(ValueError):  # other errors are not retried
        retry_transient(lambda: int("x"), deadline=start + 10, cap=0.1, what="test")


def test_a_disk_full_stage_fails_with_storage_full(ctx, monkeypatch):
    job_id = _queued_job(ctx)

    def no_space(stage, workdir, progress=None):
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError as exc:
            raise RuntimeError("could not write the preview") from exc

    monkeypatch.setattr(fake_stages, "run_stage", no_space)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("failed", "storage_full")
    assert is_disk_full(OSError(errno.EDQUOT, "quota")) and not is_disk_full(OSError(errno.EIO, "io"))


def test_a_job_past_its_wall_budget_fails_with_job_timeout(ctx, monkeypatch):
    monkeypatch.setenv("FAKE_STAGE_STEPS", "8")
    monkeypatch.setenv("FAKE_STAGE_DELAY", "0.2")
    ctx.settings = ctx.settings.model_copy(update={"max_job_wall_s": 0.5})
    job_id = _queued_job(ctx)
    assert run_stage_delivery(ctx, "init", str(job_id)) is Outcome.stop_chain
    job = _job(ctx, job_id)
    assert (job.status, job.error_code) == ("failed", "job_timeout")
    assert "0 s" in job.error_message or "1 s" in job.error_message


def _gpu_job(ctx, created_ago: float) -> uuid.UUID:
    job_id = _queued_job(ctx)
    with session_scope(ctx.settings.database_url) as s:
        s.execute(update(Job).where(Job.id == job_id).values(
            queue=ctx.settings.queue("gpu"), created_at=utcnow() - dt.timedelta(seconds=created_ago)))
    return job_id


@pytest.mark.services
def test_a_gpu_job_nobody_consumes_fails_after_the_routing_wait(ctx):
    import redis

    from tests.worker.conftest import REDIS_HOST_URL
    from worker import registry

    ctx.settings = ctx.settings.model_copy(update={
        "broker_url": f"{REDIS_HOST_URL}/0", "queue_prefix": f"t{uuid.uuid4().hex[:8]}.",
        "routing_wait_s": 60.0})
    waited_long, fresh = _gpu_job(ctx, created_ago=120), _gpu_job(ctx, created_ago=5)
    client = redis.Redis.from_url(ctx.settings.broker_url)
    gpu = ctx.settings.queue("gpu")
    try:
        registry.heartbeat(client, [gpu], "gpu-1@host", now=time.time() - 30)  # seen 30 s ago
        assert sweeper.fail_unroutable(ctx.settings, now=utcnow()) == []
        assert registry.last_seen(client, gpu) == pytest.approx(time.time() - 30, abs=2)
        registry.heartbeat(client, [gpu], "gpu-1@host", now=time.time() - 90)  # gone since 90 s
        assert sweeper.fail_unroutable(ctx.settings, now=utcnow()) == [str(waited_long)]
    finally:
        client.delete(registry.consumers_key(gpu))
        client.close()
    job = _job(ctx, waited_long)
    assert (job.status, job.error_code) == ("failed", "guidance_unavailable")
    assert _job(ctx, fresh).status == "queued"  # it gets its own wait
