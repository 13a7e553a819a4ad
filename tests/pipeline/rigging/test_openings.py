"""Openings in a drawing: paper enclosed by strokes is body, unless a mask leaves it open."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_fill_holes

from pipeline.config import AnimateOptions
from pipeline.rigging.drawing import rig_drawing
from pipeline.shape.silhouette import mask_iou
from tests.pipeline.rigging import sketches

OPTIONS = AnimateOptions(rig={"face_budget": 2000})


@pytest.fixture(scope="module")
def chair():
    return sketches.chair()


def _genus(rig) -> int:
    mesh = trimesh.Trimesh(rig.mesh.vertices, rig.mesh.faces, process=True)
    assert mesh.is_watertight
    return int(round((2 - mesh.euler_number) / 2))


def test_a_mask_with_openings_is_meshed_with_them(chair):
    """The chair's back has two openings between its slats (genus 2): given as a mask they stay
    open through the inflated mesh, and the skeleton is still a tree with every weight valid."""
    _, hierarchy = cv2.findContours(chair.mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    assert (hierarchy[0][:, 3] >= 0).sum() == 2                   # the truth has two openings
    drawn = rig_drawing(chair.image, OPTIONS, mask=chair.mask)
    assert _genus(drawn.rig) == 2
    parents = drawn.rig.skeleton.parents
    assert (parents[1:] < np.arange(1, len(parents))).all()
    np.testing.assert_allclose(drawn.rig.skin_weights.sum(1), 1.0, atol=1e-5)


def test_strokes_alone_fill_the_openings(chair):
    """Without a mask the enclosed paper is body (README: a chair's open back and a penguin's
    belly have the same outline): one solid piece, the openings' area counted in."""
    drawn = rig_drawing(chair.image, OPTIONS)
    assert _genus(drawn.rig) == 0
    truth = cv2.resize(binary_fill_holes(chair.mask).astype(np.uint8), drawn.mask.shape[::-1],
                       interpolation=cv2.INTER_NEAREST).astype(bool)
    assert mask_iou(drawn.mask, truth) > 0.9
