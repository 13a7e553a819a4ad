"""Fixtures for the worker tests: real PostgreSQL and Redis, isolated per test or per module.

* `pg_url`, `sqlite_url`, `db_url`, `migrated_url` — the store's database fixtures
  (`tests/store/database.py`).
* `ServiceEnv` / `WorkerProcess` — a unique Redis DB number and queue prefix, a fresh PostgreSQL
  database, an artifact root, and real `sketch2motion worker` processes using them.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import redis

from tests.store.database import PG_ADMIN_URL, sqlalchemy_url

REPO = Path(__file__).resolve().parents[2]
REDIS_HOST_URL = os.environ.get("S2M_TEST_REDIS_URL", "redis://127.0.0.1:6379")


# --- real services and worker processes -----------------------------------------------------------

class ServiceEnv:
    """Settings shared by the test process and the worker processes it starts."""

    def __init__(self, root: Path, database_url: str, redis_db: int, **overrides: str):
        self.root = root
        self.prefix = f"t{uuid.uuid4().hex[:8]}."
        self.env = {
            "S2M_DATABASE_URL": database_url,
            "S2M_BROKER_URL": f"{REDIS_HOST_URL}/{redis_db}",
            "S2M_ARTIFACT_ROOT": str(root / "artifacts"),
            "S2M_QUEUE_PREFIX": self.prefix,
            "S2M_LEASE_SECONDS": "3",
            "S2M_BROKER_VISIBILITY_TIMEOUT_S": "60",
            "S2M_BROKER_RESTORE_INTERVAL_S": "1",
            "S2M_SWEEP_INTERVAL_S": "0",
            "S2M_PROGRESS_INTERVAL_S": "0.1",
            **overrides,
        }
        self.workers: list[WorkerProcess] = []

    def settings(self):
        from store.settings import Settings

        saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)
        try:
            return Settings()
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value

    def start_worker(self, queues: str = "cpu,gpu", concurrency: int = 1) -> "WorkerProcess":
        worker = WorkerProcess(self, queues, concurrency, len(self.workers))
        self.workers.append(worker)
        worker.wait_ready()
        return worker

    def stop_all(self) -> None:
        for worker in self.workers:
            worker.stop()


class WorkerProcess:
    def __init__(self, services: ServiceEnv, queues: str, concurrency: int, index: int):
        self.log_path = services.root / f"worker-{index}.log"
        env = {**os.environ, **services.env, "PYTHONPATH": str(REPO)}
        self.name = f"{services.prefix}w{index}@test"
        command = [str(Path(sys.executable).parent / "sketch2motion"), "worker", "--queues", queues,
                   "--concurrency", str(concurrency), "--hostname", self.name, "--loglevel", "INFO"]
        self.log = open(self.log_path, "wb")
        # Its own process group, so a SIGKILL takes the pool children too (a machine dying).
        self.process = subprocess.Popen(command, cwd=REPO, env=env, stdout=self.log,
                                        stderr=subprocess.STDOUT, start_new_session=True)

    def wait_ready(self, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if b" ready." in self.log_path.read_bytes():
                return
            if self.process.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"worker did not start:\n{self.tail()}")

    def tail(self, chars: int = 4000) -> str:
        return self.log_path.read_bytes()[-chars:].decode(errors="replace")

    def kill(self) -> None:
        """SIGKILL the whole worker (main process and pool children) at once."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(timeout=10)

    def stop(self) -> None:
        """Cold shutdown (SIGQUIT): tests have nothing left running worth waiting for."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGQUIT)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.kill()
        self.log.close()


def _pick_redis_db() -> int:
    client = redis.Redis.from_url(f"{REDIS_HOST_URL}/0", socket_timeout=5)
    try:
        client.ping()
    except redis.exceptions.ConnectionError as exc:
        pytest.fail(f"Redis at {REDIS_HOST_URL} is not reachable (run scripts/services.sh): {exc}")
    finally:
        client.close()
    # DB 0 is the service default; spread test modules over the rest. Queue names carry a unique
    # prefix as well, so two modules on one DB still never see each other's tasks.
    return random.Random(uuid.uuid4().int).randint(1, 15)


@pytest.fixture(scope="module")
def pg_database(pg_admin):
    from store.db import dispose_engines

    name = f"s2m_w_{uuid.uuid4().hex[:12]}"
    pg_admin.execute(f'CREATE DATABASE "{name}"')
    yield sqlalchemy_url(PG_ADMIN_URL, database=name)
    dispose_engines()
    pg_admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def make_services(tmp_path_factory, database_url: str, **overrides: str):
    """Build a ServiceEnv, migrate its database and point this process's Celery app at it."""
    from store.db import upgrade_database
    from worker.celery_app import reconfigure

    services = ServiceEnv(tmp_path_factory.mktemp("services"), database_url, _pick_redis_db(), **overrides)
    settings = services.settings()
    upgrade_database(settings.database_url)
    reconfigure(settings)
    return services, settings


@pytest.fixture
def ctx(sqlite_url, tmp_path, monkeypatch):
    """An in-process stage context on SQLite with the fake stages (tests/worker/fake_stages.py)."""
    from store.artifacts import LocalArtifactStore
    from store.db import upgrade_database
    from store.settings import Settings
    from tests.worker import fake_stages
    from worker.execution import StageContext

    monkeypatch.setenv("FAKE_STAGE_STEPS", "4")
    monkeypatch.setenv("FAKE_STAGE_DELAY", "0")
    upgrade_database(sqlite_url)
    settings = Settings(database_url=sqlite_url, artifact_root=tmp_path / "artifacts",
                        lease_seconds=30, progress_interval_s=0.0)
    return StageContext(settings=settings, store=LocalArtifactStore(settings.artifact_root),
                        worker_host="test", task_id="t1", stages=fake_stages)
