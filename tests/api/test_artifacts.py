"""Artifact downloads: media types, ETag / 304, Cache-Control, byte ranges (206 / 416)."""

from __future__ import annotations

import os

import pytest

from store import repository
from store.artifacts import store_from_settings
from store.db import session_scope
from tests.api.test_jobs import post_job


@pytest.fixture
def finished_job(client, key, settings):
    """A job with a GLB, an MP4-sized blob, a PNG and a JSON report, marked succeeded."""
    job = post_job(client, key).json()
    store = store_from_settings(settings)
    files = {"animation.glb": b"glTF" + os.urandom(5000), "preview.mp4": os.urandom(100_000),
             "thumbnail.png": b"\x89PNG\r\n\x1a\n" + os.urandom(300),
             "report.json": b'{"frames": 12}'}
    with session_scope(settings.database_url) as session:
        infos = [store.put(job["id"], name, data) for name, data in files.items()]
        repository.record_artifacts(session, job_id=job["id"], stage="render", infos=infos)
        repository.mark_succeeded(session, job_id=job["id"])
    return job["id"], files


def url(job_id, name):
    return f"/v1/jobs/{job_id}/artifacts/{name}"


def test_artifacts_have_their_media_types_and_are_linked_from_the_job(client, key, finished_job):
    job_id, files = finished_job
    expected = {"animation.glb": "model/gltf-binary", "preview.mp4": "video/mp4",
                "thumbnail.png": "image/png", "report.json": "application/json"}
    for name, media_type in expected.items():
        response = client.get(url(job_id, name), headers=key.headers)
        assert response.status_code == 200
        assert response.headers["content-type"].split(";")[0] == media_type
        assert response.content == files[name]
        assert response.headers["cache-control"] == "private, max-age=31536000, immutable"
        assert response.headers["x-content-type-options"] == "nosniff"
    job = client.get(f"/v1/jobs/{job_id}", headers=key.headers).json()
    assert job["status"] == "succeeded"
    assert job["links"]["artifacts"]["preview.mp4"] == url(job_id, "preview.mp4")
    assert {a["name"]: a["size"] for a in job["artifacts"]} == {n: len(d) for n, d in files.items()}


def test_etag_is_the_checksum_and_if_none_match_gives_304(client, key, finished_job):
    import hashlib

    job_id, files = finished_job
    first = client.get(url(job_id, "animation.glb"), headers=key.headers)
    assert first.headers["etag"] == f'"{hashlib.sha256(files["animation.glb"]).hexdigest()}"'
    cached = client.get(url(job_id, "animation.glb"),
                        headers={**key.headers, "If-None-Match": first.headers["etag"]})
    assert cached.status_code == 304 and cached.content == b""
    stale = client.get(url(job_id, "animation.glb"), headers={**key.headers, "If-None-Match": '"x"'})
    assert stale.status_code == 200


@pytest.mark.parametrize("header, start, end", [
    ("bytes=0-99", 0, 99),
    ("bytes=1000-", 1000, 99_999),
    ("bytes=-500", 99_500, 99_999),
    ("bytes=99990-200000", 99_990, 99_999),
])
def test_mp4_byte_ranges(client, key, finished_job, header, start, end):
    job_id, files = finished_job
    response = client.get(url(job_id, "preview.mp4"), headers={**key.headers, "Range": header})
    assert response.status_code == 206
    assert response.headers["content-range"] == f"bytes {start}-{end}/100000"
    assert response.content == files["preview.mp4"][start:end + 1]
    assert int(response.headers["content-length"]) == end - start + 1


def test_unsatisfiable_and_ignored_ranges(client, key, finished_job):
    job_id, files = finished_job
    beyond = client.get(url(job_id, "preview.mp4"), headers={**key.headers, "Range": "bytes=100000-"})
    assert beyond.status_code == 416
    assert beyond.headers["content-range"] == "bytes */100000"
    assert (beyond.json()["code"], beyond.json()["field"]) == ("range_not_satisfiable", "Range")
    for ignored in ("bytes=5-2", "items=0-1", "bytes=0-1,5-6", "nonsense"):
        whole = client.get(url(job_id, "preview.mp4"), headers={**key.headers, "Range": ignored})
        assert whole.status_code == 200 and len(whole.content) == 100_000
    # If-Range with a stale validator sends the whole (new) file instead of a wrong slice.
    stale = client.get(url(job_id, "preview.mp4"),
                       headers={**key.headers, "Range": "bytes=0-9", "If-Range": '"old"'})
    assert stale.status_code == 200 and len(stale.content) == 100_000


def test_unknown_or_unsafe_artifact_names_are_404_or_422(client, key, finished_job):
    job_id, _ = finished_job
    assert client.get(url(job_id, "motion.npz"), headers=key.headers).status_code == 404
    for name in ("..%2F..%2Fetc%2Fpasswd", ".hidden", "a" * 80 + ".glb"):
        response = client.get(url(job_id, name), headers=key.headers)
        assert response.status_code in (404, 422), name
        assert response.json()["code"] in ("not_found", "invalid_request")


def test_artifacts_of_a_running_job_are_not_cached(client, key, settings):
    job = post_job(client, key).json()
    store = store_from_settings(settings)
    with session_scope(settings.database_url) as session:
        info = store.put(job["id"], "rig.glb", b"glTF-rig")
        repository.record_artifacts(session, job_id=job["id"], stage="init", infos=[info])
    response = client.get(url(job["id"], "rig.glb"), headers=key.headers)
    assert response.status_code == 200 and response.headers["cache-control"] == "private, no-cache"
