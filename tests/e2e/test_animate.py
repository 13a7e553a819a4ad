"""`sketch2motion animate` end to end: every artifact present and valid, deterministic bytes."""

from __future__ import annotations

import json

import av
import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image, ImageDraw

from pipeline.cli.animate import command
from pipeline.io.gltf_export import export_glb
from pipeline.io.inputs import load_asset
from tools.synthetic import make_rig

SMALL = {"frames": 12, "optimize": {"iterations": 8}, "render": {"size": 128, "supersample": 1}}


def _stick_figure(path):
    """A person drawn as strokes on off-white paper with a light gradient."""
    w, h = 480, 640
    y, x = np.mgrid[0:h, 0:w]
    paper = (235 - 25 * x / w - 10 * y / h).astype(np.uint8)
    im = Image.fromarray(np.stack([paper, paper, (paper * 0.95).astype(np.uint8)], -1))
    d = ImageDraw.Draw(im)
    ink = (40, 40, 50)
    d.ellipse((190, 60, 290, 160), outline=ink, width=6)               # head
    d.rounded_rectangle((175, 165, 305, 380), radius=30, outline=ink, width=6)   # body
    d.line((175, 200, 90, 330), fill=ink, width=26); d.line((305, 200, 390, 330), fill=ink, width=26)
    d.line((205, 380, 185, 590), fill=ink, width=30); d.line((275, 380, 295, 590), fill=ink, width=30)
    im.save(path)
    return path


def _run(tmp_path, input_path, prompt, name, extra=()):
    opts = tmp_path / "opts.json"
    opts.write_text(json.dumps(SMALL))
    out = tmp_path / name
    res = CliRunner().invoke(command, [str(input_path), "--prompt", prompt, "--out", str(out),
                                       "--options", str(opts), "--quiet", *extra])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return out


def _check_outputs(out, gltf_validator, frames=12):
    for name in ("rig.glb", "init.npz", "init.json", "motion.npz", "optimize.json", "secondary.npz",
                 "animation.glb", "animation.bvh", "preview.mp4", "thumbnail.png", "contact_sheet.png",
                 "report.json", "report.html"):
        assert (out / name).stat().st_size > 0, name
    gltf_validator(out / "rig.glb", out / "animation.glb")
    report = json.loads((out / "report.json").read_text())
    for key in ("morphology", "action", "confidence", "frames", "fps", "timings", "metrics"):
        assert key in report
    assert report["frames"] == frames and set(report["timings"]) == {"init", "optimize", "secondary", "render"}
    asset = load_asset(out / "animation.glb")
    assert asset.motion.num_frames == frames
    with av.open(str(out / "preview.mp4")) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264" and s.codec_context.pix_fmt == "yuv420p"
        assert sum(1 for _ in c.decode(s)) == frames
    return report


@pytest.mark.slow
def test_animate_drawing(tmp_path, gltf_validator):
    out = _run(tmp_path, _stick_figure(tmp_path / "kid.png"), "a child walking happily", "kid")
    report = _check_outputs(out, gltf_validator)
    assert report["action"] == "walk"
    assert report["input_kind"] == "sketch"


@pytest.mark.slow
def test_animate_rigged_glb_is_deterministic(tmp_path, gltf_validator):
    glb = tmp_path / "dog.glb"
    export_glb(make_rig("quadruped"), glb)
    a = _run(tmp_path, glb, "a dog running", "a")
    report = _check_outputs(a, gltf_validator)
    assert report["morphology"] == "quadruped" and report["action"] == "run"
    b = _run(tmp_path, glb, "a dog running", "b")
    assert (a / "animation.glb").read_bytes() == (b / "animation.glb").read_bytes()


