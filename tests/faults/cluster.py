"""A small real deployment whose parts can be broken on purpose: PostgreSQL (a scratch database on
the shared server, reached through a TCP proxy that can refuse connections and drop the open
ones), a redis-server of its own (restartable, without persistence, so a restart loses every
message), one `sketch2motion serve` and `sketch2motion worker` processes (each in its own
process group, so a SIGKILL takes the main process and its pool children at once: a lost host).

Used by the fault tests (tests/faults/test_faults.py) and the soak run (bench/soak.py). Timings
are shortened through the ``S2M_`` settings (leases of 4 s, a sweep every second), but the
broker's visibility timeout keeps its production value of two hours, so nothing here recovers
by waiting for the broker.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import signal
import socket
import subprocess
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import psycopg

from tests.api.conftest import RedisServer, free_port, wait_for_port

REPO = Path(__file__).resolve().parents[2]
PG_ADMIN_URL = os.environ.get("S2M_TEST_PG_ADMIN", "postgresql://postgres@127.0.0.1:5432/test")
CLI = [str(REPO / ".venv" / "bin" / "python"), "-c", "from pipeline.cli import main; main()"]
FAKE_WORKER_CLI = [str(REPO / ".venv" / "bin" / "python"), "-m", "tests.worker.fake_worker"]
TERMINAL = ("succeeded", "failed", "canceled")
DEPLOYMENT_APP = "s2m-deployment"

# Recovery timings of the deployment (production defaults in store/settings.py).
FAST_SETTINGS = {
    "S2M_LEASE_SECONDS": "4", "S2M_LEASE_GRACE_S": "2", "S2M_SWEEP_INTERVAL_S": "1",
    "S2M_QUEUED_TIMEOUT_S": "5", "S2M_PROGRESS_INTERVAL_S": "0.2", "S2M_TRANSIENT_BACKOFF_MAX_S": "2",
    "S2M_REGISTRY_INTERVAL_S": "1", "S2M_REGISTRY_STALE_S": "4", "S2M_ROUTING_WAIT_S": "6",
    "S2M_BROKER_RESTORE_INTERVAL_S": "1", "S2M_MAX_ACTIVE_JOBS": "1000",
    "S2M_RATE_LIMIT_READS_PER_MINUTE": "0", "S2M_RATE_LIMIT_WRITES_PER_MINUTE": "0",
    "S2M_RATE_LIMIT_FAILED_AUTH_PER_MINUTE": "0", "S2M_MIN_FREE_BYTES": str(4 << 20),
    "S2M_EVENTS_POLL_S": "0.1", "S2M_WATCHDOG_INTERVAL_S": "1", "S2M_WATCHDOG_STALL_S": "10",
    "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1",
    "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE",
}


class TcpProxy:
    """Forwards a local port to PostgreSQL; `block` makes the database unreachable (new
    connections refused, open ones cut) until `unblock`."""

    def __init__(self, target_port: int, target_host: str = "127.0.0.1"):
        self.target = (target_host, target_port)
        self.port = free_port()
        self._listener: socket.socket | None = None
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()

    def start(self) -> "TcpProxy":
        listener = socket.socket()
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen(256)
        with self._lock:
            self._listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()
        return self

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return  # closed by block() or stop()
            try:
                upstream = socket.create_connection(self.target, timeout=5)
            except OSError:
                client.close()
                continue
            upstream.settimeout(None)
            with self._lock:
                if self._listener is not listener:  # blocked while this one was connecting
                    client.close()
                    upstream.close()
                    continue
                self._open.update((client, upstream))
            for source, sink in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(source, sink), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(65536):
                sink.sendall(data)
        except OSError:
            pass
        finally:
            for sock in (source, sink):
                self._close(sock)

    def _close(self, sock: socket.socket) -> None:
        with self._lock:
            self._open.discard(sock)
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
        sock.close()

    def drop_connections(self) -> int:
        """Cut every open connection (the server side sees them vanish); returns how many."""
        with self._lock:
            sockets = list(self._open)
        for sock in sockets:
            self._close(sock)
        return len(sockets) // 2

    def block(self) -> None:
        with self._lock:
            listener, self._listener = self._listener, None
        if listener is not None:
            listener.close()
        self.drop_connections()

    def unblock(self) -> None:
        if self._listener is None:
            self.start()

    def stop(self) -> None:
        self.block()


@dataclass
class Process:
    """A service process in its own process group, logging to a file."""

    name: str
    command: list[str]
    env: dict
    log_path: Path
    ready_text: bytes | None = None
    port: int | None = None
    proc: subprocess.Popen | None = None

    def start(self, timeout: float = 120.0) -> "Process":
        log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(self.command, cwd=REPO, env=self.env, stdout=log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        deadline = time.monotonic() + timeout
        if self.port is not None:
            wait_for_port(self.port, timeout=timeout, proc=self.proc)
        while self.ready_text is not None and self.ready_text not in self._log_since_start():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{self.name} did not start:\n{self.tail()}")
            time.sleep(0.1)
        return self

    def _log_since_start(self) -> bytes:
        text = self.log_path.read_bytes()
        marker = text.rfind(b"\n--- start ")
        return text[marker:] if marker >= 0 else text

    def tail(self, chars: int = 4000) -> str:
        return self.log_path.read_bytes()[-chars:].decode(errors="replace") if self.log_path.exists() else ""

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL the main process and its children at once (the host is gone)."""
        if self.alive:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> None:
        if self.alive:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()

    def restart(self) -> None:
        with open(self.log_path, "ab") as log:
            log.write(f"\n--- start {time.time():.3f}\n".encode())
        self.start()


