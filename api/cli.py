"""``sketch2motion serve``: the HTTP API under uvicorn, optionally with a worker beside it.

``--with-worker`` is the one-machine mode: it starts ``sketch2motion worker`` as a child process
and, when the broker URL points at this machine and nothing answers there, a private
``redis-server`` too; both are stopped when the server exits.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from urllib.parse import urlparse

import click


def _reachable(host: str, port: int, timeout: float = 0.5) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def start_local_redis(broker_url: str) -> subprocess.Popen | None:
    """Start ``redis-server`` for a local broker URL that nothing answers; None if not needed."""
    url = urlparse(broker_url)
    host, port = url.hostname or "127.0.0.1", url.port or 6379
    if url.scheme not in ("redis", "rediss") or host not in ("127.0.0.1", "localhost", "::1"):
        return None
    if _reachable(host, port):
        return None
    binary = shutil.which("redis-server")
    if binary is None:
        raise click.ClickException(f"no Redis at {host}:{port} and no `redis-server` to start one")
    workdir = tempfile.mkdtemp(prefix="s2m-redis-")
    proc = subprocess.Popen([binary, "--port", str(port), "--bind", host, "--save", "",
                             "--appendonly", "no", "--dir", workdir],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while not _reachable(host, port):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise click.ClickException(f"redis-server did not start on {host}:{port}")
        time.sleep(0.05)
    click.echo(f"started redis-server on {host}:{port} (pid {proc.pid})", err=True)
    return proc


def stop_process(proc: subprocess.Popen | None) -> None:
    """SIGTERM, then SIGKILL after 20 s; nothing for a process that is None or has exited."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _exit_on_signal(signum, frame) -> None:
    raise SystemExit(128 + signum)


@click.command("serve")
@click.option("--host", default="127.0.0.1", show_default=True, help="interface to listen on")
@click.option("--port", default=8000, show_default=True, type=click.IntRange(1, 65535))
@click.option("--workers", default=1, show_default=True, type=click.IntRange(1, 64),
              help="uvicorn worker processes")
@click.option("--with-worker", is_flag=True,
              help="also run a pipeline worker (and a local Redis if none is running)")
@click.option("--log-level", default="info", show_default=True,
              type=click.Choice(["critical", "error", "warning", "info", "debug"]))
def serve_command(host: str, port: int, workers: int, with_worker: bool, log_level: str) -> None:
    """Run the HTTP API (docs at http://HOST:PORT/docs)."""
    import uvicorn

    from api.config import get_api_settings
    from store.db import upgrade_database

    settings = get_api_settings()
    redis_proc = worker_proc = None
    try:
        if with_worker:
            redis_proc = start_local_redis(settings.broker_url)
        # Migrate once here, not in each of several uvicorn processes.
        upgrade_database(settings.database_url)
        os.environ["S2M_MIGRATE_ON_START"] = "false"
        get_api_settings.cache_clear()
        if with_worker:
            worker_proc = subprocess.Popen(
                [sys.executable, "-c", "from pipeline.cli import main; main()", "worker"])
        # uvicorn restores the previous SIGTERM handler and raises the signal again once it has
        # shut down; with the default handler the process would die before `finally` stops the
        # children, so make that second SIGTERM an ordinary exit.
        signal.signal(signal.SIGTERM, _exit_on_signal)
        uvicorn.run("api.main:create_app", factory=True, host=host, port=port, workers=workers,
                    log_level=log_level, proxy_headers=True,
                    # header and body read timeouts (S2M_HEADER_TIMEOUT_S, S2M_BODY_TIMEOUT_S)
                    http="api.timeouts:SlowClientProtocol")
    finally:
        stop_process(worker_proc)
        stop_process(redis_proc)
