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
