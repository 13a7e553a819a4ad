"""The web page in a real browser against the real API and a real worker.

One browser session (tests/e2e/web_check.mjs, driven by playwright-core with Debian's Chromium)
uploads an invalid file, then a drawing made here with PIL, follows the job to the end, plays the
result, downloads it, reloads at phone width and reopens the result. The tests below each check
one part of what it observed. Screenshots and the observations land in test-artifacts/web/.
"""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageChops, ImageDraw, ImageFilter

from pipeline.config import AnimateOptions
from tests.e2e.conftest import ARTIFACTS, ROOT

pytestmark = [pytest.mark.browser, pytest.mark.services, pytest.mark.slow]

OPTIONS = {"frames": 12, "optimize": {"iterations": 5}, "render": {"size": 96, "supersample": 1}}
PROMPT = "a person dancing happily"   # a clip whose poses differ clearly (see the viewer test)
BAD_FRAMES = 500   # AnimateOptions allows 8..240
JOB_TIMEOUT_S = 120   # each of the two jobs; about 15 s on an idle 2-core machine
VIEWER_BACKGROUND = (0xEE, 0xF0, 0xF4)   # viewer.js BACKGROUND
BROWSER_TIMEOUT_S = 3 * JOB_TIMEOUT_S + 120
CLIPS = [{"name": "idle", "prompt": "standing idle"}, {"name": "walk", "prompt": "walks forward"},
         {"name": "jump", "prompt": "jumps up"}]


def make_drawing(path: Path) -> Path:
    """A closed ink outline of a standing person on off-white paper (never a filled silhouette)."""
    size = 384
    body = Image.new("L", (size, size), 0)
    pen = ImageDraw.Draw(body)
    pen.ellipse((162, 40, 222, 100), fill=255)                  # head
    pen.rounded_rectangle((157, 100, 227, 220), 24, fill=255)    # torso
    for top, bottom in ((165, 125), (219, 259)):                 # arms
        pen.line((top, 115, bottom, 200), fill=255, width=22, joint="curve")
    for top, bottom in ((175, 160), (209, 224)):                 # legs
        pen.line((top, 210, bottom, 340), fill=255, width=26, joint="curve")
    outline = ImageChops.subtract(body.filter(ImageFilter.MaxFilter(7)), body.filter(ImageFilter.MinFilter(3)))
    paper = Image.new("RGB", (size, size), (246, 244, 238))
    paper.paste((30, 30, 36), (0, 0), outline)
    paper.save(path)
    return path


def glb_json(data: bytes) -> dict:
    """The JSON chunk of a GLB (header: magic, version, length; then chunk length and type)."""
    magic, _, _ = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF"
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + length])


def viewer_coverage(path: Path) -> float:
    """Fraction of a viewer screenshot that is neither the background nor the ground grid."""
    with Image.open(path) as shot:
        pixels = np.asarray(shot.convert("RGB"), dtype=np.int32)
    background = np.array(VIEWER_BACKGROUND)
    # The grid lines are light grey, close to the background; the character is far from both.
    distance = np.abs(pixels - background).sum(axis=2)
    return float((distance > 90).mean())


