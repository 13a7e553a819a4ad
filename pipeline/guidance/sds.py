"""Score-distillation arithmetic shared by the diffusion backends (pure tensor functions).

Latent videos are (B, C, N, h, w): B clips, C latent channels, N frames.
"""

from __future__ import annotations

import torch

from pipeline.errors import ShapeError


def sample_timestep(num_train_timesteps: int, t_min: float, t_max: float,
                    generator: torch.Generator) -> int:
    """τ uniformly in [t_min, t_max] of the training schedule, as an integer step."""
    lo = int(round(t_min * (num_train_timesteps - 1)))
    hi = max(int(round(t_max * (num_train_timesteps - 1))), lo)
    return int(torch.randint(lo, hi + 1, (1,), generator=generator, device=generator.device).item())


def add_noise(z: torch.Tensor, noise: torch.Tensor, alpha_bar: float) -> torch.Tensor:
    """z_τ = √ᾱ_τ · z + √(1 − ᾱ_τ) · ε (the forward diffusion process)."""
    return alpha_bar ** 0.5 * z + (1 - alpha_bar) ** 0.5 * noise


def sds_weight(alpha_bar: float) -> float:
    """w(τ) = 1 − ᾱ_τ, DreamFusion's weighting."""
    return 1.0 - alpha_bar


def cfg_combine(eps_uncond: torch.Tensor, eps_text: torch.Tensor, scale: float) -> torch.Tensor:
    """Classifier-free guidance: ε̂ = ε_u + s (ε_text − ε_u)."""
    return eps_uncond + scale * (eps_text - eps_uncond)


def split_residual(delta: torch.Tensor, frame_dim: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """Δε → (Δε_appear, Δε_motion): the temporal mean, broadcast over frames, and the per-frame
    deviation from it (so Δε_motion sums to zero over frames and the two add up to Δε).

    delta: (B, C, N, h, w) with frames on ``frame_dim``. Returns two tensors of the same shape.
    """
    if delta.ndim != 5:
        raise ShapeError(f"delta: expected (B, C, N, h, w), got {tuple(delta.shape)}")
    appear = delta.mean(dim=frame_dim, keepdim=True).expand_as(delta)
    return appear, delta - appear


def mosds_gradient(eps_pred: torch.Tensor, noise: torch.Tensor, weight: float,
                   lambda_appear: float, lambda_motion: float) -> torch.Tensor:
    """∇_z L_MoSDS = w(τ) (λ_appear Δε_appear + λ_motion Δε_motion), Δε = ε̂ − ε.

    eps_pred, noise: (B, C, N, h, w). Non-finite entries become 0 (one bad pixel must not poison
    the skeleton). Returns (B, C, N, h, w).
    """
    appear, motion = split_residual(eps_pred - noise)
    grad = weight * (lambda_appear * appear + lambda_motion * motion)
    return torch.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)


def proxy_loss(z: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
    """½ ‖z − z_target‖² with z_target = (z − ∇).detach(), so d loss / d z = ∇ exactly.

    z: latents with the graph to the skeleton; grad: the same shape, treated as a constant.
    """
    target = (z - grad).detach()
    return 0.5 * ((z - target) ** 2).sum()
