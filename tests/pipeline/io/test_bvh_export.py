"""animation.bvh: the rig's skeleton and motion as BVH, read back by our reader against the GLB's
joint motion, and imported by Blender's BVH importer (headless)."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from pipeline.io.bvh import animation_bvh, bvh_joint_names, read_bvh
from pipeline.io.gltf_export import export_glb
from pipeline.types import Animation, MotionParams
from tests.semantic.glb_motion import read_glb
from tools.synthetic import make_rig


def _animation(kind: str = "quadruped", T: int = 20, seed: int = 0) -> Animation:
    """Large rotations on every joint (past ±π/2, where Euler angles wrap), a travelling root and
    a stretching neck (offsets δ), so every channel kind is exercised."""
    rig = make_rig(kind)
    J = rig.skeleton.num_joints
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, T)[:, None, None]
    rot = 1.4 * np.sin(t + rng.uniform(0, 6, (1, J, 3))) * rng.uniform(0.2, 1, (1, J, 3))
    root = np.c_[0.1 * np.cos(t[:, 0, 0]), 0.05 * np.sin(t[:, 0, 0]), np.linspace(0, 0.5, T)]
    off = np.zeros((T, J, 3))
    off[:, 3, 1] = 0.03 * np.sin(t[:, 0, 0])
    return Animation(rig, MotionParams(rot, root, off), fps=24)


def _bvh_positions(text: str, names: list[str]) -> np.ndarray:
    clip = read_bvh(text.encode())
    _, P = clip.world_transforms()
    return P[:, [clip.names.index(n) for n in bvh_joint_names(names)]]


@pytest.mark.parametrize("kind", ["biped", "quadruped"])
def test_round_trip_matches_the_glb(tmp_path, kind):
    anim = _animation(kind)
    export_glb(anim, tmp_path / "a.glb")
    glb = read_glb(tmp_path / "a.glb").positions                          # (T, J, 3)
    text = animation_bvh(anim)
    clip = read_bvh(text.encode())
    assert clip.num_frames == anim.num_frames and clip.fps == pytest.approx(24.0, rel=1e-6)
    assert sum(len(c) == 6 for c in clip.channels) == 2                   # the root and the neck
    np.testing.assert_allclose(_bvh_positions(text, anim.rig.skeleton.names), glb, atol=2e-5)


def test_unsafe_joint_names_stay_unique():
    assert bvh_joint_names(["left hip", "left_hip", "{x}", ""]) == ["left_hip", "left_hip_2", "_x_", "joint"]


_BLENDER_SCRIPT = r"""
import builtins, bpy, json, sys
path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
# Debian's Blender 3.4 runs on Python 3.11, where the importer's open(path, "rU") is an error:
# give its module an open() without the removed "U" mode.
from io_anim_bvh import import_bvh
import_bvh.open = lambda file, mode="r", *a, **k: builtins.open(file, mode.replace("U", ""), *a, **k)
bpy.ops.import_anim.bvh(filepath=path, global_scale=1.0, frame_start=1, use_fps_scale=False,
                        rotate_mode="NATIVE", axis_forward="-Z", axis_up="Y")
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
action = arm.animation_data.action
first, last = (int(round(f)) for f in action.frame_range)
frames = []
for f in range(first, last + 1):
    bpy.context.scene.frame_set(f)
    frames.append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
print("S2M_RESULT " + json.dumps({"bones": len(arm.data.bones), "range": [first, last],
                                  "fps": bpy.context.scene.render.fps, "frames": frames}))
"""


@pytest.mark.slow
def test_blender_imports_the_bvh(tmp_path):
    """Blender's own importer (a second, independent reader) puts every joint where the GLB has
    it, frame by frame."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Blender is not installed (scripts/test.sh installs Debian's blender)")
    anim = _animation("biped", T=12)
    path = tmp_path / "animation.bvh"
    path.write_text(animation_bvh(anim))
    export_glb(anim, tmp_path / "a.glb")
    glb = read_glb(tmp_path / "a.glb").positions
    out = subprocess.run([blender, "-b", "--factory-startup", "--python-expr", _BLENDER_SCRIPT, "--",
                          str(path)], capture_output=True, text=True, timeout=240)
    line = next((l for l in out.stdout.splitlines() if l.startswith("S2M_RESULT ")), None)
    assert line is not None, out.stdout[-2000:] + out.stderr[-2000:]
    result = json.loads(line[len("S2M_RESULT "):])
    names = bvh_joint_names(anim.rig.skeleton.names)
    assert result["bones"] == len(names) and result["range"] == [1, anim.num_frames]
    assert result["fps"] == 24
    heads = np.array([[frame[n] for n in names] for frame in result["frames"]])   # Blender: Z up
    heads = heads[..., [0, 2, 1]] * np.array([1.0, 1.0, -1.0])                     # back to +Y up
    np.testing.assert_allclose(heads, glb, atol=1e-4)


def test_a_deep_chain_is_written_without_recursion():
    from pipeline.io.bvh import write_bvh  # noqa: PLC0415
    from pipeline.io.limits import InputLimits  # noqa: PLC0415

    J, T = 4000, 2                       # deeper than Python's default recursion limit
    parents = np.arange(-1, J - 1)
    offsets = np.tile([0.0, 0.01, 0.0], (J, 1))
    rotations = np.tile(np.eye(3), (T, J, 1, 1))
    translations = np.tile(offsets, (T, 1, 1))
    text = write_bvh([f"j{k}" for k in range(J)], parents, offsets, rotations, translations, fps=30)
    clip = read_bvh(text.encode(), InputLimits(max_motion_joints=J + 1))
    assert clip.num_joints == J + 1 and clip.end_site[-1]
    assert clip.rest_positions()[J - 1, 1] == pytest.approx(0.01 * J)
