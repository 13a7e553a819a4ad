"""Reading uploaded drawings and masks safely.

Image headers are checked before any pixel is decoded, so a decompression bomb (a small file that
claims a huge canvas) is rejected without allocating it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from pipeline.errors import InputError


def _open_checked(path: Path, max_pixels: int) -> Image.Image:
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
    except InputError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise InputError("image_too_large", "image dimensions exceed the decompression limit",
                         field="file") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise InputError("unsupported_format", f"not a readable image ({exc.__class__.__name__})",
                         field="file") from None
    if w == 0 or h == 0:
        raise InputError("unsupported_format", "image has no pixels", field="file")
    return img


def load_image(path: str | Path, max_pixels: int = 40_000_000) -> np.ndarray:
    """Read a drawing as (H, W, 4) uint8 RGBA (alpha 255 where the file has none)."""
    img = _open_checked(Path(path), max_pixels)
    if img.mode in ("I;16", "I", "F"):
        arr = np.asarray(img, dtype=np.float64)
        arr = (255 * (arr - arr.min()) / max(float(np.ptp(arr)), 1e-9)).astype(np.uint8)
        img = Image.fromarray(arr)
    return np.asarray(img.convert("RGBA"), dtype=np.uint8).copy()


def load_mask(path: str | Path, shape: tuple[int, int], max_pixels: int = 40_000_000) -> np.ndarray:
    """Read an uploaded silhouette as (H, W) bool resized to ``shape`` = (H, W).

    White (or opaque, for RGBA masks with a meaningful alpha) is inside.
    """
    img = _open_checked(Path(path), max_pixels)
    rgba = np.asarray(img.convert("RGBA"))
    alpha = rgba[..., 3]
    if alpha.min() < 128 <= alpha.max():
        inside = alpha >= 128
    else:
        inside = np.asarray(img.convert("L")) >= 128
    if inside.shape != tuple(shape):
        pil = Image.fromarray(inside.astype(np.uint8) * 255)
        inside = np.asarray(pil.resize((shape[1], shape[0]), Image.Resampling.NEAREST)) >= 128
    return inside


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
