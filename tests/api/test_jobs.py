"""The /v1 routes in-process against real PostgreSQL and Redis (enqueue only records job ids)."""

from __future__ import annotations

import json
import struct
import threading
import uuid

import pytest
from fastapi.testclient import TestClient
from PIL import Image

from pipeline.errors import InputError
from sqlalchemy import func, select

from store import repository
from store.db import session_scope
from store.models import Job, utcnow
from store.repository._common import waiting_clause
from tests.api.conftest import SMALL_OPTIONS, drawing_png, job_files, make_app, rigged_glb


def post_job(client, key, upload=None, field_name="sketch", headers=None, **kwargs):
    files, data = job_files(upload if upload is not None else drawing_png(), field_name, **kwargs)
    return client.post("/v1/jobs", files=files, data=data, headers={**key.headers, **(headers or {})})


def stored_jobs(settings, key) -> int:
    with session_scope(settings.database_url) as session:
        return len(repository.list_jobs(session, owner_id=key.id, limit=200).jobs)


def job_dirs(settings) -> set[str]:
    return {p.name for p in settings.artifact_root.iterdir()} if settings.artifact_root.exists() else set()


def test_submit_answers_202_with_location_and_a_queued_job(client, app, key, settings):
    response = post_job(client, key, options=SMALL_OPTIONS)
    assert response.status_code == 202, response.text
    body = response.json()
    assert response.headers["location"] == f"/v1/jobs/{body['id']}"
    with session_scope(settings.database_url) as session:  # other tests' waiting jobs too
        waiting = session.scalar(select(func.count()).where(waiting_clause(Job.__table__, utcnow())))
    assert (body["status"], body["progress"], body["queue_position"]) == ("queued", 0.0, waiting)
    assert body["options"]["frames"] == 8 and body["options"]["render"]["size"] == 64
    assert body["input_kind"] == "sketch" and body["prompt"] == "a dog running happily"
    assert app.state.enqueue.job_ids == [uuid.UUID(body["id"])]
    # The row is committed with the upload in the job directory.
    with session_scope(settings.database_url) as session:
        row = repository.get_job(session, job_id=body["id"], owner_id=key.id)
        assert row.input_checksum and row.input_kind == "sketch"
    assert (settings.artifact_root / body["id"] / row.input_name).read_bytes() == drawing_png()
    got = client.get(response.headers["location"], headers=key.headers).json()
    assert got["id"] == body["id"] and got["links"]["events"] == f"/v1/jobs/{body['id']}/events"


def test_a_rigged_glb_is_accepted_as_mesh(client, key, tmp_path):
    response = post_job(client, key, rigged_glb(tmp_path), "mesh", filename="dog.glb",
                        content_type="model/gltf-binary", prompt="a dog walking")
    assert response.status_code == 202, response.text
    assert response.json()["input_kind"] == "mesh"


def test_queue_position_counts_older_queued_jobs(client, key, make_key):
    other = make_key("bob")
    first = post_job(client, other).json()
    second = post_job(client, key).json()
    assert second["queue_position"] == first["queue_position"] + 1


@pytest.mark.parametrize("headers, code", [
    ({}, "unauthorized"),
    ({"Authorization": "Basic dXNlcjpwYXNz"}, "unauthorized"),
    ({"Authorization": "Bearer s2m_not-a-real-key"}, "invalid_api_key"),
])
def test_v1_routes_need_a_valid_bearer_key(client, headers, code):
    for method, path in [("GET", "/v1/jobs"), ("POST", "/v1/jobs"),
                         ("GET", f"/v1/jobs/{uuid.uuid4()}"), ("DELETE", f"/v1/jobs/{uuid.uuid4()}"),
                         ("GET", f"/v1/jobs/{uuid.uuid4()}/events"),
                         ("GET", f"/v1/jobs/{uuid.uuid4()}/artifacts/animation.glb")]:
        response = client.request(method, path, headers=headers)
        assert response.status_code == 401, (method, path)
        assert response.json()["code"] == code
        assert response.headers["www-authenticate"] == "Bearer"


