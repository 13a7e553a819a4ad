"""Rigs of the real example drawings and of the programmatic sketches, built once per session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.config import AnimateOptions
from pipeline.rigging.drawing import rig_drawing
from pipeline.shape.image_io import load_image
from tests.pipeline.rigging import sketches

# The shared data folder sits next to the repository checkout.
DRAWINGS = Path(__file__).resolve().parents[4] / "shared" / "data" / "drawings"
REAL = ("char1", "char2", "char4")


def load_annotation(name: str) -> tuple[list[str], np.ndarray, float]:
    """(joint names, (N, 2) annotated pixels, character height in pixels) of a real example."""
    cfg = yaml.safe_load((DRAWINGS / name / "char_cfg.yaml").read_text())
    names = [j["name"] for j in cfg["skeleton"]]
    pts = np.array([j["loc"] for j in cfg["skeleton"]], float)
    return names, pts, float(cfg["height"])


@pytest.fixture(scope="session")
def real_rigs():
    if not DRAWINGS.is_dir():
        pytest.skip("example drawings are not available")
    out = {}
    for name in REAL:
        image = load_image(DRAWINGS / name / "texture.png")
        out[name] = (image, rig_drawing(image, AnimateOptions()))
    return out


@pytest.fixture(scope="session")
def sketch_rigs():
    out = {}
    for make in sketches.ALL:
        sk = make()
        out[sk.name] = (sk, rig_drawing(sk.image, AnimateOptions()))
    return out


def input_pixels(dr) -> np.ndarray:
    """(J, 2) joint pixels of a `DrawingRig` in the input image's pixels."""
    return dr.input_joint_pixels()


def joint_errors(name: str, dr) -> dict[str, tuple[float, float]]:
    """Annotated joint → (distance to the nearest joint, to the nearest end joint) / height."""
    names, gt, height = load_annotation(name)
    px = input_pixels(dr)
    ends = px[_end_joints(dr.rig.skeleton)]
    out = {}
    for n, g in zip(names, gt):
        out[n] = (float(np.linalg.norm(px - g, axis=1).min() / height),
                  float(np.linalg.norm(ends - g, axis=1).min() / height))
    return out


def _end_joints(skeleton) -> np.ndarray:
    has_child = np.zeros(skeleton.num_joints, bool)
    has_child[skeleton.parents[1:]] = True
    return np.nonzero(~has_child)[0]
