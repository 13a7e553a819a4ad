"""The BVH reader: hand-computed poses, the synthetic files' designed motion, hostile files."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.bvh import read_bvh
from pipeline.io.inputs import load_motion
from pipeline.io.limits import InputLimits
from tools import synthetic_bvh as sb


def _two_joints(channels: str, values: str, frames: int = 1, offset: str = "1 0 0") -> bytes:
    return (f"HIERARCHY\nROOT Hips\n{{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
            f"{channels}\n JOINT Arm\n {{\n  OFFSET {offset}\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
            f"  End Site\n  {{\n   OFFSET 0 1 0\n  }}\n }}\n}}\nMOTION\nFrames: {frames}\n"
            f"Frame Time: 0.04\n{values}\n").encode()


def test_hand_computed_pose():
    # root at (1, 2, 3) turned 90° about Z: the arm's (1, 0, 0) offset points along +Y
    clip = read_bvh(_two_joints("Zrotation Xrotation Yrotation", "1 2 3 90 0 0 0 0 0"))
    assert clip.names == ["Hips", "Arm", "Arm_end"]
    assert clip.end_site.tolist() == [False, False, True]
    _, P = clip.world_transforms()
    np.testing.assert_allclose(P[0], [[1, 2, 3], [1, 3, 3], [0, 3, 3]], atol=1e-9)
    assert clip.fps == pytest.approx(25.0)


@pytest.mark.parametrize("channels, expected", [
    # R = Rz(90)·Rx(90): (0, 1, 0) → (0, 0, 1) → (0, 0, 1)
    ("Zrotation Xrotation Yrotation", [0, 0, 1]),
    # R = Rx(90)·Rz(90): (0, 1, 0) → (−1, 0, 0) → (−1, 0, 0)
    ("Xrotation Zrotation Yrotation", [-1, 0, 0]),
])
def test_rotation_order_is_the_listed_order(channels, expected):
    clip = read_bvh(_two_joints(channels, "0 0 0 90 90 0 0 0 0", offset="0 1 0"))
    _, P = clip.world_transforms()
    np.testing.assert_allclose(P[0, 1], expected, atol=1e-9)


@pytest.mark.parametrize("make, clip, names, basis, scale", [
    (sb.mixamo_walk, sb.humanoid_walk, sb.MIXAMO_NAMES, sb.Y_UP, 100.0),
    (sb.cmu_walk, lambda: sb.a_pose(sb.humanoid_walk()), sb.CMU_NAMES, sb.Z_UP, 1 / 0.0254),
    (sb.quadruped_trot_bvh, sb.quadruped_trot, sb.QUADRUPED_NAMES, sb.Y_UP, 1.0),
])
def test_reads_the_designed_motion(make, clip, names, basis, scale):
    parsed = read_bvh(make().encode())
    design = clip()
    _, P = parsed.world_transforms()
    want = np.einsum("ij,tkj->tki", basis, design.world()) * scale
    keys = [k for k in design.keys if not k.endswith("_end")]
    got = P[:, [parsed.names.index(names[k]) for k in keys]]
    np.testing.assert_allclose(got, want[:, [design.keys.index(k) for k in keys]],
                               atol=1e-4 * scale)


_GOOD = _two_joints("Zrotation Xrotation Yrotation", "0 0 0 0 0 0 0 0 0\n0 0 0 10 0 0 0 0 0", frames=2)


@pytest.mark.parametrize("data, code, words", [
    (_GOOD[:-12], "invalid_motion", "truncated"),
    (_GOOD.split(b"MOTION")[0][:-20], "invalid_motion", "MOTION"),
    (_GOOD.replace(b"0 0 0 10", b"0 0 0 nan"), "invalid_motion", "NaN"),
    (_GOOD.replace(b"0 0 0 10", b"0 0 0 inf"), "invalid_motion", "NaN"),
    (_GOOD.replace(b"0 0 0 10", b"0 0 0 1e999"), "invalid_motion", "NaN"),
    (_GOOD.replace(b"0 0 0 10", b"0 0 0 ten"), "invalid_motion", "'ten'"),
    (_GOOD.replace(b"Frames: 2", b"Frames: 1000000"), "motion_too_large", "1000000 frames"),
    (_GOOD.replace(b"Frames: 2", b"Frames: 0"), "invalid_motion", "0 frames"),
    (_GOOD.replace(b"Frames: 2", b"Frames: 1"), "invalid_motion", "after the last"),
    (_GOOD.replace(b"Frame Time: 0.04", b"Frame Time: 0"), "invalid_motion", "frame time"),
    (_GOOD.replace(b"CHANNELS 3 Zrotation", b"CHANNELS 3 Wrotation"), "invalid_motion", "unknown channel"),
    (_GOOD.replace(b"Xrotation Yrotation\n  End", b"Zrotation Yrotation\n  End"), "invalid_motion", "twice"),
    (_GOOD.replace(b"CHANNELS 3 Zrotation Xrotation Yrotation", b"CHANNELS 2 Zrotation Xrotation"),
     "invalid_motion", "2 rotation"),
    (_GOOD.replace(b"JOINT Arm", b"JOINT Hips"), "invalid_motion", "two joints"),
    (_GOOD.replace(b"MOTION", b"ROOT Other\n{\n OFFSET 0 0 0\n}\nMOTION"), "invalid_motion", "second ROOT"),
    (_GOOD.replace(b"OFFSET 1 0 0", b"OFFSET 1 nan 0"), "invalid_motion", "non-finite"),
    (b"HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n\n",
     "invalid_motion", "no channels"),
    (b"HIERARCHY\n\xff\xfe\x00garbage", "invalid_motion", "not text"),
])
def test_hostile_files_get_typed_errors(data, code, words):
    with pytest.raises(InputError) as exc:
        read_bvh(data)
    assert exc.value.code == code and exc.value.field == "motion"
    assert words.lower() in exc.value.message.lower()


def test_budgets_and_deep_nesting():
    depth = 5000     # far deeper than Python's recursion limit: the parser does not recurse
    nested = "".join(f"JOINT j{k}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
                     for k in range(depth))
    text = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" + nested
            + "}\n" * (depth + 1) + f"MOTION\nFrames: 1\nFrame Time: 0.1\n{' 0' * 3 * (depth + 1)}\n")
    with pytest.raises(InputError) as exc:
        read_bvh(text.encode())
    assert exc.value.code == "motion_too_large" and "512 joints" in exc.value.message
    clip = read_bvh(text.encode(), InputLimits(max_motion_joints=depth + 1))
    assert clip.num_joints == depth + 1
    assert clip.rest_positions()[-1, 1] == pytest.approx(depth)
    with pytest.raises(InputError) as exc:
        read_bvh(_GOOD, InputLimits(max_motion_bytes=1024, max_upload_bytes=1024)
                 if len(_GOOD) > 1024 else InputLimits(max_motion_frames=1))
    assert exc.value.code == "motion_too_large"


def test_load_motion_sniffs_the_content(tmp_path):
    png = tmp_path / "walk.bvh"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    with pytest.raises(InputError) as exc:
        load_motion(png)
    assert exc.value.code == "unsupported_format" and exc.value.field == "motion"
    good = tmp_path / "clip.dat"
    good.write_bytes(_GOOD)
    assert load_motion(good).num_frames == 2