@pytest.fixture(scope="module")
def session(live_service, web_toolchain, tmp_path_factory) -> dict:
    """Run the browser session once; returns what it observed plus the API's view of the job."""
    work = tmp_path_factory.mktemp("web-inputs")
    drawing = make_drawing(work / "person.png")
    invalid = work / "not-a-drawing.png"
    invalid.write_text("this is a text file with a picture's name\n")

    # What the API itself answers for the invalid upload: the page must show exactly this.
    with live_service.client() as client:
        with invalid.open("rb") as handle:
            rejected = client.post("/v1/jobs", files={"sketch": (invalid.name, handle, "image/png")},
                                   data={"prompt": PROMPT})
        out_of_range = client.post("/v1/jobs", files={"sketch": (drawing.name, drawing.read_bytes(), "image/png")},
                                   data={"prompt": PROMPT, "options": json.dumps({"frames": BAD_FRAMES})})
    assert 400 <= rejected.status_code < 500, rejected.text
    assert out_of_range.status_code == 422, out_of_range.text
    expected_error = rejected.json()

    config = {
        "baseUrl": live_service.base_url + "/", "apiKey": live_service.api_key,
        "drawing": str(drawing), "invalidUpload": str(invalid), "prompt": PROMPT,
        "options": {"frames": OPTIONS["frames"], "iterations": OPTIONS["optimize"]["iterations"],
                    "renderSize": OPTIONS["render"]["size"],
                    "supersample": OPTIONS["render"]["supersample"]},
        "badFrames": BAD_FRAMES, "outDir": str(ARTIFACTS), "jobTimeoutMs": JOB_TIMEOUT_S * 1000,
        "chromium": str(web_toolchain), "clips": CLIPS,
    }
    for old in ARTIFACTS.glob("*.png"):
        old.unlink()
    try:
        proc = subprocess.run(["node", str(ROOT / "tests" / "e2e" / "web_check.mjs")], cwd=ROOT,
                              env={**live_service.env, "WEB_CHECK_CONFIG": json.dumps(config)},
                              capture_output=True, text=True, timeout=BROWSER_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        progress = (exc.stderr or b"").decode(errors="replace")[-3000:]   # bytes even with text=True
        pytest.fail(f"the browser session ran past {BROWSER_TIMEOUT_S} s:\n{progress}\n"
                    f"{live_service.diagnostics()}")
    lines = proc.stdout.strip().splitlines()
    assert proc.returncode == 0 and lines, f"web_check failed:\n{proc.stderr[-4000:]}"
    observed = json.loads(lines[-1])
    (ARTIFACTS / "observed.json").write_text(json.dumps(observed, indent=2))
    assert "fatal" not in observed, f"{observed['fatal']}\n{proc.stderr[-3000:]}\n{live_service.diagnostics()}"

    job = artifacts = None
    if observed.get("job"):
        with live_service.client() as client:
            job = client.get(f"/v1/jobs/{observed['job']['id']}").json()
            if job["status"] == "succeeded":
                artifacts = {name: client.get(f"/v1/jobs/{job['id']}/artifacts/{name}").content
                             for name in ("animation.glb", "preview.mp4", "report.json")}
    clip_glb = None
    if observed.get("clipJob"):
        with live_service.client() as client:
            clip_glb = client.get(f"/v1/jobs/{observed['clipJob']['id']}/artifacts/animation.glb").content
    mesh_job = None
    if observed.get("meshJob"):
        with live_service.client() as client:
            mesh_job = client.get(f"/v1/jobs/{observed['meshJob']['id']}").json()
    return {"observed": observed, "expected_error": expected_error, "mesh_job": mesh_job, "clip_glb": clip_glb,
            "expected_option_error": out_of_range.json(),
            "rejected_status": rejected.status_code, "job": job, "artifacts": artifacts,
            "diagnostics": live_service.diagnostics, "client": live_service.client}


def _succeeded(session: dict) -> dict:
    job = session["job"]
    assert job is not None, "no job was created from the page"
    assert job["status"] == "succeeded", (
        f"job {job['id']} ended {job['status']}: {job.get('error')}\n{session['diagnostics']()}")
    return job


def test_a_crop_drawn_on_the_preview_reaches_the_job(session):
    import re

    crop = session["observed"]["crop"]
    assert not crop["boxHidden"] and not crop["clearHidden"]
    found = re.search(r"(\d+) × (\d+) px at \((\d+), (\d+)\)", crop["note"])
    assert found, crop["note"]
    w, h, x, y = map(int, found.groups())
    # Dragged from 5 % to 95 % of the 384 px drawing.
    assert abs(x - 19) <= 3 and abs(y - 19) <= 3 and abs(w - 346) <= 4 and abs(h - 346) <= 4
    job = _succeeded(session)
    with session["client"]() as client:
        init = client.get(f"/v1/jobs/{job['id']}/artifacts/init.json").json()
    assert init["photo"]["crop"] == [x, y, w, h]


def test_invalid_upload_shows_the_api_message_next_to_its_field(session):
    expected, seen = session["expected_error"], session["observed"]["invalid"]
    assert expected["field"] == "sketch"
    assert seen["uploadError"] == expected["message"]
    assert seen["uploadErrorCode"] == expected["code"]
    assert seen["formError"] == ""
    assert seen["ariaInvalid"] == "true" and seen["focused"] == "upload"
    assert seen["jobCards"] == 0   # the rejected upload created no job


def test_option_out_of_range_shows_the_api_message_next_to_its_input(session):
    expected, seen = session["expected_option_error"], session["observed"]["invalidOption"]
    assert expected["field"] == "options.frames"
    assert seen["framesError"] == expected["message"]
    assert seen["framesErrorCode"] == expected["code"] == "invalid_options"
    assert seen["formError"] == ""
    assert seen["ariaInvalid"] == "true" and seen["focused"] == "opt-frames"
    assert seen["jobCards"] == 0


def test_cancel_from_the_job_card(session):
    _succeeded(session)
    canceled = session["observed"]["canceled"]
    assert canceled["status"] == "canceled" and canceled["badge"] == "canceled"
    assert canceled["cancelHidden"] is True and canceled["openHidden"] is True
    assert canceled["announced"].endswith("canceled.")
    with session["client"]() as client:
        assert client.get(f"/v1/jobs/{canceled['id']}").json()["status"] == "canceled"


def test_progress_arrives_over_server_sent_events(session):
    job = _succeeded(session)
    seen = session["observed"]["job"]
    assert seen["id"] == job["id"]
    assert "sse" in seen["transports"]
    assert seen["statuses"][-1] == "succeeded"
    # The card went through the stages in order (a fast stage may pass between two looks).
    order = ["init", "optimize", "secondary", "render"]
    indices = [order.index(stage) for stage in seen["stages"]]
    assert indices == sorted(indices) and indices[-1] == 3
    assert len(seen["messages"]) >= 3


def test_viewer_plays_the_animated_glb(session):
    job = _succeeded(session)
    viewer = session["observed"]["viewer"]
    assert viewer["state"] == "ready" and viewer["jobId"] == job["id"]
    gltf = glb_json(session["artifacts"]["animation.glb"])
    joints = len(gltf["skins"][0]["joints"])
    assert int(viewer["jointCount"]) == joints > 0
    fps = AnimateOptions.parse(job["options"]).fps
    assert float(viewer["animationDuration"]) == pytest.approx((OPTIONS["frames"] - 1) / fps, abs=1e-3)
    assert int(viewer["clipCount"]) == 1
    assert viewer_coverage(ARTIFACTS / "viewer.png") > 0.03   # the character is drawn, not a blank canvas
    # Scrubbing a quarter into the clip (a wave's peak: cyclic clips hold whole cycles) pauses
    # there, and the skinned mesh has moved away from the first pose.
    scrubbed = session["observed"]["scrubbed"]
    assert scrubbed["pressed"] == "false"
    assert float(scrubbed["clock"].split("/")[0]) == pytest.approx(float(viewer["animationDuration"]) / 4, abs=0.011)
    with Image.open(ARTIFACTS / "viewer-start.png") as a, Image.open(ARTIFACTS / "viewer-quarter.png") as b:
        moved = np.abs(np.asarray(a.convert("L"), np.int32) - np.asarray(b.convert("L"), np.int32)) > 40
    print(f"pixels moved between the two poses: {moved.mean():.4%}")
    assert moved.mean() > 0.001
    play = session["observed"]["playPause"]
    assert play["pressed"] == "false" and play["a"] == play["b"]          # paused: the clock stands
    assert play["resumedPressed"] == "true" and play["c"] != play["b"]    # Enter resumes


def test_preview_video_plays(session):
    _succeeded(session)
    video = session["observed"]["video"]
    assert video["readyState"] >= 2 and video["error"] is None
    assert video["width"] > 0 and video["height"] > 0
    fps = AnimateOptions.parse(OPTIONS).fps
    assert video["duration"] == pytest.approx(OPTIONS["frames"] / fps, abs=0.15)


def test_downloads_are_the_artifacts(session):
    job = _succeeded(session)
    downloads = session["observed"]["downloads"]
    for link, name in (("download-glb", "animation.glb"), ("download-mp4", "preview.mp4"),
                       ("download-report", "report.json")):
        assert downloads[link]["download"] == name
        assert downloads[link]["size"] == len(session["artifacts"][name]) > 0
        assert downloads[link]["disabled"] is None
    sizes = {a["name"]: a["size"] for a in job["artifacts"]}
    for link, name in (("download-gif", "preview.gif"), ("download-sprites", "sprites.png"),
                       ("download-sprites-json", "sprites.json"), ("download-webm", "preview.webm")):
        assert downloads[link]["download"] == name
        assert downloads[link]["size"] == sizes[name] > 0 and downloads[link]["disabled"] is None


def test_the_animation_picker_plays_each_clip(session):
    """A 3-clip job (idle, walk, jump) sent through the API: the page lists its animations and
    three.js plays each one, with the skinned mesh moving within each clip."""
    seen = session["observed"].get("clipJob")
    assert seen is not None, session["observed"].get("fatal")
    gltf = glb_json(session["clip_glb"])
    names = [a["name"] for a in gltf["animations"]]
    assert names == ["idle", "walk", "jump"]
    assert seen["picker"] == {"hidden": False, "options": names}
    fps = AnimateOptions().fps
    for name, clip in zip(names, seen["clips"]):
        assert clip["activeClip"] == name and clip["clipCount"] == "3"
        assert float(clip["animationDuration"]) == pytest.approx((OPTIONS["frames"] - 1) / fps, abs=1e-3)
        start, middle = (np.asarray(Image.open(p).convert("L"), np.int32) for p in clip["shots"])
        moved = (np.abs(start - middle) > 40).mean()
        print(f"{name}: pixels moved between t = 0 and the middle: {moved:.4%}")
        assert moved > 0.001, name


def test_key_is_kept_and_layout_fits_phone_and_desktop(session):
    _succeeded(session)
    observed = session["observed"]
    assert observed["afterReload"]["keyKept"] is True
    assert observed["afterReload"]["jobCards"] >= 1
    assert observed["phone"]["scrollWidth"] <= observed["phone"]["clientWidth"]   # no sideways scroll
    assert observed["phone"]["jointCount"] == observed["viewer"]["jointCount"]
    for name, width in (("desktop.png", 1280), ("phone.png", 390)):
        with Image.open(ARTIFACTS / name) as shot:
            assert shot.width == width
    assert (ARTIFACTS / "phone-result.png").stat().st_size > 0


def test_keyboard_reaches_every_control(session):
    _succeeded(session)
    order = session["observed"]["tabOrder"]
    for control in ("api-key", "key-save", "upload", "prompt", "submit", "play-toggle", "scrub",
                    "reset-view", "download-glb", "download-mp4", "download-report"):
        assert control in order, f"{control} is not reachable with Tab: {order}"
    assert order.index("upload") < order.index("prompt") < order.index("submit")


def test_rigged_glb_upload_follows_progress_by_polling(session):
    """The second job uploads the first job's GLB while the test blocks every event stream."""
    _succeeded(session)
    observed = session["observed"]
    preview = observed["meshPreview"]
    assert preview["visible"] is True and preview["maskHidden"] is True
    assert "downloaded-animation.glb" in preview["name"] and "no preview" not in preview["name"]
    mesh_job = session["mesh_job"]
    assert mesh_job is not None and mesh_job["input_kind"] == "mesh"
    assert mesh_job["status"] == "succeeded", f"{mesh_job.get('error')}\n{session['diagnostics']()}"
    seen = observed["meshJob"]
    assert seen["id"] == mesh_job["id"] and seen["statuses"][-1] == "succeeded"
    assert seen["transports"] == ["polling"]
    viewer = seen["viewer"]
    assert viewer["state"] == "ready" and viewer["jobId"] == mesh_job["id"]
    # The imported rig keeps its skeleton: the same joints as the GLB it came from.
    assert viewer["jointCount"] == observed["viewer"]["jointCount"]
    fps = AnimateOptions.parse(mesh_job["options"]).fps
    assert float(viewer["animationDuration"]) == pytest.approx((OPTIONS["frames"] - 1) / fps, abs=1e-3)


def test_no_console_errors(session):
    observed = session["observed"]
    assert observed["bootErrorVisible"] is False   # every module (three.js included) loaded
    assert observed["pageErrors"] == []
    # Chromium itself logs every non-2xx response and every aborted request: the two rejected
    # submissions and the event streams the test blocked are expected, nothing else.
    rejected = [f"the server responded with a status of {status}" for status in (session["rejected_status"], 422)]

    def expected(message: dict) -> bool:
        if message["url"].endswith("/v1/jobs") and any(text in message["text"] for text in rejected):
            return True
        return "net::ERR_FAILED" in message["text"] and message["url"].endswith("/events")

    errors = [m for m in observed["console"] if m["type"] == "error" and not expected(m)]
    assert errors == []
    assert sum(m["url"].endswith("/v1/jobs") for m in observed["console"] if m["type"] == "error") == 2
