"""Settings, Celery configuration and routing, the CLI commands, retention, the sweeper's
timeout rule, and the Docker files."""

from __future__ import annotations

import datetime as dt
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from store import repository as repo
from store.artifacts import LocalArtifactStore
from store.db import session_scope, upgrade_database
from store.models import utcnow
from store.settings import Settings, get_settings
from worker.celery_app import celery_config

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def env_settings(monkeypatch, sqlite_url, tmp_path):
    monkeypatch.setenv("S2M_DATABASE_URL", sqlite_url)
    monkeypatch.setenv("S2M_ARTIFACT_ROOT", str(tmp_path / "artifacts"))
    get_settings.cache_clear()
    yield get_settings()
    get_settings.cache_clear()


def test_settings_come_from_s2m_variables_once(env_settings, monkeypatch, sqlite_url):
    assert env_settings.database_url == sqlite_url
    monkeypatch.setenv("S2M_DATABASE_URL", "sqlite:///elsewhere.db")
    monkeypatch.setenv("S2M_STAGE_TIME_LIMITS", '{"init": 10}')
    assert get_settings() is env_settings  # cached: read once
    get_settings.cache_clear()
    fresh = get_settings()
    assert fresh.database_url == "sqlite:///elsewhere.db"
    assert (fresh.hard_limit("init"), fresh.soft_limit("init")) == (10.0, 9.0)


def test_celery_config_is_safe_for_idempotent_long_tasks():
    settings = Settings(queue_prefix="p.", broker_visibility_timeout_s=4000)
    conf = celery_config(settings)
    assert conf["task_acks_late"] and conf["task_reject_on_worker_lost"]
    assert conf["worker_prefetch_multiplier"] == 1
    assert conf["result_backend"] is None and conf["task_ignore_result"]
    assert conf["task_default_queue"] == "p.cpu"
    assert conf["broker_transport_options"]["visibility_timeout"] == 4000
    limits = conf["task_annotations"]["sketch2motion.stage.optimize"]
    assert (limits["time_limit"], limits["soft_time_limit"]) == (3600.0, 3240.0)


def test_optimize_goes_to_gpu_only_for_mosds():
    from worker.tasks import stage_signatures

    settings = Settings(queue_prefix="p.")
    job_id = uuid.uuid4()
    mosds = stage_signatures(job_id, {"guidance": {"backend": "mosds"}}, settings)
    plain = stage_signatures(job_id, {"guidance": {"backend": "none"}}, settings)
    assert [s.options["queue"] for s in mosds] == ["p.cpu", "p.gpu", "p.cpu", "p.cpu"]
    assert [s.options["queue"] for s in plain] == ["p.cpu"] * 4
    assert [s.task for s in plain] == [f"sketch2motion.stage.{n}" for n in
                                       ("init", "optimize", "secondary", "render")]
    assert all(s.immutable and s.args == (str(job_id),) for s in plain)
    assert len({s.id for s in plain}) == 4  # frozen: ids known before sending, for revoke
    assert plain[1].options["time_limit"] == settings.hard_limit("optimize")


def test_keys_commands_create_list_and_revoke(env_settings):
    from worker.cli import keys_group

    runner = CliRunner()
    created = runner.invoke(keys_group, ["create", "--name", "frontend"])
    assert created.exit_code == 0, created.output
    lines = dict(line.split(":", 1) for line in created.stdout.splitlines() if ":" in line)
    key_id, token = lines["id"].strip(), lines["token"].strip()
    with session_scope(env_settings.database_url) as s:
        assert str(repo.authenticate_api_key(s, token=token).id) == key_id
    listed = runner.invoke(keys_group, ["list"])
    assert listed.exit_code == 0 and key_id in listed.output and "frontend" in listed.output
    assert token not in listed.output  # only the prefix is ever shown again
    assert token[:12] in listed.output
    revoked = runner.invoke(keys_group, ["revoke", key_id])
    assert revoked.exit_code == 0 and f"revoked {key_id}" in revoked.output
    with session_scope(env_settings.database_url) as s:
        assert repo.authenticate_api_key(s, token=token) is None
    positional = runner.invoke(keys_group, ["create", "batch-jobs"])
    assert positional.exit_code == 0 and "batch-jobs" in runner.invoke(keys_group, ["list"]).output
    missing = runner.invoke(keys_group, ["revoke", "s2m_nothing"])
    assert missing.exit_code != 0 and "no single key" in missing.output


def _job(session, created_at, status):
    job, _ = repo.create_job(session, owner_id=None, prompt="p", options={}, input_kind="sketch",
                             input_name="input/upload.img", input_checksum="0" * 64)
    job.created_at, job.status = created_at, status
    return job


def test_gc_deletes_old_finished_jobs_with_their_files(env_settings):
    from worker.cli import gc_command

    upgrade_database(env_settings.database_url)
    store = LocalArtifactStore(env_settings.artifact_root)
    now = utcnow()
    with session_scope(env_settings.database_url) as s:
        old_done = _job(s, now - dt.timedelta(days=40), "succeeded")
        old_running = _job(s, now - dt.timedelta(days=40), "running")
        recent_done = _job(s, now - dt.timedelta(days=1), "failed")
        ids = [old_done.id, old_running.id, recent_done.id]
    for job_id in ids:
        store.put(job_id, "animation.glb", b"glb")
    orphan = uuid.uuid4()
    store.put(orphan, "rig.glb", b"x")
    old = (now - dt.timedelta(days=40)).timestamp()
    for path in [store.job_dir(orphan), store.path(orphan, "rig.glb")]:
        os.utime(path, (old, old))
    result = CliRunner().invoke(gc_command, ["--older-than-days", "30"])
    assert result.exit_code == 0, result.output
    assert "deleted 1 jobs and 1 orphan directories" in result.output
    with session_scope(env_settings.database_url) as s:
        assert [repo.get_job(s, job_id=j) is not None for j in ids] == [False, True, True]
    assert sorted(store.job_ids()) == sorted(str(j) for j in ids[1:])


