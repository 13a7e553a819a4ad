"""Reading uploaded drawings and masks safely, the way a person sees them.

Image headers are checked before any pixel is decoded, so a decompression bomb (a small file that
claims a huge canvas) is rejected without allocating it. Every image is turned upright by its EXIF
orientation (a phone stores a portrait photo as landscape pixels plus a tag), so every coordinate
the project reports or accepts is in the *displayed* frame. HEIC/HEIF (an iPhone's default) is read
through pillow-heif; 16-bit, palette, greyscale, CMYK and alpha images become 8-bit RGBA.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from pipeline.errors import InputError
from pipeline.io.png import write_png

try:  # HEIC/HEIF support is an optional plug-in of Pillow
    import pillow_heif

    pillow_heif.register_heif_opener()
    HEIF_AVAILABLE = True
except ImportError:  # pragma: no cover - pillow-heif is a declared dependency
    HEIF_AVAILABLE = False

# EXIF orientations 5–8 turn the stored picture by a quarter turn: width and height swap.
_QUARTER_TURN_ORIENTATIONS = (5, 6, 7, 8)
_EXIF_ORIENTATION_TAG = 0x0112


def exif_orientation(img: Image.Image) -> int:
    """The EXIF orientation tag (1–8; 1 = upright, also for images without one)."""
    try:
        value = int(img.getexif().get(_EXIF_ORIENTATION_TAG, 1))
    except (ValueError, TypeError, OSError, SyntaxError):
        return 1
    return value if 1 <= value <= 8 else 1


def displayed_size(img: Image.Image) -> tuple[int, int]:
    """(width, height) of ``img`` as shown, after its EXIF orientation."""
    w, h = img.size
    return (h, w) if exif_orientation(img) in _QUARTER_TURN_ORIENTATIONS else (w, h)


def _open_checked(path: Path, max_pixels: int) -> Image.Image:
    """Open, check the pixel budget from the header, decode and turn upright."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path)
            w, h = img.size
            if w * h > max_pixels:
                raise InputError("image_too_large",
                                 f"image is {w}×{h} = {w * h / 1e6:.1f} MP; the limit is "
                                 f"{max_pixels / 1e6:.1f} MP", field="file")
            img.load()
            upright = _upright(img)
    except InputError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise InputError("image_too_large", "image dimensions exceed the decompression limit",
                         field="file") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, EOFError, MemoryError) as exc:
        raise InputError("unsupported_format", f"not a readable image ({exc.__class__.__name__})",
                         field="file") from None
    if w == 0 or h == 0:
        raise InputError("unsupported_format", "image has no pixels", field="file")
    return upright


def _upright(img: Image.Image) -> Image.Image:
    """``img`` rotated/mirrored by its EXIF orientation (pillow-heif applies HEIF's own)."""
    if exif_orientation(img) == 1:
        return img
    return ImageOps.exif_transpose(img)


def _to_rgba(img: Image.Image) -> Image.Image:
    """Any Pillow mode → 8-bit RGBA. 16- and 32-bit greys are scaled by their bit depth (not
    stretched to their own range, so a pale 16-bit scan stays pale)."""
    if img.mode in ("I;16", "I;16B", "I;16L", "I;16N"):
        arr = np.asarray(img, dtype=np.uint16) >> 8
        img = Image.fromarray(arr.astype(np.uint8))
    elif img.mode in ("I", "F"):
        arr = np.asarray(img, dtype=np.float64)
        top = 65535.0 if arr.max() > 255 else 255.0  # 16-bit PNGs decode to mode I
        if img.mode == "F" and arr.max() <= 1.0:
            top = 1.0
        img = Image.fromarray(np.clip(arr / top * 255.0 + 0.5, 0, 255).astype(np.uint8))
    elif img.mode == "P" and "transparency" in img.info:
        img = img.convert("PA")
    return img.convert("RGBA")


def load_image(path: str | Path, max_pixels: int = 40_000_000) -> np.ndarray:
    """Read a drawing upright as (H, W, 4) uint8 RGBA (alpha 255 where the file has none)."""
    img = _open_checked(Path(path), max_pixels)
    return np.array(_to_rgba(img), dtype=np.uint8)  # one fresh, writable copy


def load_mask(path: str | Path, shape: tuple[int, int], max_pixels: int = 40_000_000) -> np.ndarray:
    """Read an uploaded silhouette upright as (H, W) bool resized to ``shape`` = (H, W).

    White (or opaque, for RGBA masks with a meaningful alpha) is inside.
    """
    rgba = np.asarray(_to_rgba(_open_checked(Path(path), max_pixels)))
    alpha = rgba[..., 3]
    if alpha.min() < 128 <= alpha.max():
        inside = alpha >= 128
    else:
        inside = rgba[..., :3].astype(np.float32).mean(axis=2) >= 128
    if inside.shape != tuple(shape):
        pil = Image.fromarray(inside.astype(np.uint8) * 255)
        inside = np.asarray(pil.resize((shape[1], shape[0]), Image.Resampling.NEAREST)) >= 128
    return inside


def save_mask(path: str | Path, mask: np.ndarray) -> None:
    """Write an (H, W) bool silhouette as a greyscale PNG, white inside."""
    write_png(path, mask.astype(np.uint8) * 255)


def resize_long_side(image: np.ndarray, long_side: int) -> tuple[np.ndarray, float]:
    """Resize (H, W, C) uint8 so its long side is ``long_side``; returns (image, scale new/old)."""
    h, w = image.shape[:2]
    scale = long_side / max(h, w)
    if abs(scale - 1.0) < 1e-6:
        return image, 1.0
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    resample = Image.Resampling.LANCZOS if scale < 1 else Image.Resampling.BICUBIC
    out = np.asarray(Image.fromarray(image).resize(size, resample))
    return out, size[0] / w

