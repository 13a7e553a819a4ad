"""POST /v1/jobs with a `motion` upload (BVH): accepted without a prompt, recorded in job.json,
frames taken from the clip, and bad clips refused with typed 4xx answers before any job exists."""

from __future__ import annotations

import json

import pytest

from tests.api.conftest import drawing_png
from tools.synthetic_bvh import mixamo_walk

SMALL = {"optimize": {"iterations": 3}, "render": {"size": 64, "supersample": 1}}


def _post(client, key, motion: bytes, prompt: str | None = None, options: dict | None = None):
    files = {"sketch": ("drawing.png", drawing_png(), "image/png"),
             "motion": ("walk.bvh", motion, "application/octet-stream")}
    data = {"options": json.dumps(SMALL if options is None else options)}
    if prompt is not None:
        data["prompt"] = prompt
    return client.post("/v1/jobs", files=files, data=data, headers=key.headers)


def test_a_motion_upload_needs_no_prompt(client, key, settings):
    response = _post(client, key, mixamo_walk().encode())
    assert response.status_code == 202, response.text
    body = response.json()
    assert body["prompt"] == "" and body["options"]["frames"] == 49   # 2 s at 24 fps
    job = json.loads((settings.artifact_root / body["id"] / "job.json").read_text())
    assert job["motion"] == "motion.bvh" and len(job["motion_sha256"]) == 64
    assert (settings.artifact_root / body["id"] / "input" / "motion.bvh").read_text() == mixamo_walk()


def test_explicit_frames_win_over_the_clip(client, key):
    response = _post(client, key, mixamo_walk().encode(), prompt="a kid walking",
                     options={**SMALL, "frames": 16})
    assert response.status_code == 202, response.text
    assert response.json()["options"]["frames"] == 16 and response.json()["prompt"] == "a kid walking"


@pytest.mark.parametrize("motion, status, code", [
    (mixamo_walk().encode()[:-40], 422, "invalid_motion"),
    (mixamo_walk().replace("Frames: 61", "Frames: 1000000").encode(), 422, "motion_too_large"),
    (mixamo_walk().replace("Zrotation", "Qrotation", 1).encode(), 422, "invalid_motion"),
    (drawing_png(), 415, "unsupported_media_type"),
])
def test_bad_clips_are_refused(client, key, settings, motion, status, code):
    before = set(settings.artifact_root.iterdir()) if settings.artifact_root.exists() else set()
    response = _post(client, key, motion)
    assert response.status_code == status, response.text
    assert response.json()["code"] == code and response.json()["field"] == "motion"
    after = set(settings.artifact_root.iterdir()) if settings.artifact_root.exists() else set()
    assert after == before


def test_an_unexpected_reader_failure_is_a_422_on_the_motion_field(tmp_path, monkeypatch):
    from api.submit import CheckedUpload, check_contents  # noqa: PLC0415
    from api.uploads import UploadedFile  # noqa: PLC0415
    from pipeline.config import AnimateOptions  # noqa: PLC0415
    from pipeline.errors import InputError  # noqa: PLC0415
    from pipeline.io import inputs  # noqa: PLC0415
    from pipeline.io.limits import InputLimits  # noqa: PLC0415

    def broken(path, limits=None):
        raise IndexError("a bug in a parser")

    monkeypatch.setattr(inputs, "check_upload", lambda *a, **k: None)
    monkeypatch.setattr(inputs, "load_motion", broken)
    path = tmp_path / "walk.bvh"
    path.write_text(mixamo_walk())
    upload = UploadedFile("sketch", "a.png", path, 1, "x", b"", "png")
    motion = UploadedFile("motion", "walk.bvh", path, path.stat().st_size, "y", b"", "bvh")
    with pytest.raises(InputError) as err:
        check_contents(CheckedUpload("sketch", upload, None, "", AnimateOptions(), {}, InputLimits(),
                                     motion=motion))
    assert (err.value.code, err.value.field) == ("invalid_motion", "motion")


def _post_clips(client, key, clips, motion: bytes | None):
    files = {"sketch": ("drawing.png", drawing_png(), "image/png")}
    if motion is not None:
        files["motion"] = ("walk.bvh", motion, "application/octet-stream")
    data = {"options": json.dumps(SMALL), "clips": json.dumps(clips)}
    return client.post("/v1/jobs", files=files, data=data, headers=key.headers)


def test_a_clip_may_be_made_from_the_motion_upload(client, key, settings):
    response = _post_clips(client, key, [{"name": "idle", "prompt": "standing still"},
                                         {"name": "walk", "source": "bvh"}], mixamo_walk().encode())
    assert response.status_code == 202, response.text
    job = json.loads((settings.artifact_root / response.json()["id"] / "job.json").read_text())
    assert [(c["name"], c["source"], c["motion"], c["frames"]) for c in job["clips"]] == [
        ("idle", "prompt", None, None), ("walk", "bvh", "input/motion.bvh", 49)]
    assert job["clip_motion_sha256"]["input/motion.bvh"] == job["motion_sha256"]


@pytest.mark.parametrize("clips, motion, field", [
    ([{"name": "walk", "source": "bvh"}], False, "clips[0].source"),
    ([{"name": "a", "source": "bvh"}, {"name": "b", "source": "bvh"}], True, "clips[1].source"),
    ([{"name": "walk", "source": "bvh", "motion": "../../etc/passwd"}], True, "clips[0].motion"),
    ([{"name": "walk", "source": "video"}], True, "clips[0].source"),
    ([{"name": "idle", "prompt": "standing still"}], True, "clips"),
])
def test_clip_sources_are_checked(client, key, clips, motion, field):
    response = _post_clips(client, key, clips, mixamo_walk().encode() if motion else None)
    assert response.status_code == 422, response.text
    assert response.json()["field"] == field
