"""`sketch2motion serve --with-worker` on embedded defaults: an SQLite file, and a Redis server the
command starts itself because none answers on the broker port; one job runs through it all."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess

import httpx
import pytest

from tests.api.conftest import REPO, SMALL_OPTIONS, drawing_png, free_port, wait_for_port
from tests.api.test_live import CLI, finished, submit, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.services]


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.3):
            return True
    except OSError:
        return False


def test_serve_with_worker_runs_a_job_on_sqlite_and_its_own_redis(tmp_path):
    redis_port, api_port = free_port(), free_port()
    assert not _listening(redis_port)
    env = {**os.environ, "S2M_DATABASE_URL": f"sqlite:///{tmp_path / 'jobs.db'}",
           "S2M_BROKER_URL": f"redis://127.0.0.1:{redis_port}/0",
           "S2M_ARTIFACT_ROOT": str(tmp_path / "artifacts"), "S2M_SWEEP_INTERVAL_S": "0",
           "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1"}
    created = subprocess.run([*CLI, "keys", "create", "--name", "embedded"], cwd=REPO, env=env,
                             capture_output=True, text=True, timeout=120, check=True)
    token = re.search(r"token:\s*(\S+)", created.stdout).group(1)
    log = open(tmp_path / "serve.log", "wb")
    server = subprocess.Popen([*CLI, "serve", "--with-worker", "--port", str(api_port),
                               "--log-level", "warning"], cwd=REPO, env=env, stdout=log,
                              stderr=subprocess.STDOUT)
    try:
        wait_for_port(api_port, timeout=90, proc=server)
        assert _listening(redis_port)  # started by the command
        with httpx.Client(base_url=f"http://127.0.0.1:{api_port}", timeout=30,
                          headers={"Authorization": f"Bearer {token}"}) as client:
            assert client.get("/readyz").json()["status"] == "ready"
            job = submit(client, drawing_png(), options=SMALL_OPTIONS)
            final = wait_until(client, job["id"], finished)
        assert final["status"] == "succeeded", (final, (tmp_path / "serve.log").read_text()[-3000:])
        assert (tmp_path / "artifacts" / job["id"] / "animation.glb").stat().st_size > 1000
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=60)
    assert not _listening(redis_port)  # and stopped again with it
