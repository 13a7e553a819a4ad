"""GIF, sprite sheet and WebM read back: frame counts, sizes, timing, alpha, atlas rectangles."""

from __future__ import annotations

import json

import av
import numpy as np
import pytest
from PIL import Image

from pipeline.render.formats import ClipRange, FormatWriter, straight_image, premultiplied_rgba, webm_available

SIZE = 64


def _frame(t: int):
    """A disc moving right over 64×64: (over the floor RGB uint8, the disc alone (H, W, 4) uint8
    premultiplied)."""
    y, x = np.mgrid[0:SIZE, 0:SIZE]
    cx = 16 + 3 * t
    alpha = ((x - cx) ** 2 + (y - 32) ** 2 <= 100).astype(np.float32)
    colour = np.zeros((SIZE, SIZE, 3), np.float32)
    colour[..., 0], colour[..., 2] = 0.9, 0.2 + 0.05 * t
    premultiplied = colour * alpha[..., None]
    floor = np.full((SIZE, SIZE, 3), 0.8, np.float32)
    over = ((premultiplied + (1 - alpha[..., None]) * floor) * 255).astype(np.uint8)
    return over, premultiplied_rgba(premultiplied, alpha)


def _write(tmp_path, transparent: bool, webm: bool = False, sprite_size: int = 32):
    clips = [ClipRange("walk", 0, 5), ClipRange("jump", 5, 3)]
    writer = FormatWriter(clips, 24.0, gif_size=48, sprite_size=sprite_size, transparent=transparent,
                          webm_size=SIZE if webm else 0)
    points = np.array([[6.0, 22.0], [16 + 3 * 7 + 10, 42.0]])             # the disc's extent
    writer.set_crop(points, SIZE)
    writer.open_webm(tmp_path / "preview.webm")
    for t in range(8):
        writer.add(t, *_frame(t))
    return writer.write(tmp_path)


def test_the_character_layer_stays_premultiplied_until_it_is_small():
    colour = np.array([[[0.2, 0.4, 0.6]]])
    layer = premultiplied_rgba(colour * 0.5, np.array([[0.5]]))
    assert layer.tolist() == [[[26, 51, 77, 128]]]                      # 0.1, 0.2, 0.3, 0.5 × 255
    back = np.asarray(straight_image(layer)).astype(int)
    assert np.abs(back - [51, 102, 153, 128]).max() <= 1                 # 0.2, 0.4, 0.6 × 255 ± rounding
    assert premultiplied_rgba(np.zeros((1, 1, 3)), np.zeros((1, 1))).tolist() == [[[0, 0, 0, 0]]]
    # Colour above its coverage (a rounding overshoot) is clipped to it: still premultiplied.
    assert premultiplied_rgba(np.full((1, 1, 3), 0.9), np.full((1, 1), 0.4)).tolist() == [[[102] * 4]]
    # Scaled while premultiplied: an opaque red pixel beside a transparent one averages to a
    # half-covered pure red, not a dark fringe.
    pair = premultiplied_rgba(np.array([[[1.0, 0, 0], [0, 0, 0]]]), np.array([[1.0, 0.0]]))
    assert np.asarray(straight_image(pair, (1, 1))).tolist() == [[[255, 0, 0, 128]]]


@pytest.mark.parametrize("transparent", [False, True])
def test_gif_has_every_frame_and_keeps_the_duration(tmp_path, transparent):
    _write(tmp_path, transparent)
    gif = Image.open(tmp_path / "preview.gif")
    assert gif.n_frames == 8 and gif.size == (48, 48) and gif.info["loop"] == 0
    durations = []
    for i in range(8):
        gif.seek(i)
        durations.append(gif.info["duration"])
        rgba = np.asarray(gif.convert("RGBA"))
        corner, centre = rgba[2, 2], rgba[24, int((16 + 3 * i) * 48 / 64)]
        assert centre[3] == 255 and centre[0] > 200                      # the red disc, opaque
        assert corner[3] == (0 if transparent else 255)                  # floor or transparent
    assert sum(durations) == pytest.approx(8 / 24 * 1000, abs=10)        # 1/100 s steps, spread