def test_sweeper_fails_only_overdue_stages_nobody_renews(sqlite_url):
    from worker.sweeper import fail_overdue

    upgrade_database(sqlite_url)
    settings = Settings(database_url=sqlite_url, stage_time_limits={"init": 60.0},
                        broker_visibility_timeout_s=30.0, broker_restore_interval_s=1.0)
    now = utcnow()
    started = {}
    with session_scope(sqlite_url) as s:
        for name, age, lease_left in [("dead", 120, -5), ("alive", 120, 20), ("young", 10, -5)]:
            job = _job(s, now - dt.timedelta(seconds=age), "queued")
            repo.acquire_lease(s, job_id=job.id, token=name, seconds=1)
            run = repo.start_stage(s, job_id=job.id, stage="init", worker_host=name, task_id=None,
                                   progress=0.0, token=name)
            run.started_at = now - dt.timedelta(seconds=age)
            job.lease_expires_at = now + dt.timedelta(seconds=lease_left)
            started[name] = job.id
    assert fail_overdue(settings, now=now) == [str(started["dead"])]
    with session_scope(sqlite_url) as s:
        dead = repo.get_job(s, job_id=started["dead"])
        assert (dead.status, dead.error_code) == ("failed", "stage_timeout")
        assert repo.stage_history(s, job_id=dead.id)[-1].outcome == "lost"
        assert repo.get_job(s, job_id=started["alive"]).status == "running"
        assert repo.get_job(s, job_id=started["young"]).status == "running"


def _compose_binary() -> list[str] | None:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"],
                                                 capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return None


def test_docker_compose_config_is_valid():
    compose = _compose_binary()
    if compose is None:
        pytest.skip("neither docker-compose nor the docker compose plugin is installed")
    result = subprocess.run(compose + ["--profile", "gpu", "config"], cwd=REPO, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    config = yaml.safe_load(result.stdout)
    services = config["services"]
    assert set(services) == {"api", "worker", "worker-gpu", "redis", "postgres"}
    assert "--appendonly" in services["redis"]["command"]
    assert services["worker"]["command"][-4:] == ["--queues", "cpu", "--concurrency", "2"]
    assert "gpu" in services["worker-gpu"]["command"]
    shared = {"api", "worker", "worker-gpu"}
    for name in shared:  # one artifact volume for the api and every worker
        assert any(str(v.get("source", v) if isinstance(v, dict) else v).startswith("artifacts")
                   for v in services[name]["volumes"])
    assert {"artifacts", "postgres-data", "redis-data"} <= set(config["volumes"])
    assert services["worker"]["environment"]["S2M_BROKER_URL"] == "redis://redis:6379/0"
    assert services["worker-gpu"]["profiles"] == ["gpu"]  # started only with --profile gpu
    assert "profiles" not in services["worker"]


def test_dockerfile_runs_as_non_root_with_cpu_torch_and_a_healthcheck():
    text = (REPO / "Dockerfile").read_text()
    assert "FROM ${PYTHON_IMAGE}" in text and "python:3.11-slim" in text
    assert "ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu" in text
    assert "\nUSER app\n" in text and "HEALTHCHECK" in text
    ignored = (REPO / ".dockerignore").read_text().split()
    assert {".git", ".venv", "tests"} <= set(ignored)


def test_a_task_whose_outage_outlasts_the_stage_limit_fails_its_job(env_settings, monkeypatch):
    import sqlalchemy.exc
    from celery.exceptions import Retry

    from worker import tasks

    upgrade_database(env_settings.database_url)
    with session_scope(env_settings.database_url) as s:
        job_id = _job(s, utcnow(), "running").id

    def unreachable(ctx, stage, job_id):
        raise sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("connection refused"))

    monkeypatch.setattr(tasks, "run_stage_delivery", unreachable)
    task = tasks.optimize_stage
    limit = env_settings.hard_limit("optimize")
    # Still within the budget, however many retries it took: the task is retried (called
    # directly, Celery raises Retry instead of sending the message).
    task.push_request(retries=40, hostname="w@h", id=str(uuid.uuid4()), called_directly=True)
    try:
        with pytest.raises(Retry):
            task.run(str(job_id), transient_since=time.time() - limit / 2)
    finally:
        task.pop_request()
    with session_scope(env_settings.database_url) as s:
        assert repo.get_job(s, job_id=job_id).status == "running"
    # Past it, however many retries that took: the job fails with a code.
    task.push_request(retries=1, hostname="w@h", id=str(uuid.uuid4()))
    try:
        assert task.run(str(job_id), transient_since=time.time() - limit - 1) == "stop"
    finally:
        task.pop_request()
    with session_scope(env_settings.database_url) as s:
        job = repo.get_job(s, job_id=job_id)
    assert (job.status, job.error_code) == ("failed", "service_unavailable")


def test_backoff_doubles_from_a_quarter_second_up_to_the_cap(monkeypatch):
    import random

    from worker.execution import backoff_delay

    monkeypatch.setattr(random, "uniform", lambda low, high: 1.0)  # no jitter
    assert [backoff_delay(n, 15.0) for n in range(1, 9)] == [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0, 15.0]
    monkeypatch.setattr(random, "uniform", lambda low, high: high)
    assert backoff_delay(3, 15.0) == 1.25