def test_a_revoked_key_gets_401_at_once(client, key, settings):
    job = post_job(client, key).json()
    with session_scope(settings.database_url) as session:
        repository.revoke_api_key(session, key=str(key.id))
    response = client.get(f"/v1/jobs/{job['id']}", headers=key.headers)
    assert (response.status_code, response.json()["code"]) == (401, "invalid_api_key")


def test_another_key_sees_404_on_every_route(client, key, make_key, settings):
    job = post_job(client, key).json()
    repository_name = "thumbnail.png"
    with session_scope(settings.database_url) as session:
        from store.artifacts import store_from_settings

        info = store_from_settings(settings).put(job["id"], repository_name, drawing_png())
        repository.record_artifacts(session, job_id=job["id"], stage="render", infos=[info])
    mallory = make_key("mallory")
    base = f"/v1/jobs/{job['id']}"
    for method, path in [("GET", base), ("DELETE", base), ("GET", base + "/events"),
                         ("GET", base + "/artifacts/thumbnail.png")]:
        theirs = client.request(method, path, headers=mallory.headers)
        missing = client.request(method, f"/v1/jobs/{uuid.uuid4()}" + path[len(base):],
                                 headers=mallory.headers)
        assert theirs.status_code == missing.status_code == 404, (method, path)
        assert theirs.json() == missing.json()  # indistinguishable from a job that does not exist
    assert client.get("/v1/jobs", headers=mallory.headers).json()["data"] == []
    # ...and the owner still sees an unchanged, uncanceled job with its artifact.
    mine = client.get(base, headers=key.headers).json()
    assert mine["status"] == "queued" and [a["name"] for a in mine["artifacts"]] == ["thumbnail.png"]
    assert client.get(base + "/artifacts/thumbnail.png", headers=key.headers).content == drawing_png()


