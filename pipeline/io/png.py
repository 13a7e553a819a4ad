"""PNG encoding for every picture a job writes: one zlib level, one atomic write.

Level 3 takes about half the time of PIL's default 6 for files about 15 % larger (a sprite sheet
of 48 tiles: 0.11 s against 0.23 s); pictures of a job are written once and read a few times, so
time wins. The GLB's texture, shipped to every viewer, keeps level 6.
"""

from __future__ import annotations

import io
import struct
import weakref
import zlib
from pathlib import Path

import numpy as np
from PIL import Image

from pipeline.io.files import write_atomic

JOB_PICTURE_LEVEL = 3
SHIPPED_TEXTURE_LEVEL = 6


def png_bytes(image: np.ndarray | Image.Image, level: int = JOB_PICTURE_LEVEL) -> bytes:
    """(H, W), (H, W, 3) or (H, W, 4) uint8, or a PIL image → PNG bytes."""
    img = image if isinstance(image, Image.Image) else Image.fromarray(np.asarray(image, np.uint8))
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False, compress_level=level)
    return buf.getvalue()


def write_png(path: Path | str, image: np.ndarray | Image.Image, level: int = JOB_PICTURE_LEVEL) -> Path:
    """Encode and write atomically (a reader never sees half a file). Returns the path."""
    path = Path(path)
    write_atomic(path, png_bytes(image, level))
    return path


class PngRows:
    """A PNG encoded a band of rows at a time, as the rows become known: the sprite sheet is
    compressed tile row by tile row while the preview is still being drawn, not all at the end.

    Every row has filter type 0 (none): on the sprite sheet's mostly transparent tiles zlib
    alone gives a smaller file than PIL's adaptive filters in well under half the time (48 tiles:
    534 against 548 KiB, 33 against 82 ms). ``channels``: 1 grey, 3 RGB, 4 RGBA (8 bits).
    """

    _COLOUR_TYPE = {1: 0, 3: 2, 4: 6}

    def __init__(self, width: int, height: int, channels: int = 4, level: int = JOB_PICTURE_LEVEL):
        if channels not in self._COLOUR_TYPE or width < 1 or height < 1:
            raise ValueError(f"cannot encode {width}×{height}×{channels}")
        self.width, self.height, self.channels = int(width), int(height), int(channels)
        self.rows_written = 0
        self._zip = zlib.compressobj(level)
        self._parts: list[bytes] = []

    def write(self, rows: np.ndarray) -> None:
        """The next rows, top first: (h, width, channels) uint8 (or (h, width) for grey)."""
        rows = np.asarray(rows)
        h = rows.shape[0]
        shape = (h, self.width) if rows.ndim == 2 and self.channels == 1 else (h, self.width, self.channels)
        if rows.dtype != np.uint8 or rows.shape != shape or self.rows_written + h > self.height:
            raise ValueError(f"rows {rows.shape} {rows.dtype} do not continue a {self.width}×{self.height}"
                             f"×{self.channels} PNG at row {self.rows_written}")
        lines = np.zeros((h, 1 + self.width * self.channels), np.uint8)         # a 0 (no filter) byte per row
        lines[:, 1:] = rows.reshape(h, -1)
        self._parts.append(self._zip.compress(lines.tobytes()))
        self.rows_written += h

    def finish(self) -> bytes:
        """The whole file; the rows not written are zeros (transparent black for RGBA)."""
        missing = self.height - self.rows_written
        if missing:
            self.write(np.zeros((missing, self.width, self.channels), np.uint8))
        self._parts.append(self._zip.flush())
        header = struct.pack(">IIBBBBB", self.width, self.height, 8, self._COLOUR_TYPE[self.channels], 0, 0, 0)
        return b"".join([b"\x89PNG\r\n\x1a\n", _chunk(b"IHDR", header), _chunk(b"IDAT", b"".join(self._parts)),
                         _chunk(b"IEND", b"")])


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


# The PNG file each texture array was decoded from, by the array's identity: every stage reads
# rig.glb and the render stage writes its texture into animation.glb again, which would encode it
# a second time (about 0.1 s for a drawing's texture). Read-only arrays only (PIL's decoded
# pictures are), so their pixels are still those of the file.
_DECODED: dict[int, tuple[weakref.ref, bytes]] = {}


def remember_decoded_png(image: np.ndarray, data: bytes) -> None:
    """Keep ``data``, the PNG file that read-only ``image`` was decoded from, while ``image`` lives."""
    if image.flags.writeable:
        return
    key = id(image)

    def forget(_: weakref.ref) -> None:
        _DECODED.pop(key, None)

    _DECODED[key] = (weakref.ref(image, forget), data)


def png_of(image: np.ndarray, level: int = JOB_PICTURE_LEVEL) -> bytes:
    """PNG bytes of ``image``: the file it was decoded from when `remember_decoded_png` kept it
    (the same pixels: PNG is lossless), else a fresh encoding at ``level``."""
    kept = _DECODED.get(id(image))
    if kept is not None and kept[0]() is image and not image.flags.writeable:
        return kept[1]
    return png_bytes(image, level)
