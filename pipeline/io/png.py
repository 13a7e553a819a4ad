"""PNG encoding for every picture a job writes: one zlib level, one atomic write.

Level 3 takes about half the time of PIL's default 6 for files about 15 % larger (a sprite sheet
of 48 tiles: 0.11 s against 0.23 s); pictures of a job are written once and read a few times, so
time wins. The GLB's texture, shipped to every viewer, keeps level 6.
"""

from __future__ import annotations

import io
import weakref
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
