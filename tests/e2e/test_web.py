"""The web page in a real browser against the real API and a real worker.

One browser session (tests/e2e/web_check.mjs, driven by playwright-core with Debian's Chromium)
looks at the first visit (the example results), tries a wrong key, files the page refuses (PDF,
text, too large) and the API refuses, then animates a drawing made here with PIL, follows the job
to the end, plays the result with the viewer's controls, downloads it, animates a prompt nobody
can read, reopens the job's URL after a reload at phone width, uploads the result's GLB (a jump),
queues, cancels, retries and removes jobs, plays the clips of a 3-clip job, then of a 3-clip job
made from an uploaded rigged GLB of a dog. The tests below each check one part of what it
observed. Screenshots and the observations land in test-artifacts/web/.
"""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image, ImageChops, ImageDraw, ImageFilter

from pipeline.config import AnimateOptions
from pipeline.io.gltf_export import export_glb
from tests.e2e.conftest import ARTIFACTS, ROOT
from tools.synthetic import make_rig

pytestmark = [pytest.mark.browser, pytest.mark.services, pytest.mark.slow]

OPTIONS = {"frames": 12, "optimize": {"iterations": 5}, "render": {"size": 96, "supersample": 1}}
PROMPT = "a person dancing happily"   # a clip whose poses differ clearly (see the viewer test)
MISREAD_PROMPT = "zorbly quimp"        # no word any rule reads
SLUG = "person-dancing-happily"        # the downloads' names
BAD_FRAMES = 500   # AnimateOptions allows 8..240
JOB_TIMEOUT_S = 120   # each of the three jobs; about 15 s on an idle 2-core machine
VIEWER_BACKGROUND = (0xEE, 0xF0, 0xF4)   # viewer.js BACKGROUND
BROWSER_TIMEOUT_S = 5 * JOB_TIMEOUT_S + 150
CLIPS = [{"name": "idle", "prompt": "standing idle"}, {"name": "walk", "prompt": "walks forward"},
         {"name": "jump", "prompt": "jumps up"}]   # a job of a drawing sent through the API, then one
                                                   # of the rigged dog uploaded on the page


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
    dog = work / "rigged-dog.glb"
    export_glb(make_rig("quadruped"), dog)

    # What the API itself answers for the invalid upload: the page must show exactly this.
    with live_service.client() as client:
        with invalid.open("rb") as handle:
            rejected = client.post("/v1/jobs", files={"sketch": (invalid.name, handle, "image/png")},
                                   data={"prompt": PROMPT})
        out_of_range = client.post("/v1/jobs", files={"sketch": (drawing.name, drawing.read_bytes(), "image/png")},
                                   data={"prompt": PROMPT, "options": json.dumps({"frames": BAD_FRAMES})})
    limits = httpx.get(live_service.base_url + "/limits").json()["limits"]
    assert 400 <= rejected.status_code < 500, rejected.text
    assert out_of_range.status_code == 422, out_of_range.text
    expected_error = rejected.json()

    config = {
        "baseUrl": live_service.base_url + "/", "apiKey": live_service.api_key,
        "drawing": str(drawing), "invalidUpload": str(invalid), "prompt": PROMPT,
        "misreadPrompt": MISREAD_PROMPT, "maxUploadBytes": limits["max_upload_bytes"],
        "options": {"frames": OPTIONS["frames"], "iterations": OPTIONS["optimize"]["iterations"],
                    "renderSize": OPTIONS["render"]["size"],
                    "supersample": OPTIONS["render"]["supersample"]},
        "badFrames": BAD_FRAMES, "outDir": str(ARTIFACTS), "jobTimeoutMs": JOB_TIMEOUT_S * 1000,
        "chromium": str(web_toolchain), "clips": CLIPS, "meshClips": {"glb": str(dog), "clips": CLIPS},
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
    mesh_job = misread_job = review_job = clip_glb = mesh_clip_job = mesh_clip_glb = None
    with live_service.client() as client:
        if observed.get("clipJob", {}).get("status") == "succeeded":
            clip_glb = client.get(f"/v1/jobs/{observed['clipJob']['id']}/artifacts/animation.glb").content
        if observed.get("meshClipJob"):
            mesh_clip_job = client.get(f"/v1/jobs/{observed['meshClipJob']['id']}").json()
            if mesh_clip_job["status"] == "succeeded":
                mesh_clip_glb = client.get(f"/v1/jobs/{mesh_clip_job['id']}/artifacts/animation.glb").content
        if observed.get("meshJob"):
            mesh_job = client.get(f"/v1/jobs/{observed['meshJob']['id']}").json()
        if observed.get("misreadJob"):
            misread_job = client.get(f"/v1/jobs/{observed['misreadJob']['id']}").json()
        if observed.get("review", {}).get("job"):
            review_job = client.get(f"/v1/jobs/{observed['review']['job']['id']}").json()
    return {"observed": observed, "expected_error": expected_error, "mesh_job": mesh_job, "clip_glb": clip_glb,
            "mesh_clip_job": mesh_clip_job, "mesh_clip_glb": mesh_clip_glb,
            "misread_job": misread_job, "review_job": review_job, "limits": limits, "drawing": drawing,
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
    assert canceled["retryHidden"] is False and canceled["removeHidden"] is False
    assert canceled["announced"].endswith("canceled.")   # the API's view: the retry test


def test_a_second_job_waits_queued_and_its_card_comes_into_view_on_a_phone(session):
    _succeeded(session)
    queued = session["observed"]["queued"]
    cards = [queued["first"], queued["second"]]
    # One worker: at most one of the two jobs is running. Usually the second waits; when the
    # first job's rig stage ends before the look, the worker takes the second job's rig stage
    # next and the first waits between stages (queued too, in the API's truthful status).
    assert sum(card["status"] == "running" for card in cards) <= 1, cards
    waiting = [card for card in cards if card["status"] == "queued"]
    assert waiting, cards
    for card in waiting:
        assert card["badge"] == "queued" and card["message"].startswith("Waiting for a worker"), card
    assert queued["inView"] is True


def test_a_canceled_job_is_retried_with_its_input_and_removed(session):
    _succeeded(session)
    observed = session["observed"]
    retried, removed = observed["retried"], observed["removed"]
    with session["client"]() as client:
        again = client.get(f"/v1/jobs/{retried['id']}").json()
        upload = client.get(f"/v1/jobs/{retried['id']}/input").content
        # Removed jobs are gone from the service, not only from the page.
        assert [client.get(f"/v1/jobs/{job_id}").status_code for job_id in removed] == [404, 404]
    # The retry sent the same drawing, prompt and options again.
    assert upload == session["drawing"].read_bytes()
    assert again["prompt"] == PROMPT and again["input_kind"] == "sketch"
    assert again["options"]["frames"] == OPTIONS["frames"]
    assert again["options"]["optimize"]["iterations"] == retried["iterations"]  # the flow's own
    assert retried["from"] in removed
    assert set(removed).isdisjoint(observed["afterRemove"]) and retried["id"] in observed["afterRemove"]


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


def test_downloads_are_every_artifact_named_after_the_prompt(session):
    job = _succeeded(session)
    downloads = session["observed"]["downloads"]
    names = {a["name"] for a in job["artifacts"]}
    offered = {d["artifact"] for d in downloads.values()}
    # Every artifact a person may want that this job has, and only those.
    wanted = {"animation.glb", "preview.mp4", "preview.gif", "preview.webm", "sprites.png", "sprites.json",
              "animation.bvh", "rig.glb", "report.json"}
    assert offered == wanted & names and {"animation.glb", "preview.mp4", "report.json"} <= offered
    expected_names = {"animation.glb": f"{SLUG}.glb", "preview.mp4": f"{SLUG}.mp4",
                      "report.json": f"{SLUG}-report.json", "rig.glb": f"{SLUG}-rig.glb",
                      "preview.gif": f"{SLUG}.gif", "sprites.png": f"{SLUG}-sprites.png",
                      "sprites.json": f"{SLUG}-sprites.json", "animation.bvh": f"{SLUG}.bvh",
                      "preview.webm": f"{SLUG}.webm"}
    sizes = {a["name"]: a["size"] for a in job["artifacts"]}
    for link in downloads.values():
        assert link["download"] == expected_names[link["artifact"]]
        if link["fetched"] == "true":   # fetched already: the bytes are the artifact's
            assert link["size"] == sizes[link["artifact"]] > 0
    for link, name in (("download-glb", "animation.glb"), ("download-mp4", "preview.mp4"),
                       ("download-report", "report.json")):
        assert downloads[link]["fetched"] == "true"
        assert downloads[link]["size"] == len(session["artifacts"][name])
    lazy = session["observed"]["lazyDownload"]   # rig.glb at least is fetched on the first press
    artifact = downloads[lazy["id"]]["artifact"]
    assert lazy["suggested"] == expected_names[artifact] and lazy["size"] == sizes[artifact]


def test_the_job_url_reopens_the_result_after_a_reload(session):
    job = _succeeded(session)
    observed = session["observed"]
    assert observed["hash"] == f"#/jobs/{job['id']}" == observed["resultLink"]
    reload = observed["afterReload"]
    assert reload["hash"] == f"#/jobs/{job['id']}" and reload["openedJob"] == job["id"]
    assert observed["phone"]["jointCount"] == observed["viewer"]["jointCount"]


def test_job_cards_keep_thumbnails_and_stage_times_after_a_reload(session):
    job = _succeeded(session)
    reload = session["observed"]["afterReload"]
    # The drawing itself, as its small copy (a 384 px drawing: its long side made 160 px).
    assert reload["thumb"]["hidden"] is False and reload["thumb"]["width"] == 160
    assert reload["thumb"]["source"] == f"/v1/jobs/{job['id']}/artifacts/input_thumbnail.png"
    import re

    times = dict(reload["stageTimes"])
    assert set(times) == set(job["timings"])
    for stage, text in times.items():
        found = re.fullmatch(r"(\d+\.\d) s", text)
        assert found, (stage, text)
        assert float(found.group(1)) == pytest.approx(job["timings"][stage], abs=0.051)


def test_key_is_kept_and_layout_fits_phone_and_desktop(session):
    _succeeded(session)
    observed = session["observed"]
    assert observed["afterReload"]["keyKept"] is True
    assert observed["afterReload"]["jobCards"] >= 1
    assert observed["phone"]["scrollWidth"] <= observed["phone"]["clientWidth"]   # no sideways scroll
    for name, width in (("desktop.png", 1280), ("phone.png", 390), ("first-visit-desktop.png", 1280),
                        ("first-visit-phone.png", 390)):
        with Image.open(ARTIFACTS / name) as shot:
            assert shot.width == width
    assert (ARTIFACTS / "phone-result.png").stat().st_size > 0


def test_first_visit_says_what_you_get_and_plays_three_examples(session):
    from tools.make_web_examples import EXAMPLES

    first = session["observed"]["firstVisit"]
    assert first["welcomeVisible"] is True
    assert "animated 3D model" in first["text"] and "about ten seconds" in first["text"]
    assert [e["name"] for e in first["examples"]] == [name for name, _, _ in EXAMPLES]
    assert [e["prompt"] for e in first["examples"]] == [f"“{prompt}”" for _, _, prompt in EXAMPLES]
    assert all(e["state"] == "ready" and e["clipCount"] == "1" for e in first["examples"])
    # They play: every clock moved on, and the running dog moved on screen (the characters are
    # light on a light background, hence the low threshold).
    assert all(b != a for a, b in zip(first["timesA"], first["timesB"])), (first["timesA"], first["timesB"])
    with Image.open(ARTIFACTS / "example-a.png") as a, Image.open(ARTIFACTS / "example-b.png") as b:
        moved = np.abs(np.asarray(a.convert("L"), np.int32) - np.asarray(b.convert("L"), np.int32)) > 12
    assert moved.mean() > 0.0005
    assert first["usedPrompt"] == EXAMPLES[1][2]
    assert first["phoneScroll"][0] <= first["phoneScroll"][1]
    # The defaults shown are the service's, not literals of the page.
    assert first["iterationsPlaceholder"] == str(AnimateOptions().optimize.iterations)
    assert first["uploadLimit"] == ", up to 25 MB"
    assert "sketch2motion" not in first["keyHint"] and "key you were given" in first["keyHint"]


def test_a_wrong_key_is_not_saved(session):
    wrong, right = session["observed"]["wrongKey"], session["observed"]["rightKey"]
    assert wrong["stored"] is None and not wrong["state"].startswith("Saved")
    assert wrong["error"].startswith("This key was not accepted") and wrong["invalid"] == "true"
    assert right["stored"] is not None and right["state"].startswith("Saved")


def test_uploads_are_checked_before_sending(session):
    checks = session["observed"]["uploadChecks"]
    wrong_type = ("This file is not a drawing or a mesh: use a PNG, JPEG, WebP or HEIC photo of the "
                  "drawing, or a GLB/glTF/OBJ/PLY mesh.")
    for kind in ("pdf", "text"):
        assert checks[kind]["shown"] == checks[kind]["afterSubmit"] == wrong_type
        assert checks[kind]["code"] == "unsupported_format" and checks[kind]["previewHidden"] is True
    large = checks["large"]
    assert large["code"] == "upload_too_large"
    assert large["shown"].startswith("This file is 26 MB; the limit is 25 MB per upload.")
    assert large["focused"] == "upload"
    assert checks["posts"] == 0   # nothing was sent


def test_the_interpretation_is_shown(session):
    job = _succeeded(session)
    seen = session["observed"]["interpretation"]
    with session["client"]() as client:
        report = client.get(f"/v1/jobs/{job['id']}/artifacts/report.json").json()
    assert seen["misreadHidden"] is True
    assert seen["facts"]["Read as"] == report["interpretation"]["text"] != ""
    confidence = f"confidence {round(report['confidence'] * 100)}%"
    verb = report["interpretation"]["main_verb"]
    assert verb != ""
    assert seen["facts"]["Action"] == (f"{report['action']} ({confidence})" if verb == report["action"]
                                       else f"{verb} (single-action class {report['action']}, {confidence})")
    assert seen["facts"]["Words not used"] == (", ".join(report["interpretation"]["unused_words"]) or "none")


def test_a_misread_prompt_shows_its_note(session):
    """A remix of the first job (same rig, another prompt) with a prompt no rule reads."""
    first = _succeeded(session)
    job = session["misread_job"]
    assert job is not None and job["status"] == "succeeded", job
    # The page remixes the result it shows: by then the corrections job of the review test.
    assert job["mode"] == "remix" and job["from_job"] in (first["id"], (session["review_job"] or {}).get("id"))
    seen = session["observed"]["misreadJob"]["interpretation"]
    with session["client"]() as client:
        report = client.get(f"/v1/jobs/{job['id']}/artifacts/report.json").json()
    [note] = [n for n in report["notes"] if "not understood" in n]
    assert seen["misreadHidden"] is False and note in seen["misread"]
    assert seen["misread"].startswith("The prompt was not understood")
    assert seen["facts"]["Words not used"] == "zorbly, quimp"


def test_a_jump_shows_its_summary_table(session):
    _succeeded(session)
    mesh_job = session["mesh_job"]
    assert mesh_job["status"] == "succeeded"
    summary = session["observed"]["meshJob"]["interpretation"]["summary"]
    with session["client"]() as client:
        report = client.get(f"/v1/jobs/{mesh_job['id']}/artifacts/report.json").json()
    assert report["action"] == "jump"
    assert summary["Action"] == "jump" and summary["Frames"] == str(OPTIONS["frames"])
    assert summary["Joints"] == str(report["joints"])
    assert "Loop seam error (rad)" not in summary   # a jump does not loop: no number to show


def test_viewer_controls(session):
    _succeeded(session)
    controls = session["observed"]["viewerControls"]
    assert controls["speed"] == "2"
    assert controls["clipPickerHidden"] is True          # one clip: no picker
    assert controls["autoRotatePressed"] == "true"
    with Image.open(ARTIFACTS / "rotate-a.png") as a, Image.open(ARTIFACTS / "rotate-b.png") as b:
        turned = np.abs(np.asarray(a.convert("L"), np.int32) - np.asarray(b.convert("L"), np.int32)) > 40
    assert turned.mean() > 0.002   # paused, yet the view turned
    assert controls["cameraHeight"] > 0                  # dragged far down: still above the floor
    assert controls["focusRing"] == {"focused": True, "outline": "solid 3px"}
    assert controls["fullscreen"] == "FIGURE"


def test_keyboard_reaches_every_control(session):
    _succeeded(session)
    order = session["observed"]["tabOrder"]
    for control in ("api-key", "key-save", "upload", "prompt", "submit", "play-toggle", "scrub",
                    "speed-select", "auto-rotate", "fullscreen", "reset-view", "download-glb",
                    "download-mp4", "download-report", "remix-prompt", "remix-submit", "brush-size",
                    "joint-0", "review-submit"):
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
    # submissions, the wrong key's check, the retry's look for a mask the job did not have and
    # the event streams the test blocked are expected, nothing else.
    rejected = [f"the server responded with a status of {status}" for status in (session["rejected_status"], 422)]

    def expected(message: dict) -> bool:
        if message["url"].endswith("/v1/jobs") and any(text in message["text"] for text in rejected):
            return True
        if message["url"].endswith("/v1/jobs?limit=1") and "status of 401" in message["text"]:
            return True
        if message["url"].endswith("/input/mask") and "status of 404" in message["text"]:
            return True
        return "net::ERR_FAILED" in message["text"] and message["url"].endswith("/events")

    errors = [m for m in observed["console"] if m["type"] == "error" and not expected(m)]
    assert errors == []
    assert sum(m["url"].endswith("/v1/jobs") for m in observed["console"] if m["type"] == "error") == 2


def _white(png: bytes) -> np.ndarray:
    import io

    with Image.open(io.BytesIO(png)) as image:
        return np.asarray(image.convert("L")) > 127


def test_the_review_step_shows_the_rig_over_the_drawing(session):
    job = _succeeded(session)
    review = session["observed"]["review"]
    with session["client"]() as client:
        record = client.get(f"/v1/jobs/{job['id']}/artifacts/joints.json").json()
        mask = _white(client.get(f"/v1/jobs/{job['id']}/artifacts/mask.png").content)
    before = review["before"]
    assert before["joints"] == len(record["joints"]) > 5
    assert before["size"] == [record["image"]["width"], record["image"]["height"]] == [mask.shape[1], mask.shape[0]]
    assert before["tinted"] == int(mask.sum())         # the silhouette, pixel for pixel
    assert len(before["deep"]) >= 3 and all(before["labels"])
    assert "crop" in review["cropStatus"]
    for name, width in (("desktop-review.png", 1280), ("review.png", None), ("phone-review.png", None)):
        with Image.open(ARTIFACTS / name) as shot:
            assert width is None or shot.width == width


def test_joints_move_by_mouse_keyboard_and_touch_and_the_mask_is_painted(session):
    _succeeded(session)
    review = session["observed"]["review"]
    k = review["scale"]   # screen pixels per drawing pixel
    mouse, key, touch = (review["after"][name] for name in ("mouse", "key", "touch"))
    assert mouse["after"]["x"] - mouse["before"]["x"] == pytest.approx(8 / k, abs=0.15 + 1 / k)
    assert mouse["after"]["y"] == pytest.approx(mouse["before"]["y"], abs=0.15 + 1 / k)
    assert key["after"]["y"] - key["before"]["y"] == pytest.approx(-4 / k, abs=0.15)
    assert key["after"]["x"] == key["before"]["x"]
    assert key["focusedAfterKeys"] == str(key["index"]) and key["tabbedTo"] not in (None, str(key["index"]))
    assert touch is not None
    assert touch["after"]["y"] - touch["before"]["y"] == pytest.approx(6 / k, abs=0.15 + 1 / k)
    assert review["after"]["tinted"] > review["before"]["tinted"]
    assert review["after"]["status"].startswith("Changes: 3 joints moved, silhouette edited")


def test_a_dragged_joint_changes_the_re_rig(session):
    first = _succeeded(session)
    review = session["observed"]["review"]
    assert review.get("error") in (None, ""), review.get("error")
    job = session["review_job"]
    assert job is not None and job["status"] == "succeeded", (job, session["diagnostics"]())
    assert job["mode"] == "correction" and job["from_job"] == first["id"]
    with session["client"]() as client:
        old = client.get(f"/v1/jobs/{first['id']}/artifacts/joints.json").json()
        new = client.get(f"/v1/jobs/{job['id']}/artifacts/joints.json").json()
        old_mask = _white(client.get(f"/v1/jobs/{first['id']}/artifacts/mask.png").content)
        new_mask = _white(client.get(f"/v1/jobs/{job['id']}/artifacts/mask.png").content)
    k = review["scale"]
    moved = {review["after"][name]["index"]: review["after"][name]["after"] for name in ("mouse", "key", "touch")}
    assert len(new["joints"]) == len(old["joints"])
    for before, after in zip(old["joints"], new["joints"]):
        if before["index"] in moved:
            target = moved[before["index"]]
            # The joint is where it was put (the page sends 1/100 px; the rig keeps it within 1 px)
            # and no longer where the automatic rig had it.
            assert after["pixel"] == pytest.approx([target["x"], target["y"]], abs=1.0)
            assert np.hypot(*np.subtract(after["pixel"], before["pixel"])) >= 3.5 / k
        else:
            assert after["pixel"] == pytest.approx(before["pixel"], abs=1.0)
    # The painted stroke is in the new silhouette.
    assert new_mask.sum() > old_mask.sum() and (new_mask | old_mask).sum() == new_mask.sum()


def test_the_animation_picker_plays_each_clip(session):
    """A 3-clip job (idle, walk, jump) sent through the API: the page lists its animations and
    three.js plays each one, the skinned mesh moving within each clip."""
    seen = session["observed"].get("clipJob")
    assert seen is not None, session["observed"].get("fatal")
    assert seen["status"] == "succeeded", f"{seen}\n{session['diagnostics']()}"
    gltf = glb_json(session["clip_glb"])
    names = [a["name"] for a in gltf["animations"]]
    assert names == ["idle", "walk", "jump"]
    assert seen["picker"] == {"hidden": False, "options": names}
    fps = AnimateOptions().fps

    def grey(path):
        with Image.open(path) as shot:
            return np.asarray(shot.convert("L"), np.int32)

    middles = []
    for index, (name, clip) in enumerate(zip(names, seen["clips"])):
        assert clip["clip"] == str(index) and clip["clipCount"] == "3"
        assert float(clip["animationDuration"]) == pytest.approx((OPTIONS["frames"] - 1) / fps, abs=1e-3)
        start, middle = grey(clip["shots"][0]), grey(clip["shots"][1])
        moved = (np.abs(start - middle) > 40).mean()
        print(f"{name}: pixels moved between t = 0 and the middle: {moved:.4%}")
        # Idle only breathes and sways; walking and jumping move the whole body.
        assert moved > (0.0001 if name == "idle" else 0.0005), name
        middles.append(middle)
    # Each choice of the picker plays its own clip: the middles of the three clips differ.
    for a in range(3):
        for b in range(a + 1, 3):
            assert (np.abs(middles[a] - middles[b]) > 40).mean() > 0.0005, (names[a], names[b])


def test_each_clip_says_what_its_prompt_became(session):
    seen = session["observed"].get("clipJob")
    assert seen is not None and seen["status"] == "succeeded", seen
    with session["client"]() as client:
        report = client.get(f"/v1/jobs/{seen['id']}/artifacts/report.json").json()
    facts = seen["interpretation"]["facts"]
    for clip, sent in zip(report["clips"], CLIPS, strict=True):
        assert clip["name"] == sent["name"]
        assert facts[f"Clip “{sent['name']}”"] == f"“{sent['prompt']}” → {clip['interpretation']['text']}"


def animation_durations(gltf: dict) -> dict[str, float]:
    """Each animation's length as the GLB states it: the latest key time of its samplers' inputs."""
    return {animation["name"]: max(gltf["accessors"][sampler["input"]]["max"][0]
                                   for sampler in animation["samplers"])
            for animation in gltf["animations"]}


def _mesh_clip_job(session: dict) -> tuple[dict, dict]:
    seen = session["observed"].get("meshClipJob")
    assert seen is not None, session["observed"].get("fatal")
    assert seen["ended"] == "ready", f"{seen}\n{session['diagnostics']()}"
    job = session["mesh_clip_job"]
    assert job["status"] == "succeeded" and job["input_kind"] == "mesh", job
    return seen, job


def test_the_animation_picker_plays_each_clip_of_an_uploaded_rigged_glb(session):
    """The rigged dog uploaded on the page with three clips: the picker lists them, each choice
    makes three.js's mixer run that clip (the GLB's name and length), and the bones move while
    it plays."""
    seen, job = _mesh_clip_job(session)
    assert seen["upload"] == "rigged-dog.glb"
    gltf = glb_json(session["mesh_clip_glb"])
    durations = animation_durations(gltf)
    names = [clip["name"] for clip in CLIPS]
    assert list(durations) == names
    fps = AnimateOptions.parse(job["options"]).fps
    for length in durations.values():   # 12 frames: 11 frame steps
        assert length == pytest.approx((OPTIONS["frames"] - 1) / fps, abs=1e-4)
    assert seen["picker"] == {"hidden": False, "options": names}
    assert seen["viewer"]["clipCount"] == "3"
    # The mixer the viewer made drives the GLB's skeleton: one bone per skin joint.
    loaded = seen["loaded"]
    assert len(loaded["bones"]) == len(gltf["skins"][0]["joints"]) == int(seen["viewer"]["jointCount"])
    assert [r["name"] for r in loaded["running"]] == ["idle"]   # the first clip plays on opening

    assert [s["index"] for s in seen["selections"]] == [1, 2, 0]
    for selection in seen["selections"]:
        name = names[selection["index"]]
        first, second = selection["first"], selection["second"]
        # The picker moved the mixer off the clip it was running, onto this one alone.
        assert selection["before"] != [name] and len(selection["before"]) == 1
        for look in (first, second):
            assert [r["name"] for r in look["running"]] == [name]
            assert look["running"][0]["duration"] == pytest.approx(durations[name], abs=1e-6)
        assert selection["picked"] == {"clip": str(selection["index"]), "playing": "true"}
        # It plays: the clip's clock moved on a quarter of the clip, and the pose with it.
        assert selection["advanced"] >= durations[name] / 4, selection["advanced"]
        shift = _largest_pose_change(first["bones"], second["bones"])
        print(f"{name}: clock moved {selection['advanced']:.3f} s, largest bone move off the pelvis {shift:.4f} m")
        # The dog is about 1 m long: 1 cm is far above rounding, and well below the least seen
        # (idle's swinging tail, 5 to 7 cm in this quarter of the clip).
        assert shift > 0.01, name


def _largest_pose_change(first: list[dict], second: list[dict]) -> float:
    """How far (metres) the bone that moved most went between two looks, less the move of the
    root bone (the pelvis, listed first): a change of pose, not the character travelling."""
    assert [b["name"] for b in first] == [b["name"] for b in second] and first[0]["name"] == "pelvis"
    moved = np.array([b["position"] for b in second]) - np.array([b["position"] for b in first])
    return float(np.linalg.norm(moved - moved[0], axis=1).max())


def test_the_rigged_glb_clips_job_logs_no_console_errors_and_fits_phone_and_desktop(session):
    seen, _ = _mesh_clip_job(session)
    assert seen["pageErrors"] == []
    assert [m for m in seen["console"] if m["type"] == "error"] == []
    assert seen["phone"]["scrollWidth"] <= seen["phone"]["clientWidth"]   # no sideways scroll
    for name, width in (("mesh-clips-desktop.png", 1280), ("mesh-clips-phone.png", 390)):
        with Image.open(ARTIFACTS / name) as shot:
            assert shot.width == width
