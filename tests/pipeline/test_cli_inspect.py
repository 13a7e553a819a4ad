"""`sketch2motion inspect` on files the tests produce."""

from __future__ import annotations

import json

import numpy as np
import trimesh
from click.testing import CliRunner

from pipeline.cli.inspect import command
from pipeline.io.gltf_export import export_glb
from tools.synthetic import make_rig
from pipeline.types import Animation, MotionParams


def test_inspect_animated_glb(tmp_path):
    rig = make_rig("quadruped")
    T, J = 13, rig.skeleton.num_joints
    rot = np.zeros((T, J, 3))
    rot[:, 5, 0] = np.linspace(0, 0.7, T)
    root = np.c_[np.zeros(T), np.zeros(T), np.linspace(0, 0.6, T)]
    export_glb(Animation(rig, MotionParams(rot, root, np.zeros((T, J, 3))), fps=12), tmp_path / "a.glb")
    res = CliRunner().invoke(command, [str(tmp_path / "a.glb"), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["vertices"] == len(rig.mesh.vertices) and info["rigged"]
    assert [j["name"] for j in info["joints"]] == rig.skeleton.names
    assert info["animation"]["frames"] == 13 and info["animation"]["duration_s"] == 1.0
    assert abs(info["animation"]["max_rotation_rad"] - 0.7) < 1e-4
    assert abs(info["animation"]["root_travel_m"] - 0.6) < 1e-4
    text = CliRunner().invoke(command, [str(tmp_path / "a.glb")]).output
    assert "20 joints" in text and "└─ tail_3  [tail]" in text and "13 frames at 12.0 fps" in text


def test_inspect_static_and_bad_files(tmp_path):
    trimesh.creation.icosphere(subdivisions=1).export(tmp_path / "s.ply")
    res = CliRunner().invoke(command, [str(tmp_path / "s.ply")])
    assert res.exit_code == 0 and "42 vertices, 80 faces" in res.output and "no skin" in res.output
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\0\0\0\xff\xff\0\0")
    res = CliRunner().invoke(command, [str(tmp_path / "bad.glb")])
    assert res.exit_code == 2 and "invalid_mesh" in res.output
