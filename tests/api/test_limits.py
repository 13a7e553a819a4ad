"""Each input limit of the settings (`InputLimits`' fields, ``S2M_MAX_*``) decides what the API
accepts, in both directions, and the accepted job carries the limits to the worker in job.json.

The same limits through a real server and a real worker: test_live_limits.py.
"""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from tests.api.conftest import SMALL_OPTIONS, drawing_png, job_files, make_app, rigged_glb

# A biped of 16 tubes with 2 rings of 53 vertices and 2 caps each: 1,728 vertices, 3,392 faces.
SMALL_MESH = {"rings": 2, "segs": 53}
SMALL_MESH_VERTICES, SMALL_MESH_FACES = 1728, 3392


def _post(settings, key, files, data, **limits):
    with TestClient(make_app(settings, **limits)) as client:
        return client.post("/v1/jobs", files=files, data=data, headers=key.headers)


def _mesh_form(tmp_path, **mesh):
    return job_files(rigged_glb(tmp_path, "biped", **mesh), "mesh", prompt="a man walking",
                     options=SMALL_OPTIONS, filename="m.glb", content_type="model/gltf-binary")


def test_the_small_mesh_has_the_counts_the_tests_assume(tmp_path):
    from pipeline.io.inputs import load_asset_bytes

    mesh = load_asset_bytes(rigged_glb(tmp_path, "biped", **SMALL_MESH)).mesh
    assert (len(mesh.vertices), len(mesh.faces)) == (SMALL_MESH_VERTICES, SMALL_MESH_FACES)


@pytest.mark.parametrize(("limit", "tight", "loose", "code"), [
    ("max_vertices", SMALL_MESH_VERTICES - 1, SMALL_MESH_VERTICES, "mesh_too_large"),
    ("max_faces", SMALL_MESH_FACES - 1, SMALL_MESH_FACES, "mesh_too_large"),
    ("max_vertices", 100, 300_000, "mesh_too_large"),
])
def test_mesh_limits_refuse_just_above_and_accept_at_the_limit(settings, key, tmp_path, limit,
                                                               tight, loose, code):
    files, data = _mesh_form(tmp_path, **SMALL_MESH)
    refused = _post(settings, key, files, data, **{limit: tight})
    assert refused.status_code == 422, refused.text
    assert (refused.json()["code"], refused.json()["field"]) == (code, "mesh")
    noun = "vertices" if limit == "max_vertices" else "faces"
    assert f"{tight} {noun}" in refused.json()["message"]
    accepted = _post(settings, key, files, data, **{limit: loose})
    assert accepted.status_code == 202, accepted.text


def test_prompt_length_limit_both_ways(settings, key):
    long_prompt = "a dog running " + "very " * 120  # 614 characters, above the default 500
    files, data = job_files(drawing_png(), prompt=long_prompt, options=SMALL_OPTIONS)
    default = _post(settings, key, files, data)
    assert (default.status_code, default.json()["code"]) == (422, "prompt_too_long")
    assert "at most 500" in default.json()["message"]
    raised = _post(settings, key, files, data, max_prompt_chars=len(long_prompt.strip()))
    assert raised.status_code == 202, raised.text
    files, data = job_files(drawing_png(), prompt="a dog running", options=SMALL_OPTIONS)
    lowered = _post(settings, key, files, data, max_prompt_chars=12)
    assert (lowered.status_code, lowered.json()["code"]) == (422, "prompt_too_long")


def test_image_pixel_limit_both_ways(settings, key):
    files, data = job_files(drawing_png(192), options=SMALL_OPTIONS)
    refused = _post(settings, key, files, data, max_image_pixels=192 * 192 - 1)
    assert (refused.status_code, refused.json()["code"], refused.json()["field"]) == \
        (422, "image_too_large", "sketch")
    assert _post(settings, key, files, data, max_image_pixels=192 * 192).status_code == 202


def test_a_mask_is_held_to_the_image_pixel_limit_too(settings, key):
    files, data = job_files(drawing_png(192), options=SMALL_OPTIONS)
    files["mask"] = ("mask.png", drawing_png(200), "image/png")
    refused = _post(settings, key, files, data, max_image_pixels=192 * 192)
    assert (refused.status_code, refused.json()["code"], refused.json()["field"]) == \
        (422, "image_too_large", "mask")
    assert _post(settings, key, files, data, max_image_pixels=200 * 200).status_code == 202


def test_body_and_text_field_limits_both_ways(settings, key):
    files, data = job_files(drawing_png(192), options=SMALL_OPTIONS)
    body_size = len(drawing_png(192)) + len(json.dumps(SMALL_OPTIONS)) + 200
    assert body_size < 64 * 1024
    refused = _post(settings, key, files, data, max_upload_bytes=1024)
    assert (refused.status_code, refused.json()["code"]) == (413, "upload_too_large")
    assert _post(settings, key, files, data, max_upload_bytes=64 * 1024).status_code == 202
    padded = {**data, "options": json.dumps(SMALL_OPTIONS, indent=60)}  # same JSON, wider text
    assert 1024 < len(padded["options"]) < 4096
    refused = _post(settings, key, files, padded, max_text_bytes=1024)
    assert (refused.status_code, refused.json()["code"], refused.json()["field"]) == \
        (422, "invalid_request", "options")
    assert _post(settings, key, files, padded, max_text_bytes=4096).status_code == 202


def test_the_job_carries_the_limits_it_was_accepted_under(settings, key, tmp_path):
    from pipeline.stages import job_limits

    files, data = _mesh_form(tmp_path, **SMALL_MESH)
    response = _post(settings, key, files, data, max_vertices=250_000, max_faces=500_000)
    assert response.status_code == 202, response.text
    job = json.loads((settings.artifact_root / response.json()["id"] / "job.json").read_text())
    limits = job_limits(job)
    assert (limits.max_vertices, limits.max_faces) == (250_000, 500_000)
    assert limits.max_prompt_chars == settings.max_prompt_chars


def test_a_256k_vertex_mesh_is_refused_under_the_default_limits(settings, key, tmp_path):
    files, data = _mesh_form(tmp_path, rings=160, segs=100)  # 256,032 vertices, 512,000 faces
    response = _post(settings, key, files, data)
    assert response.status_code == 422, response.text
    body = response.json()
    assert (body["code"], body["field"]) == ("mesh_too_large", "mesh")
    assert "256032 vertices" in body["message"] and "the limit is 200000 vertices" in body["message"]


def test_settings_read_the_limits_from_the_environment(monkeypatch):
    from api.config import ApiSettings
    from store.settings import Settings

    monkeypatch.setenv("S2M_MAX_VERTICES", "300000")
    monkeypatch.setenv("S2M_MAX_FACES", "600000")
    monkeypatch.setenv("S2M_MAX_PROMPT_CHARS", "80")
    for settings_class in (Settings, ApiSettings):
        limits = settings_class().input_limits()
        assert (limits.max_vertices, limits.max_faces, limits.max_prompt_chars) == (300_000, 600_000, 80)
    monkeypatch.setenv("S2M_MAX_VERTICES", "2")  # below the model's floor of 3
    with pytest.raises(ValueError):
        Settings()
