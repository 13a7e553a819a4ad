"""The preview artifacts: decode the MP4 again and look at what a viewer would see."""


import numpy as np
import pytest
import torch
from PIL import Image

from pipeline.config import RenderOptions
from pipeline.io.video import probe_mp4, read_mp4, top_level_boxes, write_mp4
from pipeline.render.preview import is_closed_and_oriented, posed_vertices, write_preview
from tools.synthetic import make_rig
from pipeline.types import Animation, MotionParams, SecondaryMotion
from tests.pipeline.render.meshes import cube, uv_sphere


def swinging_animation(kind="biped", frames=12, fps=24.0, secondary=None):
    rig = make_rig(kind)
    J = rig.skeleton.num_joints
    s = np.arange(frames) / (frames - 1)
    rot = np.zeros((frames, J, 3), np.float32)
    for j, (label, side) in enumerate(zip(rig.skeleton.labels, rig.skeleton.sides)):
        if label in ("leg_upper", "arm_upper"):
            rot[:, j, 0] = 0.5 * np.sin(2 * np.pi * s) * (1 if side == "left" else -1)
    motion = MotionParams(rot, np.zeros((frames, 3)), np.zeros((frames, J, 3)))
    return Animation(rig, motion, fps=fps, secondary=secondary)


def foreground_fraction(frame: np.ndarray) -> float:
    """The synthetic rigs are painted in saturated colours; floor and background are grey."""
    f = frame.astype(np.float32) / 255
    return float(((f.max(-1) - f.min(-1)) > 0.15).mean())


def test_preview_mp4_decodes_with_the_right_format_and_shows_the_character(tmp_path, artifacts):
    anim = swinging_animation(frames=12, fps=12.0)
    seen = []
    paths = write_preview(anim, tmp_path, RenderOptions(size=160, supersample=2, view="front"),
                          progress=lambda f, m="": seen.append(f))
    info = probe_mp4(paths["preview.mp4"])
    assert (info.codec, info.pix_fmt, info.frames, info.width, info.height) == ("h264", "yuv420p", 12, 160, 160)
    assert info.fps == pytest.approx(12.0)
    assert top_level_boxes(paths["preview.mp4"]).index("moov") < top_level_boxes(paths["preview.mp4"]).index("mdat")
    frames = read_mp4(paths["preview.mp4"])
    fractions = [foreground_fraction(f) for f in frames]
    assert all(0.02 < x < 0.80 for x in fractions), fractions
    # The arms swing, so the frames differ; a cyclic motion gives first frame == last frame.
    moved = np.abs(frames[3].astype(int) - frames[0].astype(int)).mean()
    seam = np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean()   # lossy coding only
    assert moved > 1.0 and seam < moved / 2, (moved, seam)
    thumb = np.asarray(Image.open(paths["thumbnail.png"]))
    sheet = np.asarray(Image.open(paths["contact_sheet.png"]))
    assert thumb.shape == (160, 160, 3) and 0.02 < foreground_fraction(thumb) < 0.8
    assert sheet.shape[0] > 2 * 256 and sheet.shape[1] > 4 * 256
    assert seen[-1] == 1.0 and all(a <= b for a, b in zip(seen, seen[1:]))
    Image.fromarray(sheet).save(artifacts / "preview_test_contact_sheet.png")


def test_floor_and_contact_shadow_darken_the_ground_under_the_feet(tmp_path):
    anim = swinging_animation(frames=8)
    bg = (0.93, 0.94, 0.96)
    paths = write_preview(anim, tmp_path, RenderOptions(size=128, supersample=1, view="side", background=bg))
    frame = read_mp4(paths["preview.mp4"])[0].astype(np.float32) / 255
    grey = (frame.max(-1) - frame.min(-1)) < 0.06
    # Top-left corner: plain background colour; the floor under the character is darker.
    assert np.abs(frame[2, 2] - np.array(bg)).max() < 0.03
    rows, cols = np.nonzero(~grey)
    below = frame[rows.max() + 1:rows.max() + 4, cols.min():cols.max() + 1]
    assert below.mean() < np.mean(bg) - 0.08


def test_secondary_residuals_move_the_dynamic_vertices():
    anim = swinging_animation(frames=8)
    base = posed_vertices(anim)
    ids = np.array([0, 5, 9])
    res = np.zeros((8, 3, 3), np.float32)
    res[:, :, 1] = 0.1
    moved = posed_vertices(Animation(anim.rig, anim.motion, anim.fps, SecondaryMotion(ids, res)))
    assert torch.allclose(moved[:, ids] - base[:, ids], torch.tensor([0.0, 0.1, 0.0]).expand(8, 3, 3), atol=1e-6)
    others = np.setdiff1d(np.arange(base.shape[1]), ids)
    assert torch.equal(moved[:, others], base[:, others])


