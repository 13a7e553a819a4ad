"""The guidance interface: a backend scores rendered frames against the prompt.

A backend turns a differentiable clip of rendered frames into a scalar proxy loss whose gradient
w.r.t. the frames is the guidance signal (score distillation), plus a few numbers for the loss
curves. Backends that need no pictures (`none`) say so, and the optimizer skips rendering.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import torch


@dataclass
class GuidanceOutput:
    """loss: scalar tensor, differentiable w.r.t. the frames; stats: floats for the history."""

    loss: torch.Tensor
    stats: dict[str, float] = field(default_factory=dict)


class Guidance(ABC):
    """One guidance backend.

    ``needs_frames``: whether `__call__` wants rendered frames; ``num_frames`` and ``render_size``:
    how many frames (evenly spaced over the clip) at which square resolution.
    """

    name: str = ""
    needs_frames: bool = True
    num_frames: int = 16
    render_size: int = 256
    device: torch.device = torch.device("cpu")

    @abstractmethod
    def __call__(self, frames: torch.Tensor | None, prompt: str, generator: torch.Generator,
                 progress: float = 0.0) -> GuidanceOutput:
        """Score a clip.

        frames: (N, 3, H, W) RGB in [0, 1] (None when ``needs_frames`` is False); prompt: the text;
        generator: seeded, on the backend's device, for noise and timesteps; progress: u ∈ [0, 1],
        the fraction of the optimisation done (for schedules).
        """
