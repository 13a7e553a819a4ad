"""`none`: no diffusion prior. The optimizer then runs physics-only refinement of the initial
motion (the default, and the path that needs no GPU and no model weights)."""

from __future__ import annotations

import torch

from pipeline.guidance.base import Guidance, GuidanceOutput


class NoGuidance(Guidance):
    name = "none"
    needs_frames = False

    def __call__(self, frames: torch.Tensor | None, prompt: str, generator: torch.Generator,
                 progress: float = 0.0) -> GuidanceOutput:
        return GuidanceOutput(torch.zeros(()), {})