def test_closed_oriented_test_allows_culling_only_when_safe():
    assert is_closed_and_oriented(make_rig("biped").mesh.faces)
    sphere = uv_sphere(rings=6, segs=8)
    assert not is_closed_and_oriented(cube().faces)          # 24 split vertices: open by index
    assert not is_closed_and_oriented(sphere.faces)          # duplicated seam
    assert is_closed_and_oriented(sphere.faces, sphere.vertices)   # welded: closed
    assert is_closed_and_oriented(cube().faces, cube().vertices)
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    assert is_closed_and_oriented(tetra)
    assert not is_closed_and_oriented(tetra[[0, 1, 2]])
    flipped = tetra.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_closed_and_oriented(flipped)


def test_mp4_writer_rejects_bad_frames_and_keeps_exact_frame_count(tmp_path):
    from pipeline.errors import ExportError
    frames = np.zeros((7, 32, 48, 3), np.uint8)
    frames[:, :, :, 0] = np.arange(7)[:, None, None] * 30
    info = probe_mp4(write_mp4(frames, tmp_path / "a.mp4", 29.97))
    assert (info.frames, info.width, info.height) == (7, 48, 32)
    assert info.fps == pytest.approx(29.97, abs=1e-3)
    with pytest.raises(ExportError):
        write_mp4(np.zeros((2, 31, 32, 3), np.uint8), tmp_path / "b.mp4", 24)
    with pytest.raises(ExportError):
        write_mp4([], tmp_path / "c.mp4", 24)
    assert not list(tmp_path.glob(".*tmp"))


def test_mp4_colours_decode_as_they_were_drawn(tmp_path):
    """Saturated and grey patches survive the RGB → yuv420p conversion and H.264 round trip: a
    wrong matrix or range (full instead of limited, BT.709 instead of 601) would move them by 10+
    levels."""
    colours = np.array([[0, 0, 0], [255, 255, 255], [255, 0, 0], [0, 255, 0], [0, 0, 255],
                        [128, 128, 128], [240, 200, 40], [30, 90, 200]], np.uint8)
    frame = np.repeat(np.repeat(colours.reshape(2, 4, 3), 32, 0), 32, 1)        # (64, 128, 3)
    decoded = read_mp4(write_mp4(np.stack([frame] * 3), tmp_path / "c.mp4", 24))
    patches = decoded[1].reshape(2, 32, 4, 32, 3)[:, 8:24, :, 8:24].mean((1, 3)).reshape(8, 3)
    np.testing.assert_allclose(patches, colours, atol=4)


def test_a_following_camera_gets_its_floor_per_chunk_and_the_floor_slides_under_it():
    """One view per frame (the camera follows a walk): each view's floor is computed on demand,
    the same alone as in any batch, and the grid moves past the camera as the walk goes on. A
    fixed camera has one view and one floor."""
    from pipeline.render.preview import build_stage
    from tests.pipeline.render.test_camera import walking_vertices

    v = walking_vertices()                                              # (12, V, 3), 1.5 m forward
    stage = build_stage(v, 64, RenderOptions(view="auto"))
    assert stage.num_views == len(v)
    floor, uv = stage.floor(0, len(v))
    assert floor.shape == (len(v), 64, 64, 3) and uv.shape == (len(v), 64, 64, 2)
    parts = [stage.floor(a, min(a + 5, len(v))) for a in range(0, len(v), 5)]
    torch.testing.assert_close(torch.cat([p[0] for p in parts]), floor, atol=1e-6, rtol=0)
    torch.testing.assert_close(torch.cat([p[1] for p in parts]), uv, atol=1e-6, rtol=0)
    seen = uv[..., 0] < 9                                               # pixels that see the floor
    assert seen.float().mean() > 0.2
    # The camera travels with the character: the shadow-map point under a fixed pixel moves
    # forward (+z, uv's second axis grows) by about the 1.5 m walked, over a 1.5 m + margin map.
    x0, z0, x1, z1 = stage.region
    dz = float((uv[-1, 60, 32, 1] - uv[0, 60, 32, 1]) * (z1 - z0) / 2)
    assert dz == pytest.approx(1.5, rel=0.15)
    assert build_stage(v[:1].expand(4, -1, -1), 64, RenderOptions(view="auto")).num_views == 1
