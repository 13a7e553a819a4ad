"""Rendering: cameras, a differentiable rasterizer in pure torch, and the preview renderer.

`render_frames` serves the optimizer's guidance and the metrics (pixels differentiable w.r.t.
vertices, K views per frame); `write_preview` draws preview.mp4, thumbnail.png and
contact_sheet.png of an `Animation`. Same code on CPU and CUDA (pass ``device=``).

    cams = frame_cameras(verts, "three_quarter")            # verts (T, V, 3), framed on all T
    img = render_frames(verts, faces, cams, 256, material=Material.from_mesh(mesh))
    # img: (T, K, 3, H, W) in [0, 1]; img.mean().backward() reaches verts
    paths = write_preview(animation, out_dir, options.render, progress)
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
