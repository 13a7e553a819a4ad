"""Regression tests of the service's smaller defences: the page's CSP and framing headers, the
failed-authentication limit, 401 before 422 for a malformed job id, the idempotency fingerprint
of parsed options and its TTL, SSE back-off on a job that never changes, the cost budget, the
storage checks (with a real, full file system where the tests may mount one) and routing of
MoSDS jobs to live GPU workers."""

from __future__ import annotations

import asyncio
import base64
import datetime as dt
import hashlib
import os
import shutil
import subprocess
import time
import uuid
from html.parser import HTMLParser

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from api.ratelimit import FailedAuthLimiter
from api.sse import job_events
from pipeline.config import AnimateOptions
from pipeline.cost import estimate_seconds
from tests.api.conftest import REPO, make_app, noise_png
from tests.api.test_jobs import job_dirs, post_job, stored_jobs
from store import repository
from store.db import session_scope
from store.models import Job
from worker import registry

STATIC_INDEX = REPO / "api" / "static" / "index.html"
COSTLY = {"frames": 240, "optimize": {"iterations": 5000}, "render": {"size": 1080, "supersample": 4}}


class _InlineScripts(HTMLParser):
    """Collects the text of inline <script> elements and the values of on* attributes."""

    def __init__(self):
        super().__init__()
        self.scripts, self.handlers, self._inside = [], [], False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.handlers += [value for name, value in attrs.items() if name.startswith("on")]
        self._inside = tag == "script" and "src" not in attrs
        if self._inside:
            self.scripts.append("")

    def handle_data(self, data):
        if self._inside:
            self.scripts[-1] += data

    def handle_endtag(self, tag):
        self._inside = False


