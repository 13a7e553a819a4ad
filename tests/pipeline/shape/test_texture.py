"""Rim texture: the outline stroke does not wrap onto the inflated mesh's rim; interior strokes stay."""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.shape.inflate import inflate
from pipeline.shape.silhouette import silhouette_from_rgba
from pipeline.shape.texture import rim_clean_texture

FILL = np.array([200, 170, 120])


def _drawing():
    """Paper, a filled ellipse with a 5 px black outline, and a black eye stroke inside."""
    img = np.full((400, 500, 3), 245, np.uint8)
    cv2.ellipse(img, (250, 200), (170, 120), 0, 0, 360, FILL.tolist(), -1)
    cv2.ellipse(img, (250, 200), (170, 120), 0, 0, 360, (15, 15, 15), 5)
    cv2.circle(img, (200, 170), 8, (15, 15, 15), -1)
    return img


def _sample(texture, uv):
    h, w = texture.shape[:2]
    u = np.clip(np.round(uv[:, 0] * w - 0.5).astype(int), 0, w - 1)
    v = np.clip(np.round(uv[:, 1] * h - 0.5).astype(int), 0, h - 1)
    return texture[v, u].astype(np.float64)


def test_rim_texels_show_the_fill_and_interior_strokes_stay_dark():
    rgb = _drawing()
    mask = silhouette_from_rgba(np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)]))
    mesh = inflate(mask, face_budget=3000)
    rim = mesh.front & (mesh.half_depth < 1e-9)
    assert rim.sum() > 50
    before = _sample(rgb, mesh.uv[rim]).mean()
    tex = rim_clean_texture(rgb, mask)
    rim_colour = _sample(tex, mesh.uv[rim]).mean(axis=0)
    assert before < 0.6 * FILL.mean()                      # the defect: the rim samples the ink
    assert np.abs(rim_colour - FILL).max() < 20            # fixed: it samples the fill colour
    assert tex[170, 200].max() < 40                        # the eye is untouched
    assert np.array_equal(tex[200, 250], rgb[200, 250])    # and so is the plain interior
