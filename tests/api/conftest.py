"""Fixtures of the API tests: a private PostgreSQL database and a private Redis server for the
whole session, an in-process app whose enqueue only records job ids, API keys, and input files.

Tests that need real worker and server processes (test_e2e.py) start them from `live_service`.
"""

from __future__ import annotations

import io
import os
import secrets
import shutil
import subprocess
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tools.processes import free_port, wait_for_port

__all__ = ["free_port", "wait_for_port"]  # the test modules import them from here too

REPO = Path(__file__).resolve().parents[2]
PG_ADMIN_URL = os.environ.get("S2M_TEST_PG_ADMIN", "postgresql://postgres@127.0.0.1:5432/test")
# The smallest job that still exercises every stage (about 6 s of pipeline time here).
SMALL_OPTIONS = {"frames": 8, "optimize": {"iterations": 3}, "secondary": {"substeps": 2},
                 "rig": {"working_size": 256, "face_budget": 1500},
                 "render": {"size": 64, "supersample": 1}}


@dataclass
class RedisServer:
    """A redis-server process of our own (so tests can stop it and start it again)."""

    port: int
    workdir: Path
    proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> "RedisServer":
        self.proc = subprocess.Popen(
            [shutil.which("redis-server") or "redis-server", "--port", str(self.port),
             "--bind", "127.0.0.1", "--save", "", "--appendonly", "no", "--dir", str(self.workdir)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_port(self.port, proc=self.proc)
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)
        self.proc = None


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory) -> RedisServer:
    server = RedisServer(free_port(), tmp_path_factory.mktemp("redis")).start()
    yield server
    server.stop()


@pytest.fixture(scope="session")
def pg_url() -> str:
    """A fresh database on the real PostgreSQL server, dropped after the session."""
    import psycopg

    name = f"s2m_api_{os.getpid()}_{secrets.token_hex(3)}"
    with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    base = PG_ADMIN_URL.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://", 1)
    yield f"{base}/{name}"
    from store.db import dispose_engines

    dispose_engines()
    with psycopg.connect(PG_ADMIN_URL, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def settings(pg_url, redis_server, tmp_path_factory):
    from api.config import ApiSettings
    from store.db import upgrade_database

    upgrade_database(pg_url)
    return ApiSettings(database_url=pg_url, broker_url=redis_server.url,
                       artifact_root=tmp_path_factory.mktemp("artifacts"),
                       queue_prefix=f"apitest{secrets.token_hex(3)}.", migrate_on_start=False,
                       events_poll_s=0.05, max_active_jobs=100)


@dataclass
class Enqueued:
    job_ids: list = field(default_factory=list)

    def __call__(self, job_id) -> None:
        self.job_ids.append(job_id)


def make_app(settings, **overrides):
    from api.main import create_app

    app = create_app(settings.model_copy(update=overrides) if overrides else settings)
    app.state.enqueue = Enqueued()
    return app


@pytest.fixture
def app(settings):
    return make_app(settings)


@pytest.fixture
def client(app):
    from fastapi.testclient import TestClient

    with TestClient(app, raise_server_exceptions=False) as test_client:
        yield test_client


def module_client(settings):
    """One client on one app for a whole module whose tests build on each other's jobs; use as
    ``client = pytest.fixture(scope="module", name="client")(module_client)``."""
    from fastapi.testclient import TestClient

    with TestClient(make_app(settings), raise_server_exceptions=False) as test_client:
        yield test_client


@dataclass
class Key:
    id: uuid.UUID
    token: str

    @property
    def headers(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}


def key_maker(settings, default_name: str):
    """A function that creates an API key in the test database and returns it as a `Key`."""
    from store import repository
    from store.db import session_scope

    def make(name: str = default_name) -> Key:
        with session_scope(settings.database_url) as session:
            row, token = repository.create_api_key(session, name=name)
            return Key(row.id, token)

    return make


@pytest.fixture
def make_key(settings):
    return key_maker(settings, "test")


@pytest.fixture
def key(make_key) -> Key:
    return make_key("alice")


# ----------------------------------------------------------------------------------------------
# Input files


def drawing_png(size: int = 192, fmt: str = "PNG") -> bytes:
    """A dark four-legged blob on white paper: enough shape for the rigging stage."""
    from PIL import ImageDraw

    image = Image.new("RGB", (size, size), "white")
    draw = ImageDraw.Draw(image)
    s = size / 192
    draw.ellipse([40 * s, 60 * s, 150 * s, 115 * s], fill=(40, 40, 40))        # body
    draw.ellipse([135 * s, 40 * s, 175 * s, 80 * s], fill=(40, 40, 40))        # head
    for x in (50, 75, 115, 135):                                               # legs
        draw.rectangle([x * s, 100 * s, (x + 10) * s, 160 * s], fill=(40, 40, 40))
    buffer = io.BytesIO()
    image.save(buffer, fmt)
    return buffer.getvalue()


def rigged_glb(tmp_path: Path, kind: str = "quadruped", rings: int = 6, segs: int = 10) -> bytes:
    """A rigged tube character as GLB bytes; ``rings``/``segs`` set its vertex count (a biped has
    16 tubes of rings × segs + 2 vertices each)."""
    from pipeline.io.gltf_export import export_glb
    from tools.synthetic import make_rig

    path = tmp_path / f"{kind}-{rings}x{segs}.glb"
    export_glb(make_rig(kind, rings=rings, segs=segs), path)
    return path.read_bytes()


def job_files(upload: bytes, field_name: str = "sketch", prompt: str = "a dog running happily",
              options: dict | None = None, filename: str = "drawing.png",
              content_type: str = "image/png") -> tuple[dict, dict]:
    import json

    files = {field_name: (filename, upload, content_type)}
    data = {"prompt": prompt}
    if options is not None:
        data["options"] = json.dumps(options)
    return files, data


@pytest.fixture(scope="session")
def png_bytes() -> bytes:
    return drawing_png()


def run_python(*args: str, env: dict | None = None, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], cwd=REPO, env={**os.environ, **(env or {})},
                            **kwargs)


def noise_png(width: int, height: int) -> bytes:
    rng = np.random.default_rng(0)
    buffer = io.BytesIO()
    Image.fromarray(rng.integers(0, 255, (height, width, 3), dtype=np.uint8)).save(buffer, "PNG")
    return buffer.getvalue()