def _sha256_source(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def test_the_web_page_is_sent_with_a_csp_that_allows_only_its_own_scripts(client):
    response = client.get("/")
    assert response.status_code == 200
    assert response.headers["x-frame-options"] == "DENY"
    assert response.headers["x-content-type-options"] == "nosniff"
    policy = dict(part.strip().split(" ", 1) for part in response.headers["content-security-policy"].split(";"))
    assert policy["frame-ancestors"] == "'none'" and policy["object-src"] == "'none'"
    page = _InlineScripts()
    page.feed(STATIC_INDEX.read_text())
    assert page.scripts and page.handlers  # the import map and the boot-error handler
    allowed = policy["script-src"].split()
    assert allowed[0] == "'self'" and "'unsafe-inline'" not in allowed
    assert {_sha256_source(s) for s in page.scripts + page.handlers} <= set(allowed)
    # The API's answers carry the headers too; the Swagger page keeps its CDN scripts working.
    assert "frame-ancestors 'none'" in client.get("/healthz").headers["content-security-policy"]
    docs = client.get("/docs")
    assert docs.headers["x-frame-options"] == "DENY" and "content-security-policy" not in docs.headers


def test_failed_authentications_are_limited_per_address(app, key):
    limiter = FailedAuthLimiter(app.state.redis, limit=3, window_s=60,
                                prefix=f"s2m:authfail-test:{uuid.uuid4().hex}")
    app.state.failed_auth = limiter
    with TestClient(app, raise_server_exceptions=False) as client:
        assert client.get("/v1/jobs", headers=key.headers).status_code == 200  # successes do not count
        bad = {"Authorization": "Bearer s2m_guess"}
        codes = [client.get(f"/v1/jobs/{uuid.uuid4()}", headers=bad).status_code for _ in range(3)]
        assert codes == [401, 401, 401]
        locked = client.get("/v1/jobs", headers=key.headers)  # even the right key now waits
        assert (locked.status_code, locked.json()["code"]) == (429, "rate_limited")
        assert 1 <= int(locked.headers["retry-after"]) <= 60
        assert "failed authentications" in locked.json()["message"]
        assert client.get("/v1/jobs", headers=bad).status_code == 429


def test_a_malformed_job_id_is_checked_after_the_key(client, key):
    for method in ("GET", "DELETE"):
        unauthenticated = client.request(method, "/v1/jobs/not-a-uuid")
        assert (unauthenticated.status_code, unauthenticated.json()["code"]) == (401, "unauthorized")
        wrong_key = client.request(method, "/v1/jobs/not-a-uuid", headers={"Authorization": "Bearer nope"})
        assert (wrong_key.status_code, wrong_key.json()["code"]) == (401, "invalid_api_key")
        malformed = client.request(method, "/v1/jobs/not-a-uuid", headers=key.headers)
        assert (malformed.status_code, malformed.json()["field"]) == (422, "job_id")
    assert client.get("/v1/jobs/not-a-uuid/events").status_code == 401
    assert client.get("/v1/jobs/not-a-uuid/artifacts/animation.glb").status_code == 401


def test_idempotency_compares_parsed_options_and_forgets_keys_after_the_ttl(app, key, settings):
    with TestClient(app, raise_server_exceptions=False) as client:
        first = post_job(client, key, headers={"Idempotency-Key": "defaults"})
        spelled_out = post_job(client, key, options={"seed": 0, "frames": 48},
                               headers={"Idempotency-Key": "defaults"})
        assert first.status_code == 202 and spelled_out.status_code == 202, spelled_out.text
        assert spelled_out.json()["id"] == first.json()["id"]
        assert spelled_out.headers["idempotent-replayed"] == "true"
        assert post_job(client, key, options={"seed": 1},
                        headers={"Idempotency-Key": "defaults"}).status_code == 409
        # Older than the TTL: the key is free again and makes a new job.
        with session_scope(settings.database_url) as session:
            old = dt.datetime.now(dt.timezone.utc) - dt.timedelta(seconds=settings.idempotency_ttl_s + 60)
            session.execute(update(Job).where(Job.id == uuid.UUID(first.json()["id"])).values(created_at=old))
        later = post_job(client, key, options={"seed": 1}, headers={"Idempotency-Key": "defaults"})
        assert later.status_code == 202 and later.json()["id"] != first.json()["id"]
        assert "idempotent-replayed" not in later.headers


def test_events_of_a_job_that_never_changes_back_off_to_the_longest_interval():
    reads: list[float] = []

    async def load():
        reads.append(time.monotonic())
        return {"status": "queued", "stage": None, "progress": 0.0, "message": "queued"}

    async def never_disconnected():
        return False

    async def follow(seconds: float):
        stream = job_events(load, never_disconnected, poll_s=0.05, poll_max_s=0.4, heartbeat_s=0.01)
        start = time.monotonic()
        async for _ in stream:
            if time.monotonic() - start > seconds:
                break

    asyncio.run(asyncio.wait_for(follow(4.0), 10))
    gaps = [b - a for a, b in zip(reads, reads[1:])]
    # One quiet second at the first interval, then the waits grow to 0.4 s and stay there:
    # about 30 reads in 4 s instead of 80 at a fixed 0.05 s.
    assert len(reads) <= 36, len(reads)
    assert all(g < 0.2 for g in gaps[:15])
    assert gaps[-1] == pytest.approx(0.4, abs=0.1) and gaps[-2] == pytest.approx(0.4, abs=0.1)


def test_the_cost_estimate_is_hand_computable():
    default = AnimateOptions()
    # 2 s + 0.42 ms × 48 frames × 100 iterations + 70 ns × 48 frames × (512 × 2)² pixels
    assert estimate_seconds(default) == pytest.approx(2 + 4.2e-4 * 4800 + 7e-8 * 48 * 1024 ** 2)
    assert estimate_seconds(default) == pytest.approx(7.539, abs=1e-3)
    costly = AnimateOptions.parse(COSTLY)
    assert estimate_seconds(costly) == pytest.approx(2 + 4.2e-4 * 240 * 5000 + 7e-8 * 240 * 4320 ** 2)


def test_over_budget_options_are_refused_naming_the_limit(client, key, settings):
    before_jobs, before_dirs = stored_jobs(settings, key), job_dirs(settings)
    response = post_job(client, key, options=COSTLY)
    body = response.json()
    assert (response.status_code, body["code"], body["field"]) == (422, "job_too_costly", "options")
    assert "the limit is 600 s" in body["message"] and "about 820 s" in body["message"]
    assert stored_jobs(settings, key) == before_jobs and job_dirs(settings) == before_dirs
    assert post_job(client, key, options={"frames": 240}).status_code == 202  # 37 s: fine


def test_submit_answers_507_when_the_disk_keeps_too_little_free(settings, key):
    app = make_app(settings, min_free_bytes=1 << 60)
    with TestClient(app, raise_server_exceptions=False) as client:
        before_jobs, before_dirs = stored_jobs(settings, key), job_dirs(settings)
        response = post_job(client, key)
        assert (response.status_code, response.json()["code"]) == (507, "storage_full")
        assert response.headers["retry-after"] == "60"
        assert stored_jobs(settings, key) == before_jobs and job_dirs(settings) == before_dirs
        ready = client.get("/readyz").json()
        assert ready["checks"]["storage"]["ok"] is False
        free = shutil.disk_usage(settings.artifact_root).free
        assert abs(ready["checks"]["storage"]["free_bytes"] - free) < 64 << 20
        assert ready["status"] == "ready"  # reads and downloads still work


@pytest.fixture
def tiny_disk(tmp_path):
    """A 4 MiB tmpfs mounted for the test (needs root; skipped elsewhere)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)],
                                           capture_output=True).returncode != 0:
        pytest.skip("mounting a small tmpfs needs root")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_disk_that_fills_up_during_submit_answers_507_and_keeps_no_directory(settings, key, tiny_disk,
                                                                                monkeypatch):
    from worker import jobs

    def fill(leave: int) -> None:
        free = shutil.disk_usage(tiny_disk).free
        with open(tiny_disk / "filler", "ab") as out:
            out.write(b"\0" * max(free - leave, 0))

    upload = noise_png(700, 700)  # about 1.4 MiB
    assert len(upload) > 1 << 20
    fill(leave=600 << 10)
    app = make_app(settings, artifact_root=tiny_disk, min_free_bytes=0)
    with TestClient(app, raise_server_exceptions=False) as client:
        before = stored_jobs(settings, key)
        # The pre-check compares the upload with the free space: 507 before anything is written.
        response = post_job(client, key, upload=upload)
        assert (response.status_code, response.json()["code"]) == (507, "storage_full")
        assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler"]
        # A race the pre-check cannot see: the space goes while the job directory is written,
        # and the copy of the upload fails with ENOSPC for real.
        (tiny_disk / "filler").unlink()
        real_submit = jobs.submit_job

        def fill_then_submit(**kwargs):
            fill(leave=600 << 10)
            return real_submit(**kwargs)

        monkeypatch.setattr(jobs, "submit_job", fill_then_submit)
        raced = post_job(client, key, upload=upload)
        assert (raced.status_code, raced.json()["code"]) == (507, "storage_full"), raced.text
        assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler"]  # no orphan directory
        assert stored_jobs(settings, key) == before
        storage = client.get("/readyz").json()["checks"]["storage"]
        assert 0 <= storage["free_bytes"] <= 600 << 10


def test_mosds_jobs_need_a_registered_gpu_worker(app, key, settings):
    import redis

    mosds = {"guidance": {"backend": "mosds"}, "frames": 8}
    client_redis = redis.Redis.from_url(settings.broker_url)
    gpu = settings.queue("gpu")
    try:
        with TestClient(app, raise_server_exceptions=False) as client:
            refused = post_job(client, key, options=mosds)
            assert (refused.status_code, refused.json()["code"]) == (503, "guidance_unavailable")
            assert refused.json()["field"] == "options.guidance.backend"
            registry.heartbeat(client_redis, [gpu], "gpu-0@box", now=time.time() - 3600 + 100)
            assert post_job(client, key, options=mosds).status_code == 503  # seen, but long ago
            registry.heartbeat(client_redis, [gpu], "gpu-0@box")
            assert post_job(client, key, options=mosds).status_code == 202
            assert post_job(client, key, options={"frames": 8}).status_code == 202  # cpu: no check
    finally:
        client_redis.delete(registry.consumers_key(gpu))
        client_redis.close()


def test_cost_and_routing_checks_store_nothing(client, key, settings):
    with session_scope(settings.database_url) as session:
        count = len(repository.list_jobs(session, owner_id=key.id, limit=200).jobs)
    post_job(client, key, options={"guidance": {"backend": "mosds"}})
    post_job(client, key, options=COSTLY)
    assert stored_jobs(settings, key) == count
