"""Blender 3.4 (Debian's, headless) imports every kind of GLB the project writes: a rig in its
rest pose, a one-clip animation with morph targets, and 3-clip jobs on a drawing and on a rigged
GLB. Blender's glTF importer is an independent reader: one armature with a bone per skin joint,
one action per clip over the clip's frames, a shape key per morph target (and their actions),
and a mesh that the armature deforms between frames."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from pipeline.io.gltf_export import export_glb
from pipeline.types import Animation, MotionParams, SecondaryMotion
from tools import blender
from tools.synthetic import make_rig

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(blender.missing_reason() is not None,
                                 reason=str(blender.missing_reason()))]


def _doc(path):
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n])


def _clip(rig, name, T, phase, dynamic=0):
    t = np.linspace(0, 2 * np.pi, T)
    J = rig.skeleton.num_joints
    rot = np.zeros((T, J, 3))
    rot[:, 1:, 2] = 0.5 * np.sin(t + phase)[:, None]
    root = np.c_[np.zeros(T), 0.02 * np.sin(t), np.zeros(T)]
    sec = None
    if dynamic:
        ids = np.arange(0, 3 * dynamic, 3)
        basis = np.random.default_rng(T).normal(0, 0.01, (2, dynamic, 3))
        sec = SecondaryMotion(ids, np.einsum("tk,kdc->tdc", np.c_[np.sin(t), np.cos(t)], basis))
    return Animation(rig, MotionParams(rot, root, np.zeros((T, J, 3))), 24.0, sec, name=name)


@pytest.fixture(scope="module")
def imported(clip_jobs, tmp_path_factory):
    """Every file imported in one Blender process: {case: (path, Blender's report)}."""
    work = tmp_path_factory.mktemp("blender")
    files = {"rig": work / "rig.glb", "one clip": work / "one.glb",
             "drawing, 3 clips": clip_jobs["drawing"] / "animation.glb",
             "rigged GLB, 3 clips": clip_jobs["mesh"] / "animation.glb"}
    export_glb(make_rig("flying"), files["rig"])
    export_glb(_clip(make_rig("biped"), "animation", 20, 0.0, dynamic=40), files["one clip"])
    reports = blender.import_glbs(list(files.values()))
    return {case: (path, report) for (case, path), report in zip(files.items(), reports)}


@pytest.mark.parametrize("case", ["rig", "one clip", "drawing, 3 clips", "rigged GLB, 3 clips"])
def test_blender_reads_the_skeleton_clips_and_shape_keys(imported, case):
    path, report = imported[case]
    doc = _doc(path)
    joints = len(doc["skins"][0]["joints"])
    assert [a["bones"] for a in report["armatures"]] == [joints]
    (mesh,) = report["meshes"]
    targets = doc["meshes"][0]["primitives"][0].get("targets", [])
    if targets:                                   # Basis plus one key per morph target, by name
        assert mesh["shape_keys"] == ["Basis", *doc["meshes"][0]["extras"]["targetNames"]]
    else:
        assert mesh["shape_keys"] == []
    clips = doc.get("animations", [])
    armature_actions = {a["name"]: a for a in report["actions"] if a["id_root"] == "OBJECT"}
    assert len(armature_actions) == len(clips)
    for clip in clips:
        (action,) = [a for n, a in armature_actions.items() if n.startswith(clip["name"] + "_")]
        times = doc["accessors"][clip["samplers"][0]["input"]]
        frames = round(times["max"][0] * report["fps"])             # the clip's last key
        assert action["frame_range"] == [0.0, float(frames)]
        # The armature deforms the mesh: the middle of the clip is not its first frame.
        height = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
        extent = height["max"][1] - height["min"][1]
        assert report["motion"][action["name"]] > 0.01 * extent, (clip["name"], report["motion"])
    key_actions = [a for a in report["actions"] if a["id_root"] == "KEY"]
    assert len(key_actions) == (len(clips) if targets else 0)


def test_three_clip_jobs_import_as_three_actions(imported):
    for case in ("drawing, 3 clips", "rigged GLB, 3 clips"):
        _, report = imported[case]
        names = sorted(a["name"].rsplit("_", 1)[0] for a in report["actions"] if a["id_root"] == "OBJECT")
        assert names == ["idle", "jump", "walk"], case
