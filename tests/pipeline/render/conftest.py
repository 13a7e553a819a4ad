import math
from pathlib import Path

import pytest
import torch

from pipeline.render.camera import Cameras, look_at

ARTIFACTS = Path(__file__).resolve().parents[3] / "test-artifacts" / "render"


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS


def front_camera(distance: float, fov_deg: float = 40.0, dtype=torch.float32) -> Cameras:
    """One camera on +Z looking at the origin."""
    eye = torch.tensor([[[0.0, 0.0, distance]]], dtype=dtype)
    return Cameras(look_at(eye, torch.zeros_like(eye)), eye, math.radians(fov_deg))
