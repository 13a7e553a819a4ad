"""Fixtures of the browser tests: the toolchain (Chromium, node packages, vendored three.js) and a
live service (the real API under `sketch2motion serve` plus a real Celery worker process).

The service gets its own SQLite file, artifact directory and broker queue prefix, so it shares
only the Redis server with anything else running on the machine.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import pytest

from api.cli import stop_process
from tools.processes import free_port

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path(os.environ.get("S2M_CHROMIUM", "/usr/bin/chromium"))
ARTIFACTS = ROOT / "test-artifacts" / "web"
READY_TIMEOUT_S = 90.0


def _run(cmd: list[str], what: str, timeout: float) -> None:
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        pytest.fail(f"{what} failed ({' '.join(cmd)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")


@pytest.fixture(scope="session")
def web_toolchain() -> Path:
    """Chromium from apt, node packages from npm, three.js copied into api/static/vendor."""
    if not CHROMIUM.exists():
        _run(["bash", "scripts/install_browser.sh"], "installing Chromium", timeout=900)
    if shutil.which("node") is None:
        pytest.fail("node is not installed (apt-get install nodejs npm)")
    if not (ROOT / "node_modules" / "playwright-core").is_dir() or not (ROOT / "node_modules" / "three").is_dir():
        _run(["npm", "ci", "--no-audit", "--no-fund"], "npm ci", timeout=600)
    _run(["bash", "scripts/vendor_web.sh"], "vendoring three.js", timeout=120)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return CHROMIUM


def _tail(path: Path, chars: int = 4000) -> str:
    try:
        return path.read_text(errors="replace")[-chars:]
    except OSError:
        return ""


@dataclasses.dataclass
class LiveService:
    base_url: str
    api_key: str
    env: dict[str, str]
    logs: dict[str, Path]
    procs: dict[str, subprocess.Popen]

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base_url, timeout=30,
                            headers={"Authorization": f"Bearer {self.api_key}"})

    def diagnostics(self) -> str:
        """Exit codes and log tails of the service processes, for failure messages."""
        parts = []
        for name, proc in self.procs.items():
            parts.append(f"--- {name} (pid {proc.pid}, exit {proc.poll()}) ---\n{_tail(self.logs[name])}")
        return "\n".join(parts)


def _start(name: str, cmd: list[str], env: dict, logdir: Path) -> tuple[subprocess.Popen, Path]:
    log = logdir / f"{name}.log"
    handle = log.open("wb")
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=handle, stderr=subprocess.STDOUT,
                            start_new_session=True)
    handle.close()
    return proc, log



def _wait_ready(service: LiveService) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    last = ""
    while time.monotonic() < deadline:
        for name, proc in service.procs.items():
            if proc.poll() is not None:
                pytest.fail(f"{name} exited early\n{service.diagnostics()}")
        try:
            response = httpx.get(service.base_url + "/readyz", timeout=2)
            if response.status_code == 200:
                return
            last = response.text
        except httpx.HTTPError as exc:
            last = str(exc)
        time.sleep(0.3)
    pytest.fail(f"the API was not ready in {READY_TIMEOUT_S:.0f} s ({last})\n{service.diagnostics()}")


def _worker_ready(service: LiveService) -> None:
    """Wait until Celery reports the worker consuming (its log says 'ready')."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        if service.procs["worker"].poll() is not None:
            pytest.fail(f"the worker exited early\n{service.diagnostics()}")
        if "ready." in _tail(service.logs["worker"], 20000):
            return
        time.sleep(0.3)
    pytest.fail(f"the worker did not start in {READY_TIMEOUT_S:.0f} s\n{service.diagnostics()}")


@pytest.fixture(scope="module")
def live_service(tmp_path_factory) -> LiveService:
    """The real API and a real worker on a private database, artifact root and queue prefix."""
    pytest.importorskip("api.main", reason="the HTTP API package (api.main) is not there yet")
    from store import repository
    from store.db import session_scope, upgrade_database

    work = tmp_path_factory.mktemp("web-service")
    prefix = f"webtest-{uuid.uuid4().hex[:8]}-"
    env = {
        **os.environ,
        "S2M_DATABASE_URL": f"sqlite:///{work / 'jobs.db'}",
        "S2M_ARTIFACT_ROOT": str(work / "artifacts"),
        "S2M_QUEUE_PREFIX": prefix,
        "S2M_BROKER_URL": os.environ.get("S2M_BROKER_URL", "redis://127.0.0.1:6379/0"),
        "S2M_SWEEP_INTERVAL_S": "0",
        "PYTHONUNBUFFERED": "1",
        # Two cores are shared by the whole machine: one torch thread keeps the worker polite.
        "OMP_NUM_THREADS": "1",
    }
    upgrade_database(env["S2M_DATABASE_URL"])
    with session_scope(env["S2M_DATABASE_URL"]) as session:
        _, token = repository.create_api_key(session, name="web test")

    port = free_port()
    python = sys.executable
    procs, logs = {}, {}
    try:
        procs["worker"], logs["worker"] = _start("worker", [
            python, "-m", "celery", "-A", "worker.celery_app:app", "worker", "--loglevel", "INFO",
            "--queues", f"{prefix}cpu,{prefix}gpu", "--concurrency", "1", "--pool", "prefork",
            "--without-gossip", "--without-mingle", "--without-heartbeat",
            "--hostname", f"{prefix}worker@%h"], env, work)
        procs["api"], logs["api"] = _start("api", [
            python, "-c", "from pipeline.cli import main; main()", "serve",
            "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"], env, work)
        service = LiveService(f"http://127.0.0.1:{port}", token, env, logs, procs)
        _wait_ready(service)
        _worker_ready(service)
        yield service
    finally:
        for proc in procs.values():
            stop_process(proc)
        for name, log in logs.items():
            if log.exists():
                ARTIFACTS.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(log, ARTIFACTS / f"{name}.log")


# ----------------------------------------------------------------------------- clip jobs

CLIP_FLAGS = ("idle=standing idle, breathing", "walk=walks forward", "jump=jumps up")
CLIP_OPTIONS = {"frames": 12, "optimize": {"iterations": 8}, "render": {"size": 96, "supersample": 1}}


@pytest.fixture(scope="session")
def clip_jobs(tmp_path_factory) -> dict[str, Path]:
    """Two 3-clip jobs (idle, walk, jump) run once through `sketch2motion animate`: one on a
    drawing of a person, one on an uploaded rigged GLB of a dog (its tail and ears swing, so each
    clip has morph targets). Returns their output folders."""
    import json

    from click.testing import CliRunner

    from pipeline.cli.animate import command
    from pipeline.io.gltf_export import export_glb
    from tests.e2e.test_animate import _stick_figure
    from tools.synthetic import make_rig

    work = tmp_path_factory.mktemp("clip-jobs")
    (work / "options.json").write_text(json.dumps(CLIP_OPTIONS))
    dog = work / "dog.glb"
    export_glb(make_rig("quadruped"), dog)
    outputs = {}
    for kind, upload in (("drawing", _stick_figure(work / "kid.png")), ("mesh", dog)):
        flags = [a for clip in CLIP_FLAGS for a in ("--clip", clip)]
        res = CliRunner().invoke(command, [str(upload), *flags, "--out", str(work / kind), "--options",
                                           str(work / "options.json"), "--quiet"])
        assert res.exit_code == 0, res.output + repr(res.exception)
        outputs[kind] = work / kind
    return outputs
