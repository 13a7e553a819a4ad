"""The routes the web page relies on besides the job routes: limits and defaults, a job's own
upload, removing a finished job; and the job list carrying each job's stage times."""

from __future__ import annotations

import datetime as dt
import uuid

from pipeline.config import AnimateOptions
from store.db import session_scope
from store.models import StageRun
from tests.api.conftest import drawing_png, job_files


def _submit(client, key, upload: bytes, **kwargs) -> dict:
    files, data = job_files(upload, **kwargs)
    response = client.post("/v1/jobs", files=files, data=data, headers=key.headers)
    assert response.status_code == 202, response.text
    return response.json()


def test_limits_are_public_and_are_the_settings(client, settings):
    response = client.get("/limits")   # no key: a first visit checks uploads before it has one
    assert response.status_code == 200
    body = response.json()
    assert body["limits"]["max_upload_bytes"] == settings.max_upload_bytes == 25 * 1024 * 1024
    assert body["limits"]["max_prompt_chars"] == settings.max_prompt_chars
    assert "image/heic" in body["limits"]["drawing_types"]
    assert body["limits"]["mesh_extensions"] == ["glb", "gltf", "obj", "ply"]
    defaults = AnimateOptions()
    assert body["defaults"]["optimize"]["iterations"] == defaults.optimize.iterations == 100
    assert body["defaults"]["frames"] == defaults.frames


def test_limits_follow_a_changed_setting(settings):
    from fastapi.testclient import TestClient

    from tests.api.conftest import make_app

    with TestClient(make_app(settings, max_upload_bytes=5 * 1024 * 1024)) as client:
        assert client.get("/limits").json()["limits"]["max_upload_bytes"] == 5 * 1024 * 1024


def test_the_input_is_the_upload_and_only_its_owner_reads_it(client, key, make_key, png_bytes):
    job = _submit(client, key, png_bytes)
    response = client.get(f"/v1/jobs/{job['id']}/input", headers=key.headers)
    assert response.status_code == 200
    assert response.content == png_bytes
    assert response.headers["content-type"] == "image/png"
    other = make_key("mallory")
    assert client.get(f"/v1/jobs/{job['id']}/input", headers=other.headers).status_code == 404
    assert client.get(f"/v1/jobs/{job['id']}/input").status_code == 401
    assert client.get(f"/v1/jobs/{job['id']}/input/mask", headers=key.headers).status_code == 404


def test_the_input_mask_is_the_uploaded_mask(client, key):
    drawing, mask = drawing_png(fmt="WEBP"), drawing_png(fmt="JPEG")
    files = {"sketch": ("d.webp", drawing, "image/webp"), "mask": ("m.jpg", mask, "image/jpeg")}
    response = client.post("/v1/jobs", files=files, data={"prompt": "a dog running"}, headers=key.headers)
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    upload = client.get(f"/v1/jobs/{job_id}/input", headers=key.headers)
    assert (upload.content, upload.headers["content-type"]) == (drawing, "image/webp")
    stored = client.get(f"/v1/jobs/{job_id}/input/mask", headers=key.headers)
    assert (stored.content, stored.headers["content-type"]) == (mask, "image/jpeg")


def test_removing_a_finished_job_deletes_its_row_and_files(client, key, make_key, settings, png_bytes):
    job = _submit(client, key, png_bytes)
    job_dir = client.app.state.store.job_dir(job["id"])
    assert job_dir.is_dir()
    # Queued: refused with a readable conflict, nothing removed.
    refused = client.delete(f"/v1/jobs/{job['id']}/record", headers=key.headers)
    assert refused.status_code == 409 and refused.json()["code"] == "conflict"
    assert "cancel it" in refused.json()["message"]
    assert client.delete(f"/v1/jobs/{job['id']}", headers=key.headers).json()["status"] == "canceled"
    other = make_key("mallory")
    assert client.delete(f"/v1/jobs/{job['id']}/record", headers=other.headers).status_code == 404
    assert client.delete(f"/v1/jobs/{job['id']}/record", headers=key.headers).status_code == 204
    assert client.get(f"/v1/jobs/{job['id']}", headers=key.headers).status_code == 404
    assert not job_dir.exists()
    listed = client.get("/v1/jobs", headers=key.headers).json()["data"]
    assert job["id"] not in [j["id"] for j in listed]


def test_the_job_list_carries_stage_times(client, make_key, settings, png_bytes):
    key = make_key("timed")
    job = _submit(client, key, png_bytes)
    # The init stage ran for 2.5 s (written as a worker would: an attempt that succeeded).
    start = dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc)
    with session_scope(settings.database_url) as session:
        session.add(StageRun(job_id=uuid.UUID(job["id"]), stage="init", attempt=1, outcome="succeeded",
                             started_at=start, finished_at=start + dt.timedelta(seconds=2.5)))
    listed = client.get("/v1/jobs", headers=key.headers).json()["data"]
    [entry] = [j for j in listed if j["id"] == job["id"]]
    assert entry["timings"] == {"init": 2.5}
    assert [(s["stage"], s["outcome"], s["seconds"]) for s in entry["stages"]] == [("init", "succeeded", 2.5)]