def test_sprite_sheet_tiles_the_character_on_transparency(tmp_path):
    _write(tmp_path, transparent=False, sprite_size=32)
    atlas = json.loads((tmp_path / "sprites.json").read_text())
    sheet = Image.open(tmp_path / "sprites.png")
    assert sheet.mode == "RGBA" and sheet.size == (atlas["meta"]["size"]["w"], atlas["meta"]["size"]["h"])
    assert atlas["meta"]["image"] == "sprites.png"
    assert atlas["animations"] == {"walk": [f"walk/{k:04d}" for k in range(5)],
                                   "jump": [f"jump/{k:04d}" for k in range(3)]}
    assert [(t["name"], t["from"], t["to"]) for t in atlas["meta"]["frameTags"]] == [("walk", 0, 4), ("jump", 5, 7)]
    # The crop box: x 4..49 (±(0.04·35 + 2) px around 6..47), y 20..44 → 46 × 24 px, long side 32.
    w, h = atlas["frames"]["walk/0000"]["frame"]["w"], atlas["frames"]["walk/0000"]["frame"]["h"]
    assert max(w, h) == 32 and w > h
    alpha = np.asarray(sheet)[..., 3]
    seen = np.zeros(alpha.shape, bool)
    for name, entry in atlas["frames"].items():
        r = entry["frame"]
        assert entry["sourceSize"] == {"w": r["w"], "h": r["h"]} and entry["duration"] == 42
        assert not seen[r["y"]:r["y"] + r["h"], r["x"]:r["x"] + r["w"]].any()     # no overlap
        seen[r["y"]:r["y"] + r["h"], r["x"]:r["x"] + r["w"]] = True
        tile = alpha[r["y"]:r["y"] + r["h"], r["x"]:r["x"] + r["w"]]
        assert tile.max() == 255 and tile[:, 0].max() < 8                        # disc on transparency
    # The disc moves right: its centre of coverage moves right from tile to tile within a clip.
    centres = []
    for k in range(5):
        r = atlas["frames"][f"walk/{k:04d}"]["frame"]
        tile = alpha[r["y"]:r["y"] + r["h"], r["x"]:r["x"] + r["w"]].astype(float)
        centres.append((tile.sum(0) * np.arange(r["w"])).sum() / tile.sum())
    assert np.all(np.diff(centres) > 0)


@pytest.mark.skipif(not webm_available(), reason="PyAV's ffmpeg has no libvpx-vp9")
def test_webm_carries_an_alpha_plane(tmp_path):
    _write(tmp_path, transparent=False, webm=True)
    with av.open(str(tmp_path / "preview.webm")) as box:
        stream = box.streams.video[0]
        assert stream.codec_context.name == "vp9" and stream.metadata.get("alpha_mode") == "1"
        decoder = av.CodecContext.create("libvpx-vp9", "r")     # ffmpeg's own vp9 decoder drops alpha
        # demux ends with an empty packet, which flushes the decoder
        frames = [f for packet in box.demux(stream) for f in decoder.decode(packet)]
    assert len(frames) == 8
    rgba = frames[0].to_ndarray(format="rgba")
    assert frames[0].format.name == "yuva420p" and rgba.shape == (SIZE, SIZE, 4)
    assert rgba[32, 16, 3] > 240 and rgba[2, 2, 3] < 16               # the disc, transparency around


@pytest.mark.skipif(not webm_available(), reason="PyAV's ffmpeg has no libvpx-vp9")
def test_a_preview_writes_the_webm_only_on_request(tmp_path):
    from pipeline.config import RenderOptions
    from pipeline.render.preview import write_preview
    from pipeline.types import Animation, MotionParams
    from tools.synthetic import make_rig

    rig = make_rig("biped")
    J = rig.skeleton.num_joints
    still = np.zeros((4, J, 3), np.float32)
    motion = MotionParams(still, np.zeros((4, 3), np.float32), still.copy())
    anim = Animation(rig, motion, fps=24)
    default = write_preview(anim, tmp_path / "default", RenderOptions(size=64, supersample=1))
    asked = write_preview(anim, tmp_path / "asked", RenderOptions(size=64, supersample=1, webm=True))
    assert "preview.webm" not in default and not (tmp_path / "default" / "preview.webm").exists()
    assert {"preview.gif", "sprites.png", "sprites.json"} <= set(default)
    with av.open(str(asked["preview.webm"])) as box:
        assert sum(1 for _ in box.decode(video=0)) == 4


def test_the_sheet_is_compressed_row_by_row_as_its_tiles_arrive(tmp_path):
    clips = [ClipRange("walk", 0, 8)]
    writer = FormatWriter(clips, 24.0, gif_size=48, sprite_size=32, transparent=False)
    writer.set_crop(np.array([[6.0, 22.0], [47.0, 42.0]]), SIZE)
    frames = [_frame(t) for t in range(8)]
    writer.add(0, *frames[0])
    w, h, cols, rows = writer._sheet_grid
    assert cols * rows >= 8 and cols < 8
    for t in range(1, cols):
        writer.add(t, *frames[t])
    # The first row is in the PNG stream and its tiles are let go; the second waits for its tiles.
    assert writer._sheet_rows_done == 1 and not writer.tiles
    writer.add(cols, *frames[cols])
    assert writer._sheet_rows_done == 1 and list(writer.tiles) == [cols]
    for t in range(cols + 1, 8):
        writer.add(t, *frames[t])
    writer.write(tmp_path)
    sheet = np.asarray(Image.open(tmp_path / "sprites.png"))
    # The same pixels as pasting every tile into a transparent sheet.
    expected = np.zeros((rows * h, cols * w, 4), np.uint8)
    for i, (over, character) in enumerate(frames):
        x, y = (i % cols) * w, (i // cols) * h
        expected[y:y + h, x:x + w] = np.asarray(writer._tile(character))
    np.testing.assert_array_equal(sheet, expected)
