"""Mesh texture from a drawing, without the outline stroke on the rim.

The inflated mesh's front and back sheets meet at the silhouette, so their rim vertices sample the
drawing exactly where the outline stroke is: every character would wear a dark seam round its
edge. Here the outline ink in a band along the mask border (and everything outside the mask,
which bilinear filtering also reads) is replaced by the nearest clean interior colour. Interior
strokes (eyes, mouths, patterns) lie deeper than the band or do not touch the border, so they stay.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from pipeline.shape.silhouette import ink_darkness


def outline_band(rgb: np.ndarray, mask: np.ndarray, band_fraction: float = 0.03) -> np.ndarray:
    """(H, W, 3) uint8, (H, W) bool → (H, W) bool pixels of the outline stroke inside ``mask``.

    Outline ink = ink pixels at most ``band_fraction`` of the long side from the border that are
    connected through such ink to the border itself, grown by one pixel for the stroke's soft edge.
    """
    band = max(2.0, band_fraction * max(mask.shape))
    darkness, thresh = ink_darkness(rgb)
    # Half the ink threshold also takes the stroke's anti-aliased fringe.
    ink = darkness > 0.5 * min(thresh, 1.0)
    d_in = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    near = ink & mask & (d_in <= band)
    n, comp = cv2.connectedComponents(near.astype(np.uint8), connectivity=8)
    touching = np.unique(comp[near & (d_in <= 2.5)])
    outline = np.isin(comp, touching[touching > 0])
    grown = cv2.dilate(outline.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return grown & mask & (d_in <= band + 1)


def rim_clean_texture(rgb: np.ndarray, mask: np.ndarray, band_fraction: float = 0.03) -> np.ndarray:
    """(H, W, 3) uint8 drawing, (H, W) bool silhouette → (H, W, 3) uint8 texture whose outline
    band and exterior hold the nearest interior colour (softened, so the fill shows no streaks)."""
    replace = outline_band(rgb, mask, band_fraction) | ~mask
    clean = mask & ~replace
    if not clean.any():  # all ink (a stick figure): nothing better to fill with
        return rgb.copy()
    _, (iy, ix) = ndimage.distance_transform_edt(~clean, return_indices=True)
    filled = rgb[iy, ix]
    sigma = max(1.0, 0.004 * max(mask.shape))
    soft = cv2.GaussianBlur(filled, (0, 0), sigma)
    out = rgb.copy()
    out[replace] = soft[replace]
    return out