@dataclass
class Cluster:
    root: Path
    fake_stages: bool = True  # workers run tests.worker.fake_stages (False: the real pipeline)
    artifact_root: Path | None = None
    extra_env: dict = field(default_factory=dict)

    def __post_init__(self):
        self.root.mkdir(parents=True, exist_ok=True)
        self.artifact_root = self.artifact_root or self.root / "artifacts"
        self.database = f"s2m_faults_{secrets.token_hex(4)}"
        base = PG_ADMIN_URL.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://", 1)
        with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{self.database}"')
        self.direct_url = f"{base}/{self.database}"  # the tests' own view, never broken
        pg_port = int(base.rsplit(":", 1)[1]) if base.rsplit(":", 1)[1].isdigit() else 5432
        self.proxy = TcpProxy(pg_port).start()
        self.redis = RedisServer(free_port(), self.root / "redis")
        (self.root / "redis").mkdir(exist_ok=True)
        self.redis.start()
        self.api_port = free_port()
        self.env = {
            **os.environ, **FAST_SETTINGS,
            # through the proxy, named so `drop_database_connections` finds them
            "S2M_DATABASE_URL": (f"postgresql+psycopg://postgres@127.0.0.1:{self.proxy.port}/"
                                 f"{self.database}?application_name={DEPLOYMENT_APP}"),
            "S2M_BROKER_URL": self.redis.url, "S2M_ARTIFACT_ROOT": str(self.artifact_root),
            "S2M_QUEUE_PREFIX": f"faults{secrets.token_hex(3)}.",
            "PYTHONPATH": str(REPO), "FAKE_WEDGE_FILE": str(self.root / "wedge"), **self.extra_env,
        }
        self.api = Process("api", [*CLI, "serve", "--host", "127.0.0.1", "--port", str(self.api_port),
                                   "--log-level", "warning"], self.env, self.root / "api.log",
                           port=self.api_port)
        self.workers: list[Process] = []
        self.token = ""

    # --- lifecycle ---------------------------------------------------------------------------

    def start(self, workers: int = 1, concurrency: int = 4, queues: str = "cpu") -> "Cluster":
        self.api.start()
        self.token = self._create_key()
        for index in range(workers):
            self.add_worker(concurrency=concurrency, queues=queues, index=index)
        return self

    def add_worker(self, concurrency: int = 4, queues: str = "cpu", index: int | None = None) -> Process:
        index = len(self.workers) if index is None else index
        node = f"w{index}-{secrets.token_hex(2)}@faults"
        cli = FAKE_WORKER_CLI if self.fake_stages else CLI
        worker = Process(f"worker-{index}", [*cli, "worker", "--queues", queues, "--concurrency",
                                              str(concurrency), "--hostname", node, "--loglevel", "INFO"],
                         self.env, self.root / f"worker-{index}.log", ready_text=b" ready.")
        self.workers.append(worker.start())
        return worker

    def close(self) -> None:
        for worker in self.workers:
            worker.stop(signal.SIGQUIT)
        self.api.stop()
        self.redis.stop()
        self.proxy.stop()
        from store.db import dispose_engines

        dispose_engines()
        with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{self.database}" WITH (FORCE)')

    def _create_key(self) -> str:
        from store import repository
        from store.db import session_scope

        with session_scope(self.direct_url) as session:
            _, token = repository.create_api_key(session, name="faults")
        return token

    # --- the API, as a client sees it ----------------------------------------------------------

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=f"http://127.0.0.1:{self.api_port}", timeout=30,
                            headers={"Authorization": f"Bearer {self.token}"})

    def submit(self, upload: bytes, prompt: str = "a dog running happily", options: dict | None = None,
               field_name: str = "sketch") -> httpx.Response:
        import json

        data = {"prompt": prompt}
        if options is not None:
            data["options"] = json.dumps(options)
        with self.client() as client:
            return client.post("/v1/jobs", files={field_name: ("upload", upload, "application/octet-stream")},
                               data=data)

    def job(self, job_id: str) -> dict:
        """The job's row as the tests see it (read directly: the API may be cut off from the
        database during a fault)."""
        from store import repository
        from store.db import session_scope

        with session_scope(self.direct_url) as session:
            job = repository.get_job_details(session, job_id=job_id)
            return {"status": job.status, "stage": job.stage, "error_code": job.error_code,
                    "finished_at": job.finished_at, "created_at": job.created_at,
                    "artifacts": {a.name: (a.size, a.checksum) for a in job.artifacts},
                    "attempts": [(r.stage, r.attempt, r.outcome) for r in job.stage_runs]}

    def wait(self, job_ids: list[str], timeout: float, until=lambda job: job["status"] in TERMINAL) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            jobs = {job_id: self.job(job_id) for job_id in job_ids}
            if all(until(job) for job in jobs.values()) or time.monotonic() > deadline:
                return jobs
            time.sleep(0.2)

    def whole_artifacts(self, job_id: str) -> list[str]:
        """Problems with the job's artifacts as served: each downloaded file's sha256 and size
        must match the artifact list (empty: all whole)."""
        problems = []
        with self.client() as client:
            listed = client.get(f"/v1/jobs/{job_id}").json()
            if not listed.get("artifacts"):
                return ["no artifacts listed"]
            for artifact in listed["artifacts"]:
                body = client.get(artifact["url"]).content
                if hashlib.sha256(body).hexdigest() != artifact["checksum"] or len(body) != artifact["size"]:
                    problems.append(artifact["name"])
        return problems

    # --- faults ------------------------------------------------------------------------------

    def kill_worker(self, worker: Process | None = None) -> Process:
        worker = worker or self.workers[0]
        worker.kill()
        return worker

    def database_outage(self, seconds: float) -> None:
        self.proxy.block()
        time.sleep(seconds)
        self.proxy.unblock()

    def drop_database_connections(self) -> int:
        """``pg_terminate_backend`` every connection of the deployment (not the tests' own)."""
        with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
            rows = conn.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                                "WHERE datname = %s AND application_name = %s",
                                (self.database, DEPLOYMENT_APP)).fetchall()
        return len(rows)

    def restart_redis(self, down_seconds: float = 1.0) -> None:
        self.redis.stop()
        time.sleep(down_seconds)
        self.redis.start()


def job_ids_in(cluster: Cluster) -> list[tuple[str, str]]:
    """(id, status) of every job in the deployment's database."""
    from sqlalchemy import select

    from store.db import session_scope
    from store.models import Job

    with session_scope(cluster.direct_url) as session:
        return [(str(i), s) for i, s in session.execute(select(Job.id, Job.status))]


def new_id() -> str:
    return str(uuid.uuid4())
