"""Rendering: cameras, a differentiable rasterizer in pure torch, and the preview renderer.

`render_frames` serves the optimizer's guidance (pixels differentiable w.r.t. vertices);
`write_preview` draws preview.mp4, thumbnail.png and contact_sheet.png of an `Animation`.
"""

from pipeline.render.camera import (VIEWS, Cameras, frame_cameras, look_at, orbit_cameras,
                                    project)
from pipeline.render.frames import render_frames, render_layers
from pipeline.render.preview import write_preview
from pipeline.render.raster import Raster, rasterize
from pipeline.render.shading import Layers, Lighting, Material

__all__ = [
    "VIEWS", "Cameras", "Layers", "Lighting", "Material", "Raster", "frame_cameras", "look_at",
    "orbit_cameras", "project", "rasterize", "render_frames", "render_layers", "write_preview",
]
