"""The preview in the formats games and web pages use: an animated GIF, a sprite sheet with its
frame atlas, and a WebM with alpha.

All three come from the same render pass as preview.mp4 (`pipeline.render.preview`): each frame
arrives once, as the picture over the floor and as the character alone (colour premultiplied by
coverage), and is downscaled here and kept small (palette GIF frames, sprite tiles), so memory
stays bounded for ten long clips.

- ``preview.gif``: every clip in sequence, looping; over the floor, or with a transparent
  background (``RenderOptions.transparent``: one palette entry transparent, coverage cut at 50 %).
- ``sprites.png`` + ``sprites.json``: the character alone on a transparent background, one tile
  per frame, rows filled left to right; every tile is the same box of the frame (the region the
  character covers over the whole preview, one camera), so a sprite keeps its size and its
  ground point from frame to frame and clip to clip; the atlas is TexturePacker's "JSON (Hash)" layout that
  Phaser, PixiJS and Cocos read (``frames`` by name with ``frame`` rectangles, ``meta.size``),
  plus ``animations`` (clip → frame names) and Aseprite-style ``frameTags`` and per-frame
  ``duration`` (ms).
- ``preview.webm``: VP9 with an alpha plane (yuva420p), when PyAV's ffmpeg has libvpx.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np
from PIL import Image

from pipeline.io.files import write_atomic
from pipeline.io.png import PngRows

MAX_GIF_FRAMES = 480          # more frames are thinned evenly (a GIF of ten long clips stays small)
MAX_SHEET_SIDE = 4096         # the texture size every WebGL implementation supports
CROP_MARGIN = 0.04            # of the character box's long side, kept around it in sprite tiles
GIF_ALPHA_CUT = 0.5           # coverage above which a transparent GIF's pixel is opaque


def premultiplied_rgba(colour: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """(H, W, 3) colour premultiplied by ``alpha`` (H, W), floats in [0, 1] → (H, W, 4) uint8,
    still premultiplied: the character layer `FormatWriter.add` takes (PIL's "RGBa" mode)."""
    a = np.clip(alpha, 0.0, 1.0)[..., None]
    out = np.concatenate([np.clip(colour, 0.0, a), a], axis=-1)
    return (out * 255 + 0.5).astype(np.uint8)


def shrink(img: Image.Image, size: int | tuple[int, int]) -> Image.Image:
    """Scale to ``size`` (a side, or (width, height)): area averaging down (an exact factor is
    PIL's `reduce`, the cheapest), bilinear up."""
    wh = (size, size) if isinstance(size, int) else size
    if img.size == wh:
        return img
    w, h = img.size
    k = w // wh[0]
    if k > 1 and (w, h) == (wh[0] * k, wh[1] * k):
        return img.reduce(k)
    down = wh[0] <= w and wh[1] <= h
    return img.resize(wh, Image.Resampling.BOX if down else Image.Resampling.BILINEAR)


def straight_image(character: np.ndarray, size: int | tuple[int, int] | None = None) -> Image.Image:
    """The premultiplied character layer (H, W, 4) uint8, scaled to ``size`` while premultiplied
    (no dark fringe bleeds in from transparent pixels), then un-premultiplied: an RGBA image."""
    img = Image.fromarray(np.ascontiguousarray(character), "RGBa")
    if size is not None:
        img = shrink(img, size)
    return img.convert("RGBA")


@dataclass
class ClipRange:
    name: str
    start: int            # first preview frame
    count: int


@dataclass
class FormatWriter:
    """Collects frames of the preview pass and writes the GIF, the sprite sheet and the WebM.

    clips: the preview's clips (their preview-frame ranges); fps: the preview's frame rate.
    """

    clips: list[ClipRange]
    fps: float
    gif_size: int
    sprite_size: int
    transparent: bool
    webm_size: int = 0                      # 0: no WebM
    # The frames' region the character covers over the whole preview (x0, y0, x1, y1 pixels):
    # every sprite tile is this box, scaled so its long side is `sprite_size`.
    crop: tuple[int, int, int, int] | None = None
    gif_frames: list[Image.Image] = field(default_factory=list)
    tiles: dict[int, Image.Image] = field(default_factory=dict)      # arrived, their sheet row not yet written
    _webm: "_WebmStream | None" = None
    _tile_set: set[int] = field(default_factory=set)
    _sheet_order: list[int] = field(default_factory=list)           # preview frame of each tile, sheet order
    _sheet: PngRows | None = None                                    # opened at the first tile
    _sheet_grid: tuple[int, int, int, int] = (0, 0, 0, 0)            # tile w, h; columns, rows
    _sheet_rows_done: int = 0

    def __post_init__(self) -> None:
        self._sheet_order = [t for _, _, t in self.sprite_frames()]
        self._tile_set = set(self._sheet_order)

    def tile_size(self, frame_size: int) -> tuple[int, int]:
        """(width, height) of a sprite tile: the crop box, its long side `sprite_size`."""
        x0, y0, x1, y1 = self.crop or (0, 0, frame_size, frame_size)
        scale = self.sprite_size / max(x1 - x0, y1 - y0)
        return max(1, round((x1 - x0) * scale)), max(1, round((y1 - y0) * scale))

    def _tile(self, rgba: np.ndarray) -> Image.Image:
        x0, y0, x1, y1 = self.crop or (0, 0, rgba.shape[1], rgba.shape[0])
        return straight_image(rgba[y0:y1, x0:x1], self.tile_size(rgba.shape[0]))

    @property
    def total(self) -> int:
        return sum(c.count for c in self.clips)

    def gif_step(self) -> int:
        return max(1, math.ceil(self.total / MAX_GIF_FRAMES))

    def sprite_step(self) -> int:
        """Every n-th frame of each clip goes on the sheet, so it fits `MAX_SHEET_SIDE`."""
        capacity = (MAX_SHEET_SIDE // self.sprite_size) ** 2
        return max(1, math.ceil(self.total / capacity))

    def sprite_frames(self) -> list[tuple[str, int, int]]:
        """(clip name, frame within the clip, preview frame) of every tile, in sheet order."""
        step = self.sprite_step()
        return [(c.name, k, c.start + k) for c in self.clips for k in range(0, c.count, step)]

    def set_crop(self, points: np.ndarray, frame_size: int) -> None:
        """The sprite box from the character's projected points over the whole preview, (N, 2)
        pixel coordinates, with a margin, clamped to the frame."""
        lo, hi = points.min(0), points.max(0)
        margin = CROP_MARGIN * float((hi - lo).max()) + 2
        x0, y0 = (max(0, int(math.floor(v - margin))) for v in lo)
        x1, y1 = (min(frame_size, int(math.ceil(v + margin))) for v in hi)
        self.crop = (x0, y0, x1, y1) if x1 - x0 >= 2 and y1 - y0 >= 2 else None

    def open_webm(self, path: Path) -> None:
        if self.webm_size:
            self._webm = _WebmStream.open(path, self.webm_size, self.fps)

    def add(self, t: int, over_floor: np.ndarray, character: np.ndarray) -> None:
        """Preview frame ``t``: (H, W, 3) uint8 over the floor, and the character alone (H, W, 4)
        uint8 with its colour premultiplied by coverage. Everything is scaled down before it is
        un-premultiplied or quantised, so the per-frame cost is that of the small pictures."""
        if t % self.gif_step() == 0:
            self.gif_frames.append(_gif_frame(character, over_floor, self.gif_size, self.transparent))
        if t in self._tile_set:
            self.tiles[t] = self._tile(character)
            self._compress_finished_sheet_rows()
        if self._webm is not None:
            self._webm.write(np.asarray(straight_image(character, self.webm_size)))

    def write(self, out_dir: Path) -> dict[str, Path]:
        """Every file: the GIF, the sprite sheet and its atlas, the WebM when one was opened."""
        paths: dict[str, Path] = {}
        for write in self.writers(out_dir):
            paths.update(write())
        return paths

    def writers(self, out_dir: Path) -> list[Callable[[], dict[str, Path]]]:
        """`write`'s independent parts, each returning {name: path}, to run side by side (their
        encoders release the GIL)."""
        out_dir = Path(out_dir)
        parts: list[Callable[[], dict[str, Path]]] = [
            lambda: {"preview.gif": self._write_gif(out_dir / "preview.gif")},
            lambda: self._write_sheet(out_dir / "sprites.png", out_dir / "sprites.json")]
        webm = self._webm
        if webm is not None:
            parts.append(lambda: {"preview.webm": webm.close()})
        return parts

    def abort(self) -> None:
        if self._webm is not None:
            self._webm.abort()

    # --------------------------------------------------------------------- GIF

    def _write_gif(self, path: Path) -> Path:
        # GIF delays are in 1/100 s: keep the clip's duration by spreading the rounding.
        delay = 1000.0 * self.gif_step() / self.fps
        durations = [int(round(delay * (i + 1) / 10) * 10 - round(delay * i / 10) * 10)
                     for i in range(len(self.gif_frames))]
        buf = io.BytesIO()
        first, *rest = self.gif_frames
        extra = {"transparency": 0, "disposal": 2} if self.transparent else {"disposal": 1}
        first.save(buf, format="GIF", save_all=True, append_images=rest, loop=0,
                   duration=[max(d, 10) for d in durations], optimize=False, **extra)
        write_atomic(path, buf.getvalue())
        return path

    # --------------------------------------------------------------------- sprite sheet

    def sheet_layout(self, tile: tuple[int, int]) -> tuple[int, int]:
        """(columns, rows) of a sheet of ``tile`` (w, h) tiles that is about square."""
        n = len(self.sprite_frames())
        cols = max(1, min(n, round(math.sqrt(n * tile[1] / tile[0]))))
        return cols, math.ceil(n / cols)

    def _compress_finished_sheet_rows(self) -> None:
        """Compress each row of the sheet whose tiles have all arrived (`PngRows`), and let those
        tiles go: the PNG is written while the preview is drawn, not after it."""
        if self._sheet is None:
            w, h = next(iter(self.tiles.values())).size
            cols, rows = self.sheet_layout((w, h))
            self._sheet, self._sheet_grid = PngRows(cols * w, rows * h, 4), (w, h, cols, rows)
        w, h, cols, _ = self._sheet_grid
        while True:
            row = self._sheet_order[self._sheet_rows_done * cols:(self._sheet_rows_done + 1) * cols]
            if not row or any(t not in self.tiles for t in row):
                return
            band = np.zeros((h, cols * w, 4), np.uint8)                  # a short last row: transparent
            for k, t in enumerate(row):
                band[:, k * w:(k + 1) * w] = np.asarray(self.tiles.pop(t))
            self._sheet.write(band)
            self._sheet_rows_done += 1

    def _write_sheet(self, png: Path, atlas: Path) -> dict[str, Path]:
        if self._sheet is None:
            raise ValueError("no sprite tile was drawn")
        w, h, cols, rows = self._sheet_grid
        frames: dict[str, dict] = {}
        animations: dict[str, list[str]] = {}
        tags = []
        duration = int(round(1000.0 * self.sprite_step() / self.fps))
        for i, (clip, k, _) in enumerate(self.sprite_frames()):
            x, y = (i % cols) * w, (i // cols) * h
            key = f"{clip}/{k:04d}"
            frames[key] = {"frame": {"x": x, "y": y, "w": w, "h": h}, "rotated": False,
                           "trimmed": False, "spriteSourceSize": {"x": 0, "y": 0, "w": w, "h": h},
                           "sourceSize": {"w": w, "h": h}, "duration": duration}
            if clip not in animations:
                tags.append({"name": clip, "from": i, "to": i, "direction": "forward"})
            animations.setdefault(clip, []).append(key)
            tags[-1]["to"] = i
        write_atomic(png, self._sheet.finish())       # rows whose tiles never came stay transparent
        doc = {"frames": frames, "animations": animations,
               "meta": {"app": "sketch2motion", "version": "1.0", "image": png.name,
                        "format": "RGBA8888", "size": {"w": cols * w, "h": rows * h}, "scale": "1",
                        "fps": self.fps / self.sprite_step(), "frameTags": tags}}
        write_atomic(atlas, json.dumps(doc, indent=1).encode())
        return {png.name: png, atlas.name: atlas}


def _gif_frame(character: np.ndarray, over_floor: np.ndarray, size: int, transparent: bool) -> Image.Image:
    """One palette frame: the frame over the floor, quantised; transparent: index 0 is the
    background and the character gets the other 255 colours. Fast octree quantisation: 15×
    cheaper than median cut per frame for about half a level more error
    (measured on 48 preview frames at 256²: 0.8 against 12 ms, mean error 1.45 against 1.01 levels)."""
    if not transparent:
        img = shrink(Image.fromarray(over_floor), size)
        return img.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    arr = np.asarray(straight_image(character, size))
    opaque = arr[..., 3] >= int(255 * GIF_ALPHA_CUT)
    rgb = Image.fromarray(np.ascontiguousarray(arr[..., :3]))
    pal = rgb.quantize(colors=255, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    index = np.asarray(pal).astype(np.int16) + 1                    # 1..255: the character
    index[~opaque] = 0
    out = Image.fromarray(index.astype(np.uint8), "P")
    palette = (pal.getpalette() or [])[:255 * 3]
    out.putpalette([0, 0, 0] + palette + [0, 0, 0] * (255 - len(palette) // 3))
    out.info["transparency"] = 0
    return out


class _WebmStream:
    """VP9 + alpha (yuva420p) WebM through PyAV, written to a temporary name and renamed."""

    def __init__(self, box, stream, tmp: Path, path: Path):
        self.box, self.stream, self.tmp, self.path, self.count = box, stream, tmp, path, 0

    @staticmethod
    def available() -> bool:
        import av  # noqa: PLC0415

        return "libvpx-vp9" in av.codecs_available

    @classmethod
    def open(cls, path: Path, size: int, fps: float) -> "_WebmStream":
        import av  # noqa: PLC0415

        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        box = av.open(str(tmp), mode="w", format="webm")
        rate = Fraction(fps).limit_denominator(1001)
        stream = box.add_stream("libvpx-vp9", rate=rate,
                                options={"deadline": "realtime", "cpu-used": "8", "crf": "32",
                                         "b": "0", "auto-alt-ref": "0"})
        stream.width = stream.height = size
        stream.pix_fmt = "yuva420p"
        stream.time_base = 1 / rate
        return cls(box, stream, tmp, path)

    def write(self, rgba: np.ndarray) -> None:
        import av  # noqa: PLC0415

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgba), format="rgba")
        frame = frame.reformat(format="yuva420p")
        frame.pts = self.count
        for packet in self.stream.encode(frame):
            self.box.mux(packet)
        self.count += 1

    def close(self) -> Path:
        try:
            for packet in self.stream.encode():
                self.box.mux(packet)
            self.box.close()
            os.replace(self.tmp, self.path)
        finally:
            self.tmp.unlink(missing_ok=True)
        return self.path

    def abort(self) -> None:
        try:
            self.box.close()
        finally:
            self.tmp.unlink(missing_ok=True)


def webm_available() -> bool:
    """Whether this PyAV build can write VP9 (the WebM is skipped without it)."""
    try:
        return _WebmStream.available()
    except ImportError:
        return False
