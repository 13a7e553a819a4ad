"""Jobs of several clips through POST /v1/jobs: accepted as `clips` or `options.clips`, stored in
the job body and job.json, and every bad clip list refused with a typed 422."""

from __future__ import annotations

import json

import pytest

from tests.api.conftest import SMALL_OPTIONS, drawing_png

CLIPS = [{"name": "idle", "prompt": "standing idle"},
         {"name": "walk", "prompt": "walks forward", "frames": 16, "root_motion": "in_place"},
         {"name": "jump", "prompt": "jumps up", "fps": 30}]


def _post(client, key, data):
    files = {"sketch": ("drawing.png", drawing_png(), "image/png")}
    return client.post("/v1/jobs", files=files, data=data, headers=key.headers)


def test_clips_field_makes_one_job_of_three_clips(client, key, settings):
    response = _post(client, key, {"clips": json.dumps(CLIPS), "options": json.dumps(SMALL_OPTIONS)})
    assert response.status_code == 202, response.text
    body = response.json()
    assert [c["name"] for c in body["clips"]] == ["idle", "walk", "jump"]
    frames = SMALL_OPTIONS["frames"]
    assert [(c["frames"], c["fps"], c["root_motion"]) for c in body["clips"]] == [
        (frames, 24, "travel"), (16, 24, "in_place"), (frames, 30, "travel")]
    assert body["prompt"] == "standing idle"                         # the first clip's
    assert [c["name"] for c in body["options"]["clips"]] == ["idle", "walk", "jump"]
    job = json.loads((settings.artifact_root / body["id"] / "job.json").read_text())
    assert [c["name"] for c in job["clips"]] == ["idle", "walk", "jump"] and job["clips"][1]["frames"] == 16
    # The same clips inside the options are the same request.
    again = _post(client, key, {"options": json.dumps({**SMALL_OPTIONS, "clips": CLIPS})})
    assert again.status_code == 202 and again.json()["clips"] == body["clips"]


def test_a_single_prompt_is_one_clip(client, key):
    response = _post(client, key, {"prompt": "a dog running", "options": json.dumps(SMALL_OPTIONS)})
    assert response.status_code == 202, response.text
    (clip,) = response.json()["clips"]
    assert (clip["name"], clip["prompt"], clip["frames"]) == ("animation", "a dog running",
                                                               SMALL_OPTIONS["frames"])


@pytest.mark.parametrize("data, code, field", [
    ({"clips": json.dumps([{"name": "a", "prompt": "walks"}] * 2)}, "duplicate_clip_name", "clips[1].name"),
    ({"clips": json.dumps([{"name": f"c{i}", "prompt": "walks"} for i in range(11)])}, "too_many_clips",
     "clips"),
    ({"clips": "[]"}, "too_many_clips", "clips"),
    ({"clips": json.dumps([{"name": "", "prompt": "walks"}])}, "invalid_clip", "clips[0].name"),
    ({"clips": json.dumps([{"name": "n" * 65, "prompt": "walks"}])}, "invalid_clip", "clips[0].name"),
    ({"clips": json.dumps([{"name": "a", "prompt": "walks", "frames": 5}])}, "invalid_clip", "clips[0].frames"),
    ({"clips": json.dumps([{"name": "a", "prompt": "walks", "fps": 500}])}, "invalid_clip", "clips[0].fps"),
    ({"clips": json.dumps([{"name": "a", "prompt": ""}])}, "prompt_empty", "clips[0].prompt"),
    # a motion capture clip needs the `motion` upload (tests/api/test_motion_upload.py)
    ({"clips": json.dumps([{"name": "a", "prompt": "walks", "source": "bvh"}])}, "invalid_clip",
     "clips[0].source"),
    ({"clips": "not json"}, "invalid_clip", "clips"),
    ({"clips": json.dumps([{"name": "a", "prompt": "walks"}]), "prompt": "runs"}, "invalid_request", "prompt"),
    ({"clips": json.dumps([{"name": "a", "prompt": "walks"}]),
      "options": json.dumps({"clips": [{"name": "b", "prompt": "runs"}]})}, "invalid_request", "clips"),
    ({"options": json.dumps({"clips": [{"name": "a", "prompt": "w"}, {"name": "A", "prompt": "r"}]})},
     "duplicate_clip_name", "clips[1].name"),
])
def test_bad_clips_are_refused_with_a_typed_code(client, key, data, code, field):
    response = _post(client, key, data)
    assert response.status_code == 422, response.text
    body = response.json()
    assert (body["code"], body["field"]) == (code, field), body
    assert body["message"] and "Traceback" not in body["message"]


def test_the_cost_limit_counts_every_clip(client, key):
    # One clip of 240 frames × 1000 iterations is about 100 s of worker time, under the 600 s
    # default limit; ten such clips are not.
    heavy = {"frames": 240, "optimize": {"iterations": 1000}, "render": {"size": 64, "supersample": 1}}
    one = _post(client, key, {"prompt": "walks", "options": json.dumps(heavy)})
    assert one.status_code == 202, one.text
    ten = _post(client, key, {"clips": json.dumps([{"name": f"c{i}", "prompt": "walks"} for i in range(10)]),
                              "options": json.dumps(heavy)})
    assert ten.status_code == 422 and ten.json()["code"] == "job_too_costly"
