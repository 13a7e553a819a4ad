"""`render_frames`: the differentiable renderer's public entry point (frames × views)."""

from __future__ import annotations

import torch

from pipeline.render.camera import Cameras
from pipeline.render.shading import Layers, Lighting, Material, shade_layers


def render_layers(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
                  size: int | tuple[int, int], *, material: Material | None = None,
                  lighting: Lighting = Lighting(), supersample: int = 1, soft_edges: bool = True,
                  sigma: float = 0.4, cull_backfaces: bool = False, keep_faces: bool = True,
                  device: str | torch.device | None = None, max_pixels: int = 1 << 21) -> Layers:
    """Shaded, premultiplied colour and coverage, averaged from ``supersample``² samples/pixel.

    vertices: (T, V, 3); faces: (F, 3). Returns `Layers` with rgb (T, K, H, W, 3), alpha
    (T, K, H, W) and (with ``keep_faces``) face (T, K, H·s, W·s) at sample resolution.
    """
    H, W = (size, size) if isinstance(size, int) else size
    device = torch.device(device) if device is not None else vertices.device
    vertices, faces = vertices.to(device), faces.to(device)
    cameras = cameras.to(device, vertices.dtype)
    if material is not None:
        material = material.to(device, vertices.dtype)
    return shade_layers(vertices, faces, cameras, H, W, material, lighting, supersample=supersample,
                        soft_edges=soft_edges, sigma=sigma, cull_backfaces=cull_backfaces,
                        keep_faces=keep_faces, max_pixels=max_pixels)


def render_frames(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
                  size: int | tuple[int, int], *, material: Material | None = None,
                  lighting: Lighting = Lighting(),
                  background: tuple[float, float, float] = (1.0, 1.0, 1.0), supersample: int = 1,
                  soft_edges: bool = True, sigma: float = 0.4, cull_backfaces: bool = False,
                  device: str | torch.device | None = None, max_pixels: int = 1 << 21) -> torch.Tensor:
    """Render a mesh sequence from K views per frame, differentiably.

    vertices: (T, V, 3) world positions (gradients flow to them); faces: (F, 3) int64;
    cameras: `Cameras` with (1 | T, K) views; size: H = W or (H, W). The image is the shaded
    surface composited over ``background`` with soft, differentiable silhouettes (σ in pixels).
    Returns (T, K, 3, H, W) in [0, 1] on ``device`` (default: the vertices' device).
    """
    layers = render_layers(vertices, faces, cameras, size, material=material, lighting=lighting,
                           supersample=supersample, soft_edges=soft_edges, sigma=sigma,
                           cull_backfaces=cull_backfaces, device=device, max_pixels=max_pixels)
    bg = torch.tensor(background, dtype=layers.rgb.dtype, device=layers.rgb.device)
    img = layers.rgb + (1 - layers.alpha[..., None]) * bg
    return img.permute(0, 1, 4, 2, 3)
