"""Clips: validation, file names, root motion, one GLB with several animations, a 3-clip job."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from pipeline.clips import (MAX_CLIPS, ClipSpec, apply_root_motion, clip_file, clip_options, job_clips,
                            parse_clips, root_path)
from pipeline.config import AnimateOptions
from pipeline.cost import estimate_seconds
from pipeline.errors import InputError
from pipeline.io.gltf_export import export_glb
from pipeline.kinematics import pose_numpy
from pipeline.types import Animation, MotionParams, SecondaryMotion
from tests.semantic.glb_motion import read_glb
from tools.synthetic import make_rig


# ----------------------------------------------------------------------------- validation


def _clips(*names, **extra):
    return [{"name": n, "prompt": "walks forward", **extra} for n in names]


@pytest.mark.parametrize("raw, code, field", [
    ([], "too_many_clips", "clips"),
    (_clips(*[f"c{i}" for i in range(MAX_CLIPS + 1)]), "too_many_clips", "clips"),
    (_clips("walk", "Walk"), "duplicate_clip_name", "clips[1].name"),
    (_clips("walk", " walk "), "duplicate_clip_name", "clips[1].name"),
    (_clips(""), "invalid_clip", "clips[0].name"),
    (_clips("   "), "invalid_clip", "clips[0].name"),
    (_clips("x" * 65), "invalid_clip", "clips[0].name"),
    (_clips("a\u200bb"), "invalid_clip", "clips[0].name"),        # invisible character
    (_clips("a\nb"), "invalid_clip", "clips[0].name"),
    ([{"name": 3, "prompt": "walks"}], "invalid_clip", "clips[0].name"),
    (_clips("walk", frames=7), "invalid_clip", "clips[0].frames"),
    (_clips("walk", frames=241), "invalid_clip", "clips[0].frames"),
    (_clips("walk", frames=True), "invalid_clip", "clips[0].frames"),
    (_clips("walk", frames="24"), "invalid_clip", "clips[0].frames"),
    (_clips("walk", fps=61), "invalid_clip", "clips[0].fps"),
    (_clips("walk", fps=0), "invalid_clip", "clips[0].fps"),
    (_clips("walk", root_motion="sideways"), "invalid_clip", "clips[0].root_motion"),
    (_clips("walk", speed=2), "invalid_clip", "clips[0].speed"),
    ([{"name": "walk", "prompt": "  "}], "prompt_empty", "clips[0].prompt"),
    ([{"name": "walk", "prompt": "w" * 501}], "prompt_too_long", "clips[0].prompt"),
    ([{"name": "walk", "prompt": "walks\x07"}], "prompt_invalid", "clips[0].prompt"),
    (["walk"], "invalid_clip", "clips[0]"),
    ({"name": "walk"}, "invalid_clip", "clips"),
])
def test_bad_clip_lists_get_a_typed_code_naming_the_field(raw, code, field):
    with pytest.raises(InputError) as err:
        parse_clips(raw)
    assert (err.value.code, err.value.field) == (code, field)
    with pytest.raises(InputError) as err:                          # the same through the options
        AnimateOptions.parse({"clips": raw})
    assert err.value.code == code


def test_clips_are_normalised_and_read_back_from_job_json():
    clips = parse_clips([{"name": " idle ", "prompt": " stands still\u200b"},
                         {"name": "walk", "prompt": "walks", "frames": 32, "fps": 30,
                          "root_motion": "in_place"}])
    assert [c.name for c in clips] == ["idle", "walk"] and clips[0].prompt == "stands still"
    job = {"prompt": "stands still", "clips": [c.model_dump(mode="json") for c in clips]}
    assert job_clips(job) == clips
    assert job_clips({"prompt": "a cat jumping"}) == [ClipSpec(name="animation", prompt="a cat jumping")]
    own = clip_options(AnimateOptions(frames=48, fps=24), clips[1])
    assert (own.frames, own.fps, own.root_motion) == (32, 30, "in_place")
    assert clip_options(AnimateOptions(frames=48), clips[0]).frames == 48


def test_clip_files_keep_the_one_clip_names_for_clip_zero():
    assert [clip_file("motion.npz", i) for i in range(3)] == ["motion.npz", "motion_1.npz", "motion_2.npz"]
    assert clip_file("optimize.json", 9) == "optimize_9.json"


def test_cost_counts_every_clip_frames():
    one = estimate_seconds(AnimateOptions(frames=48))
    three = estimate_seconds(AnimateOptions(frames=48, clips=_clips("a", "b", "c")))
    mixed = estimate_seconds(AnimateOptions(frames=48, clips=[*_clips("a", "b"), {"name": "c", "prompt": "x",
                                                                                  "frames": 96}]))
    from pipeline.cost import BASE_SECONDS

    assert three - BASE_SECONDS == pytest.approx(3 * (one - BASE_SECONDS))
    assert mixed - BASE_SECONDS == pytest.approx(4 * (one - BASE_SECONDS))


# ----------------------------------------------------------------------------- root motion


def _walking(rig, sway: float, T=25, fps=24.0, speed=0.6):
    """A hand-made travelling clip: the root moves at ``speed`` m/s along +z with a sideways
    sway of ``sway`` m and a vertical bob; the root offset δ_0 carries part of the sway."""
    t = np.arange(T) / fps
    J = rig.skeleton.num_joints
    root = np.c_[0.5 * sway * np.sin(2 * np.pi * t), 0.03 * np.abs(np.sin(2 * np.pi * t)), speed * t]
    offsets = np.zeros((T, J, 3))
    offsets[:, 0, 0] = 0.5 * sway * np.sin(2 * np.pi * t)
    rot = np.zeros((T, J, 3))
    rot[:, 1:, 0] = 0.3 * np.sin(2 * np.pi * t)[:, None]
    return MotionParams(rot, root, offsets)


def _height(rig):
    return float(np.ptp(rig.mesh.vertices[:, 1]))


@pytest.mark.parametrize("sway_of_height", [0.006, 0.05])
def test_in_place_takes_out_the_velocity_and_keeps_the_bob(sway_of_height):
    rig = make_rig("biped")
    h = _height(rig)
    motion = _walking(rig, sway_of_height * h)
    travel, v_travel = apply_root_motion(rig, motion, "travel", 24.0)
    assert travel is motion
    still, v = apply_root_motion(rig, motion, "in_place", 24.0)
    # By hand: z goes from 0 to 0.6 m in 24 frames at 24 fps (1 s); x returns to 0 (a whole sine).
    assert v == pytest.approx([0.0, 0.0, 0.6], abs=1e-6) and np.allclose(v, v_travel)
    path, before = root_path(rig, still), root_path(rig, motion)
    assert np.allclose(path[:, 1], before[:, 1], atol=1e-6)                   # the bob stays
    assert np.array_equal(still.rot, motion.rot) and np.array_equal(still.offsets, motion.offsets)
    sway = before[:, 0] - before[:, 0].mean()                                 # sway · sin, mean 0
    t = np.arange(25) / 24.0
    v0, _ = pose_numpy(rig, motion.rot, motion.root, motion.offsets)
    v1, _ = pose_numpy(rig, still.rot, still.root, still.offsets)
    if sway_of_height < 0.015:
        # Small sway: kept, and only −v·t (plus centring) is taken out, so every vertex, a
        # planted foot too, moves exactly as a ground moving at −v.
        assert np.allclose(path[:, 0], sway, atol=1e-6) and np.abs(path[:, 2]).max() < 1e-6
        shift = np.c_[before[:, 0] - sway, np.zeros(25), before[0, 2] + v[2] * t]   # x: the mean
        assert np.abs(v1 - (v0 - shift[:, None])).max() < 1e-5
    else:
        # Wide sway (more than 1.5 % of the height): the root stays exactly over the origin.
        assert np.abs(path[:, [0, 2]]).max() < 1e-6
    assert np.abs(path[:, [0, 2]]).max() <= 0.02 * h


# ----------------------------------------------------------------------------- the GLB


def _clip(rig, name, T, phase, dynamic_ids=None, rank=2, seed=0):
    t = np.linspace(0, 2 * np.pi, T)
    J = rig.skeleton.num_joints
    rot = np.zeros((T, J, 3))
    rot[:, :, 2] = 0.4 * np.sin(t + phase)[:, None]
    root = np.c_[np.zeros(T), 0.02 * np.sin(t), np.linspace(0, 0.3 * phase, T)]
    sec = None
    if dynamic_ids is not None:
        rng = np.random.default_rng(seed)
        basis = rng.normal(0, 0.01, (rank, len(dynamic_ids), 3))
        coeff = np.stack([np.sin((k + 1) * t + phase) for k in range(rank)], 1)
        sec = SecondaryMotion(dynamic_ids, np.einsum("tk,kdc->tdc", coeff, basis))
    return Animation(rig, MotionParams(rot, root, np.zeros((T, J, 3))), 24.0, sec, name=name)


def _doc(path):
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n])


def test_one_glb_holds_every_clip_with_its_own_morph_weights(tmp_path, gltf_validator):
    rig = make_rig("quadruped")
    ids_a, ids_b = np.arange(0, 90, 3), np.arange(1, 60, 2)
    clips = [_clip(rig, "idle", 12, 0.0, ids_a, rank=2), _clip(rig, "walk", 20, 1.0),
             _clip(rig, "jump", 16, 2.0, ids_b, rank=3, seed=1)]
    path = tmp_path / "three.glb"
    report = export_glb(clips, path, morph_targets=8)
    gltf_validator(path)
    doc = _doc(path)
    assert [a["name"] for a in doc["animations"]] == ["idle", "walk", "jump"]
    assert len(doc["skins"]) == 1 and len(doc["meshes"]) == 1
    targets = doc["meshes"][0]["primitives"][0]["targets"]
    assert len(targets) == 5 == report.morph_targets                   # 2 + 0 + 3
    extras = doc["meshes"][0]["extras"]
    assert extras["clipTargets"] == [{"name": "idle", "first": 0, "count": 2},
                                     {"name": "walk", "first": 2, "count": 0},
                                     {"name": "jump", "first": 2, "count": 3}]
    assert extras["targetNames"][:3] == ["idle/secondary_0", "idle/secondary_1", "jump/secondary_0"]
    assert [(c.first_target, c.morph_targets) for c in report.clips] == [(0, 2), (2, 0), (2, 3)]
    assert max(c.morph_max_error for c in report.clips) < 1e-6           # exact ranks

    for a, clip in enumerate(clips):
        glb = read_glb(path, clip.name)
        assert len(glb.times) == clip.num_frames
        assert glb.times[-1] == pytest.approx((clip.num_frames - 1) / 24.0, abs=1e-6)
        _, G = pose_numpy(rig, clip.motion.rot, clip.motion.root, clip.motion.offsets)
        assert np.abs(glb.positions - G[:, :, :3, 3]).max() < 1e-5
        # The weights channel animates all 5 targets; outside the clip's own block they stay 0.
        anim = doc["animations"][a]
        (w_channel,) = [c for c in anim["channels"] if c["target"]["path"] == "weights"]
        sampler = anim["samplers"][w_channel["sampler"]]
        weights = _accessor(path, doc, sampler["output"]).reshape(clip.num_frames, 5)
        first, count = (extras["clipTargets"][a][k] for k in ("first", "count"))
        outside = np.delete(weights, np.s_[first:first + count], axis=1)
        assert np.all(outside == 0)
        if count:                                                        # reconstructs the residuals
            dense = np.stack([_accessor(path, doc, t["POSITION"]) for t in targets])   # (5, V, 3)
            got = np.einsum("tk,kvc->tvc", weights, dense)[:, clip.secondary.vertex_ids]
            assert np.abs(got - clip.secondary.residuals).max() < 1e-6
    with pytest.raises(ValueError, match="names"):
        export_glb([clips[0], clips[0]], tmp_path / "twice.glb")


def _accessor(path, doc, index):
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    binary = data[20 + n + 8:]
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(binary, "<f4", acc["count"] * width, start).reshape(acc["count"], width)