@pytest.mark.slow
def test_animate_with_motion_capture(tmp_path, gltf_validator):
    """--motion drives a quadruped rig with a BVH trot: no prompt, the clip's length (2 s at
    12 fps = 25 frames) as the frame count, animation.bvh written back in the rig's skeleton."""
    from pipeline.io.bvh import read_bvh  # noqa: PLC0415
    from tools.synthetic_bvh import quadruped_trot_bvh  # noqa: PLC0415

    glb, bvh = tmp_path / "dog.glb", tmp_path / "trot.bvh"
    export_glb(make_rig("quadruped"), glb)
    bvh.write_text(quadruped_trot_bvh())
    opts = tmp_path / "opts.json"
    opts.write_text(json.dumps({k: v for k, v in SMALL.items() if k != "frames"} | {"fps": 12}))
    out = tmp_path / "trot"
    res = CliRunner().invoke(command, [str(glb), "--motion", str(bvh), "--out", str(out),
                                       "--options", str(opts), "--quiet"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    report = _check_outputs(out, gltf_validator, frames=25)
    assert report["motion"] == "motion.bvh" and report["prompt"] == ""
    assert report["interpretation"]["text"].startswith("motion capture motion.bvh retargeted")
    written = read_bvh((out / "animation.bvh").read_bytes())
    assert written.num_frames == 25 and written.names[0] == "pelvis"
    res = CliRunner().invoke(command, [str(glb), "--motion", str(glb), "--out", str(tmp_path / "x"),
                                       "--quiet"])
    assert res.exit_code == 2 and "unsupported_format" in res.output


@pytest.mark.slow
def test_a_clip_may_come_from_a_bvh_file(tmp_path, gltf_validator):
    """--clip NAME=@FILE.bvh: one GLB with a prompt clip and a motion capture clip, each with
    its own animation.bvh; a broken file fails before anything runs."""
    from pipeline.io.bvh import read_bvh  # noqa: PLC0415
    from tools.synthetic_bvh import quadruped_trot_bvh  # noqa: PLC0415

    glb, bvh = tmp_path / "dog.glb", tmp_path / "trot.bvh"
    export_glb(make_rig("quadruped"), glb)
    bvh.write_text(quadruped_trot_bvh())
    opts = tmp_path / "opts.json"
    opts.write_text(json.dumps(SMALL | {"fps": 12}))
    out = tmp_path / "two"
    res = CliRunner().invoke(command, [str(glb), "--clip", "idle=a dog standing still", "--clip",
                                       f"trot=@{bvh}", "--out", str(out), "--options", str(opts), "--quiet"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    job = json.loads((out / "job.json").read_text())
    assert [(c["name"], c["source"], c["motion"], c["frames"]) for c in job["clips"]] == [
        ("idle", "prompt", None, None), ("trot", "bvh", "input/motion_1.bvh", 25)]
    assert list(job["clip_motion_sha256"]) == ["input/motion_1.bvh"]
    gltf_validator(out / "animation.glb")
    report = json.loads((out / "report.json").read_text())
    assert [c["name"] for c in report["clips"]] == ["idle", "trot"]
    assert report["clips"][1]["interpretation"]["text"].startswith("motion capture motion_1.bvh")
    assert read_bvh((out / "animation.bvh").read_bytes()).num_frames == 12
    assert read_bvh((out / "animation_1.bvh").read_bytes()).num_frames == 25
    broken = tmp_path / "broken.bvh"
    broken.write_text(quadruped_trot_bvh()[:-200])
    res = CliRunner().invoke(command, [str(glb), "--clip", f"trot=@{broken}", "--out",
                                       str(tmp_path / "x"), "--quiet"])
    assert res.exit_code == 2 and "invalid_motion" in res.output and not (tmp_path / "x").exists()


def test_animate_reports_input_errors(tmp_path):
    blank = tmp_path / "blank.png"
    Image.new("RGB", (300, 300), (250, 250, 250)).save(blank)
    res = CliRunner().invoke(command, [str(blank), "--prompt", "a cat jumping", "--out",
                                       str(tmp_path / "o"), "--quiet"])
    assert res.exit_code == 2 and "no_shape_found" in res.output
    res = CliRunner().invoke(command, [str(blank), "--prompt", "x", "--frames", "3", "--out",
                                       str(tmp_path / "o2"), "--quiet"])
    assert res.exit_code == 2 and "invalid_options" in res.output


@pytest.mark.slow
def test_animate_rig_remixes_without_rigging(tmp_path, gltf_validator, monkeypatch):
    source = _run(tmp_path, _stick_figure(tmp_path / "kid.png"), "a child walking happily", "kid")
    import pipeline.rigging as rigging

    def no_rigging(*args, **kwargs):
        raise AssertionError("a remix must not rig")

    monkeypatch.setattr(rigging, "rig_from_upload", no_rigging)
    opts = tmp_path / "opts.json"
    res = CliRunner().invoke(command, ["--rig", str(source / "rig.glb"), "--prompt", "a child jumping",
                                       "--out", str(tmp_path / "jump"), "--options", str(opts), "--quiet"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    out = tmp_path / "jump"
    report = _check_outputs(out, gltf_validator)
    assert report["action"] == "jump" and report["input_kind"] == "sketch"
    init = json.loads((out / "init.json").read_text())
    assert init["rig_timings"] == {} and init["rig_from"]["job"] is None
    # The rig and the drawing's review files are the source's, byte for byte.
    for name in ("rig.glb", "joints.json", "mask.png", "overlay.png", "input.png", "input_thumbnail.png"):
        assert (out / name).read_bytes() == (source / name).read_bytes(), name
    # A bare GLB (no job folder beside it) is a mesh remix: no drawing to carry over.
    bare = tmp_path / "bare" / "dog.glb"
    bare.parent.mkdir()
    bare.write_bytes((source / "rig.glb").read_bytes())
    res = CliRunner().invoke(command, ["--rig", str(bare), "--prompt", "waving", "--out",
                                       str(tmp_path / "wave"), "--options", str(opts), "--quiet"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert json.loads((tmp_path / "wave" / "report.json").read_text())["input_kind"] == "mesh"
    assert not (tmp_path / "wave" / "joints.json").exists()


def test_animate_rig_refuses_an_input_or_a_mask_beside_it(tmp_path):
    glb = tmp_path / "dog.glb"
    export_glb(make_rig("quadruped"), glb)
    both = CliRunner().invoke(command, [str(glb), "--rig", str(glb), "--prompt", "a dog", "--out",
                                        str(tmp_path / "o")])
    neither = CliRunner().invoke(command, ["--prompt", "a dog", "--out", str(tmp_path / "o")])
    for res in (both, neither):
        assert res.exit_code == 2 and "INPUT" in res.output and "--rig" in res.output
    masked = CliRunner().invoke(command, ["--rig", str(glb), "--mask", str(glb), "--prompt", "a dog",
                                          "--out", str(tmp_path / "o")])
    assert masked.exit_code == 2 and "--mask" in masked.output
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- clips

def _check_clip_job(out, gltf_validator, frames=12):
    """Three named animations sharing one skin, per-clip files, a report entry per clip, and the
    preview formats holding every clip's frames."""
    from tests.semantic.glb_motion import read_glb

    gltf_validator(out / "animation.glb")
    data = (out / "animation.glb").read_bytes()
    doc = json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])
    names = ["idle", "walk", "jump"]
    assert [a["name"] for a in doc["animations"]] == names and len(doc["skins"]) == 1
    for i in range(3):
        for base in ("init.npz", "motion.npz", "optimize.json", "secondary.npz"):
            stem, ext = base.split(".")
            assert (out / (base if i == 0 else f"{stem}_{i}.{ext}")).stat().st_size > 0
    report = json.loads((out / "report.json").read_text())
    assert [c["name"] for c in report["clips"]] == names
    assert [c["action"] for c in report["clips"]] == ["idle", "walk", "jump"]
    assert [c["preview"]["start_frame"] for c in report["clips"]] == [0, frames, 2 * frames]
    for clip in report["clips"]:
        glb = read_glb(out / "animation.glb", clip["name"])
        assert len(glb.times) == clip["frames"] == frames
        assert clip["metrics"]["foot_skating"] == clip["metrics"]["foot_skating"]   # a number
    walk = report["clips"][1]
    assert walk["velocity_m_s"][2] > 0.05 and walk["root_motion"] == "travel"   # walks towards +z
    init = json.loads((out / "init.json").read_text())
    assert [c["name"] for c in init["clips"]] == names
    with av.open(str(out / "preview.mp4")) as c:
        assert sum(1 for _ in c.decode(c.streams.video[0])) == 3 * frames
    gif = Image.open(out / "preview.gif")
    assert gif.n_frames == 3 * frames and gif.info["loop"] == 0
    atlas = json.loads((out / "sprites.json").read_text())
    assert list(atlas["animations"]) == names
    assert all(len(atlas["animations"][n]) == frames for n in names)
    sheet = Image.open(out / "sprites.png")
    assert sheet.mode == "RGBA" and (sheet.width, sheet.height) == (atlas["meta"]["size"]["w"],
                                                                    atlas["meta"]["size"]["h"])
    alpha = np.asarray(sheet)[..., 3]
    for rect in (f["frame"] for f in atlas["frames"].values()):
        tile = alpha[rect["y"]:rect["y"] + rect["h"], rect["x"]:rect["x"] + rect["w"]]
        assert tile[0].max() < 8 and tile.max() == 255             # a character on transparency
    return report, doc


@pytest.mark.slow
def test_three_clips_on_a_drawing(clip_jobs, gltf_validator):
    report, _ = _check_clip_job(clip_jobs["drawing"], gltf_validator)
    assert report["input_kind"] == "sketch" and report["action"] == "idle"


@pytest.mark.slow
def test_three_clips_on_an_uploaded_rigged_glb(clip_jobs, gltf_validator):
    report, doc = _check_clip_job(clip_jobs["mesh"], gltf_validator)
    assert report["morphology"] == "quadruped"
    # The dog's tail and ears swing: each clip has its own block of morph targets.
    blocks = doc["meshes"][0]["extras"]["clipTargets"]
    assert [b["name"] for b in blocks] == ["idle", "walk", "jump"]
    assert all(b["count"] > 0 for b in blocks)
    assert sum(b["count"] for b in blocks) == len(doc["meshes"][0]["primitives"][0]["targets"])


def test_clip_flags_are_checked(tmp_path):
    glb = tmp_path / "dog.glb"
    export_glb(make_rig("quadruped"), glb)
    base = [str(glb), "--out", str(tmp_path / "o"), "--quiet"]
    res = CliRunner().invoke(command, [*base, "--clip", "walk"])
    assert res.exit_code == 2 and "NAME=PROMPT" in res.output
    res = CliRunner().invoke(command, [*base, "--clip", "walk=walks", "--clip", "WALK=runs"])
    assert res.exit_code == 2 and "duplicate_clip_name" in res.output
    res = CliRunner().invoke(command, [*base, "--clip", "walk=walks", "--prompt", "runs"])
    assert res.exit_code == 2 and "not both" in res.output
    res = CliRunner().invoke(command, base)
    assert res.exit_code == 2 and "--prompt" in res.output


def _planted_slide(positions, planted, fps, height, ground_velocity):
    """Mean horizontal speed (heights per second) of feet over the frames they are planted,
    measured against a ground moving at ``ground_velocity`` (3,) m/s. positions: (T, n, 3)."""
    T = len(positions)
    rel = positions + (np.arange(T) / fps)[:, None, None] * np.asarray(ground_velocity)[None, None]
    speed = np.linalg.norm(np.diff(rel[..., [0, 2]], axis=0), axis=-1) * fps / height   # (T-1, n)
    both = planted[1:] & planted[:-1]
    return float(speed[both].mean())


@pytest.mark.slow
def test_in_place_walk_stays_over_the_origin_and_keeps_its_feet(tmp_path, gltf_validator):
    """The same walk travelling and in place, as two clips of one job: read back from the GLB,
    the in-place pelvis stays within 0.02 h of the origin and its planted feet slide (against a
    ground moving at the reported velocity) no more than the travelling clip's."""
    from pipeline.motion import MotionInit
    from tests.semantic.glb_motion import read_glb

    options = {**SMALL, "frames": 24, "render": {"size": 64, "supersample": 1}, "clips": [
        {"name": "walk", "prompt": "walks forward"},
        {"name": "walk_in_place", "prompt": "walks forward", "root_motion": "in_place"}]}
    (tmp_path / "opts.json").write_text(json.dumps(options))
    out = tmp_path / "walks"
    res = CliRunner().invoke(command, [str(_stick_figure(tmp_path / "kid.png")), "--out", str(out),
                                       "--options", str(tmp_path / "opts.json"), "--quiet"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    gltf_validator(out / "animation.glb")
    report = json.loads((out / "report.json").read_text())
    travel, still = report["clips"]
    assert (travel["root_motion"], still["root_motion"]) == ("travel", "in_place")
    assert travel["velocity_m_s"] == still["velocity_m_s"] and still["velocity_m_s"][2] > 0.05
    moving, staying = read_glb(out / "animation.glb", "walk"), read_glb(out / "animation.glb", "walk_in_place")
    h = moving.height
    pelvis = staying.positions[:, 0]
    drift = np.abs(pelvis[:, [0, 2]]).max() / h
    bob = np.ptp(pelvis[:, 1]) / h
    init = MotionInit.load(out / "init_1.npz")
    feet, planted = init.contacts.foot_joints, np.asarray(init.contacts.planted, bool)
    fps = still["fps"]
    slide_travel = _planted_slide(moving.positions[:, feet], planted, fps, h, [0, 0, 0])
    slide_still = _planted_slide(staying.positions[:, feet], planted, fps, h, still["velocity_m_s"])
    print(f"in place: drift {drift:.4f} h, bob {bob:.4f} h, planted-foot slide {slide_still:.4f} h/s "
          f"(travelling {slide_travel:.4f} h/s), velocity {still['velocity_m_s']}")
    assert drift <= 0.02 and bob > 0.002
    assert slide_still <= slide_travel + 1e-4