def test_list_paginates_with_a_cursor_and_filters_by_status(client, key, settings):
    ids = [post_job(client, key, prompt=f"a cat jumping {i}").json()["id"] for i in range(5)]
    client.delete(f"/v1/jobs/{ids[1]}", headers=key.headers)
    seen, cursor = [], None
    while True:
        params = {"limit": 2, **({"cursor": cursor} if cursor else {})}
        page = client.get("/v1/jobs", params=params, headers=key.headers).json()
        seen += [job["id"] for job in page["data"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == ids[::-1]  # newest first, each exactly once
    canceled = client.get("/v1/jobs", params={"status": "canceled"}, headers=key.headers).json()
    assert [job["id"] for job in canceled["data"]] == [ids[1]]
    both = client.get("/v1/jobs", params=[("status", "canceled"), ("status", "queued")],
                      headers=key.headers).json()
    assert len(both["data"]) == 5
    bad = client.get("/v1/jobs", params={"cursor": "bm9wZQ"}, headers=key.headers)
    assert (bad.status_code, bad.json()["code"], bad.json()["field"]) == (422, "invalid_cursor", "cursor")
    bad = client.get("/v1/jobs", params={"status": "exploded"}, headers=key.headers)
    assert (bad.status_code, bad.json()["code"], bad.json()["field"]) == (422, "invalid_request", "status.0")


def test_cancel_marks_the_job_canceled_and_is_idempotent(client, key):
    job = post_job(client, key).json()
    first = client.delete(f"/v1/jobs/{job['id']}", headers=key.headers)
    assert first.status_code == 200
    assert (first.json()["status"], first.json()["queue_position"]) == ("canceled", None)
    assert first.json()["finished_at"] is not None
    again = client.delete(f"/v1/jobs/{job['id']}", headers=key.headers)
    assert again.json()["status"] == "canceled" and again.json()["finished_at"] == first.json()["finished_at"]


def test_idempotency_key_returns_the_original_job_and_409_for_another_body(client, app, key, make_key):
    first = post_job(client, key, headers={"Idempotency-Key": "order-42"})
    again = post_job(client, key, headers={"Idempotency-Key": "order-42"})
    assert first.status_code == again.status_code == 202
    assert again.json()["id"] == first.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    assert len(app.state.enqueue.job_ids) == 1  # enqueued once
    other_body = post_job(client, key, prompt="a cat sleeping", headers={"Idempotency-Key": "order-42"})
    assert other_body.status_code == 409
    assert other_body.json() == {"code": "idempotency_conflict", "field": "Idempotency-Key",
                                 "message": other_body.json()["message"]}
    # The same key under another API key is a different namespace.
    bob = make_key("bob")
    theirs = post_job(client, bob, headers={"Idempotency-Key": "order-42"})
    assert theirs.status_code == 202 and theirs.json()["id"] != first.json()["id"]
    bad = post_job(client, key, headers={"Idempotency-Key": "has space"})
    assert (bad.status_code, bad.json()["field"]) == (422, "Idempotency-Key")


def test_parallel_identical_requests_make_one_job(settings, key):
    app = make_app(settings)
    results = []
    with TestClient(app) as client:
        def send():
            results.append(post_job(client, key, headers={"Idempotency-Key": "race"}))
        threads = [threading.Thread(target=send) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert {r.status_code for r in results} == {202}
    assert len({r.json()["id"] for r in results}) == 1
    assert len(app.state.enqueue.job_ids) == 1


def _tiny_glb_with_uri(uri: str) -> bytes:
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": 36, "uri": uri}]}
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _glb_without_position_view(tmp_path) -> bytes:
    """A rigged GLB whose POSITION accessor lost its bufferView (glTF reads it as all zeros)."""
    data = rigged_glb(tmp_path)
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + length])
    binary = data[20 + length + 8:]
    position = doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    del doc["accessors"][position]["bufferView"]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _bomb_png() -> bytes:
    import io

    buffer = io.BytesIO()
    Image.new("1", (10000, 10000)).save(buffer, "PNG")
    return buffer.getvalue()


BAD_INPUTS = [
    # (description, form builder, status, code, field)
    ("text posing as a PNG", lambda tmp: job_files(b"I am not an image\n" * 20, filename="x.png"),
     415, "unsupported_media_type", "sketch"),
    ("a GLB sent as the drawing", lambda tmp: job_files(rigged_glb(tmp), filename="x.png"),
     415, "unsupported_media_type", "sketch"),
    ("a PNG sent as the mesh", lambda tmp: job_files(drawing_png(), "mesh", filename="x.glb",
                                                     content_type="model/gltf-binary"),
     415, "unsupported_media_type", "mesh"),
    ("a GIF", lambda tmp: job_files(b"GIF89a" + b"\0" * 100, filename="x.gif"),
     415, "unsupported_media_type", "sketch"),
    ("an empty file", lambda tmp: job_files(b""), 422, "empty_upload", "sketch"),
    ("a truncated PNG", lambda tmp: job_files(drawing_png(256)[:600]), 422, "invalid_image", "sketch"),
    ("a decompression bomb", lambda tmp: job_files(_bomb_png()), 422, "image_too_large", "sketch"),
    ("a truncated GLB", lambda tmp: job_files(rigged_glb(tmp)[:-100], "mesh", filename="a.glb"),
     422, "invalid_mesh", "mesh"),
    ("a glTF with an external URI", lambda tmp: job_files(_tiny_glb_with_uri("../../etc/passwd"), "mesh"),
     422, "unsupported_format", "mesh"),
    ("an OBJ with NaN", lambda tmp: job_files(b"v 0 0 0\nv nan 1 0\nv 1 0 0\nf 1 2 3\n", "mesh",
                                              filename="a.obj", content_type="text/plain"),
     422, "invalid_mesh", "mesh"),
    ("no prompt", lambda tmp: job_files(drawing_png(), prompt=""), 422, "prompt_empty", "prompt"),
    ("a prompt of zero-width characters only",
     lambda tmp: job_files(drawing_png(), prompt="\u200b\u200c\u200d\ufeff\u2060"),
     422, "prompt_empty", "prompt"),
    ("a prompt of Hangul fillers and a no-break space",
     lambda tmp: job_files(drawing_png(), prompt="\u3164\u00a0\u3164"), 422, "prompt_empty", "prompt"),
    ("an OBJ whose vertices are all at one point",
     lambda tmp: job_files(b"v 1 1 1\nv 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\nf 1 3 4\n", "mesh",
                           filename="a.obj", content_type="text/plain"),
     422, "invalid_mesh", "mesh"),
    ("an OBJ whose vertices are all on a line",
     lambda tmp: job_files(b"v 0 0 0\nv 1 2 3\nv 2 4 6\nv 3 6 9\nf 1 2 3\nf 1 3 4\n", "mesh",
                           filename="a.obj", content_type="text/plain"),
     422, "invalid_mesh", "mesh"),
    ("a GLB whose positions have no bufferView", lambda tmp: job_files(
        _glb_without_position_view(tmp), "mesh", filename="a.glb"), 422, "invalid_mesh", "mesh"),
    ("a prompt of 501 characters", lambda tmp: job_files(drawing_png(), prompt="a" * 501),
     422, "prompt_too_long", "prompt"),
    ("7 frames", lambda tmp: job_files(drawing_png(), options={"frames": 7}),
     422, "invalid_options", "options.frames"),
    ("241 frames", lambda tmp: job_files(drawing_png(), options={"frames": 241}),
     422, "invalid_options", "options.frames"),
    ("fps 61", lambda tmp: job_files(drawing_png(), options={"fps": 61}),
     422, "invalid_options", "options.fps"),
    ("fps 7", lambda tmp: job_files(drawing_png(), options={"fps": 7}),
     422, "invalid_options", "options.fps"),
    ("too many iterations", lambda tmp: job_files(drawing_png(), options={"optimize": {"iterations": 10**6}}),
     422, "invalid_options", "options.optimize.iterations"),
    ("a crop outside the drawing", lambda tmp: job_files(drawing_png(), options={"crop": [300, 0, 50, 50]}),
     422, "invalid_crop", "options.crop"),
    ("a crop of negative width", lambda tmp: job_files(drawing_png(), options={"crop": [0, 0, -5, 50]}),
     422, "invalid_options", "options"),
    ("an unknown option", lambda tmp: job_files(drawing_png(), options={"frames": 12, "colour": "red"}),
     422, "invalid_options", "options.colour"),
    ("options that are not JSON", lambda tmp: ({"sketch": ("a.png", drawing_png(), "image/png")},
                                               {"prompt": "a cat", "options": "{frames: 12"}),
     422, "invalid_options", "options"),
    ("no file at all", lambda tmp: ({"prompt": (None, "a cat jumping")}, {}),
     422, "missing_upload", "sketch"),
    ("both a sketch and a mesh", lambda tmp: ({"sketch": ("a.png", drawing_png(), "image/png"),
                                               "mesh": ("a.glb", rigged_glb(tmp), "model/gltf-binary")},
                                              {"prompt": "a cat"}),
     422, "invalid_request", "mesh"),
    ("an unknown form field", lambda tmp: ({"sketch": ("a.png", drawing_png(), "image/png")},
                                           {"prompt": "a cat", "owner": "root"}),
     422, "invalid_request", "owner"),
]


@pytest.mark.parametrize("label, build, status, code, field", BAD_INPUTS,
                         ids=[case[0] for case in BAD_INPUTS])
def test_bad_input_is_refused_with_its_code_and_nothing_is_stored(client, key, settings, tmp_path,
                                                                  label, build, status, code, field):
    before = job_dirs(settings)
    files, data = build(tmp_path)
    response = client.post("/v1/jobs", files=files or None, data=data, headers=key.headers)
    assert response.status_code == status, response.text
    body = response.json()
    assert (body["code"], body["field"]) == (code, field)
    assert body["message"] and "Traceback" not in body["message"]
    assert stored_jobs(settings, key) == 0
    assert job_dirs(settings) == before


def test_mesh_over_the_budget_is_refused(settings, key, tmp_path):
    app = make_app(settings, max_vertices=100)
    with TestClient(app) as client:
        response = post_job(client, key, rigged_glb(tmp_path), "mesh", filename="a.glb")
    assert response.status_code == 422
    assert (response.json()["code"], response.json()["field"]) == ("mesh_too_large", "mesh")
    assert stored_jobs(settings, key) == 0


def test_body_is_a_form_not_json(client, key):
    response = client.post("/v1/jobs", json={"prompt": "a cat"}, headers=key.headers)
    assert (response.status_code, response.json()["code"]) == (415, "unsupported_media_type")
    broken = client.post("/v1/jobs", content=b"--xyz\r\nnot a part",
                         headers={**key.headers, "Content-Type": "multipart/form-data; boundary=xyz"})
    assert broken.status_code in (400, 422) and broken.json()["code"] in ("malformed_body", "missing_upload")


def test_upload_over_25_mb_is_413_from_the_declared_length(client, key, settings):
    files, data = job_files(drawing_png() + b"\0" * (25 * 1024 * 1024))
    response = client.post("/v1/jobs", files=files, data=data, headers=key.headers)
    assert (response.status_code, response.json()["code"]) == (413, "upload_too_large")
    assert stored_jobs(settings, key) == 0


def test_upload_size_is_counted_without_a_content_length(settings, key):
    """A chunked body is counted as it arrives (test_live.py shows it is cut off early)."""
    app = make_app(settings, max_upload_bytes=64 * 1024)
    sent = []
    boundary = "s2mboundary"

    def body():
        yield (f"--{boundary}\r\nContent-Disposition: form-data; name=\"sketch\"; filename=\"a.png\"\r\n"
               "Content-Type: image/png\r\n\r\n").encode() + drawing_png()
        for _ in range(1000):  # 16 MB if nobody stopped us
            sent.append(1)
            yield b"\0" * 16384

    with TestClient(app) as client:
        response = client.post("/v1/jobs", content=body(), headers={
            **key.headers, "Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert (response.status_code, response.json()["code"]) == (413, "upload_too_large")
    assert stored_jobs(settings, key) == 0


def test_rate_limit_answers_429_with_retry_after(settings, key):
    app = make_app(settings, rate_limit_reads_per_minute=5)
    with TestClient(app) as client:
        codes = [client.get("/v1/jobs", headers=key.headers).status_code for _ in range(7)]
        limited = client.get("/v1/jobs", headers=key.headers)
    assert codes == [200] * 5 + [429] * 2
    assert limited.json()["code"] == "rate_limited"
    assert 1 <= int(limited.headers["retry-after"]) <= 60


def test_active_job_limit_answers_429_until_a_job_ends(settings, key):
    app = make_app(settings, max_active_jobs=2)
    with TestClient(app) as client:
        first, second = post_job(client, key).json(), post_job(client, key).json()
        third = post_job(client, key)
        assert (third.status_code, third.json()["code"]) == (429, "too_many_active_jobs")
        assert int(third.headers["retry-after"]) > 0
        client.delete(f"/v1/jobs/{first['id']}", headers=key.headers)
        assert post_job(client, key).status_code == 202
    assert second["status"] == "queued"


def test_active_job_limit_holds_under_parallel_submissions(settings, key):
    app = make_app(settings, max_active_jobs=2)
    results = []
    with TestClient(app) as client:
        threads = [threading.Thread(target=lambda: results.append(post_job(client, key).status_code))
                   for _ in range(5)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert sorted(results) == [202, 202, 429, 429, 429]
    assert stored_jobs(settings, key) == 2


def test_cors_origins_are_configurable(settings):
    app = make_app(settings, cors_origins=["https://app.example"])
    with TestClient(app) as client:
        ok = client.options("/v1/jobs", headers={"Origin": "https://app.example",
                                                 "Access-Control-Request-Method": "POST"})
        other = client.options("/v1/jobs", headers={"Origin": "https://evil.example",
                                                    "Access-Control-Request-Method": "POST"})
    assert ok.headers["access-control-allow-origin"] == "https://app.example"
    assert "access-control-allow-origin" not in other.headers


def test_unknown_routes_and_methods_answer_json_errors(client, key):
    missing = client.get("/v1/nothing", headers=key.headers)
    assert (missing.status_code, missing.json()["code"]) == (404, "not_found")
    wrong = client.put("/v1/jobs", headers=key.headers)
    assert (wrong.status_code, wrong.json()["code"]) == (405, "method_not_allowed")
    bad_id = client.get("/v1/jobs/not-a-uuid", headers=key.headers)
    assert (bad_id.status_code, bad_id.json()["code"], bad_id.json()["field"]) == (422, "invalid_request", "job_id")


def test_job_reads_survive_the_database_closing_their_connections(client, key, settings):
    """The read path skips the liveness ping; a connection the server killed is retried once."""
    import psycopg
    from sqlalchemy.engine import make_url

    job = post_job(client, key).json()
    assert client.get(f"/v1/jobs/{job['id']}", headers=key.headers).status_code == 200
    url = make_url(settings.database_url)
    with psycopg.connect(host=url.host, port=url.port, user=url.username, dbname="postgres",
                         autocommit=True) as admin:
        killed = admin.execute("SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                               "WHERE datname = %s AND pid <> pg_backend_pid()",
                               (url.database,)).fetchone()[0]
    assert killed >= 1
    response = client.get(f"/v1/jobs/{job['id']}", headers=key.headers)
    assert response.status_code == 200 and response.json()["id"] == job["id"]


def test_a_degenerate_mesh_never_reaches_the_worker(client, app, key, settings):
    """All vertices at one point used to pass the checks and fail later in the rigging with an
    internal error (negative voxel-grid dimensions)."""
    before = len(app.state.enqueue.job_ids)
    response = post_job(client, key, b"v 0.5 0.5 0.5\n" * 8 + b"f 1 2 3\nf 4 5 6\nf 6 7 8\n", "mesh",
                        filename="point.obj", content_type="text/plain")
    assert response.status_code == 422
    body = response.json()
    assert (body["code"], body["field"]) == ("invalid_mesh", "mesh")
    assert "one point" in body["message"]
    assert len(app.state.enqueue.job_ids) == before


def test_unexpected_parser_failures_become_422_not_500(tmp_path, monkeypatch):
    from api.submit import CheckedUpload, check_contents
    from api.uploads import UploadedFile
    from pipeline.config import AnimateOptions
    from pipeline.io import inputs
    from pipeline.io.limits import InputLimits

    def broken(path, kind, limits, mask=None, crop=None):
        raise IndexError("a bug in a parser")

    monkeypatch.setattr(inputs, "check_upload", broken)
    path = tmp_path / "a.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    upload = UploadedFile("mesh", "a.obj", path, path.stat().st_size, "x", b"", "obj")
    with pytest.raises(InputError) as err:
        check_contents(CheckedUpload("mesh", upload, None, "a cat", AnimateOptions(), {}, InputLimits()))
    assert (err.value.code, err.value.field) == ("invalid_mesh", "mesh")
    assert "IndexError" in err.value.message
