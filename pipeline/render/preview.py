"""The preview: the lit, textured character on a soft studio floor with a contact shadow.

`write_preview` renders every frame (supersampled for anti-aliasing), streams the frames into an
H.264 MP4, and keeps a thumbnail (the frame with the most extended pose) and a contact sheet
(a grid of evenly spaced frames) for the report. Several clips of one rig play one after another
under one camera (so the character keeps its size across clips), each captioned with its name.
The same pass feeds the GIF, sprite sheet and WebM (`pipeline.render.formats`). The floor is
drawn analytically per pixel (ray ∩ y = 0); the shadow is a blurred top-down coverage map of the
character, darker where the body is close to the ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as Fn
from PIL import Image, ImageDraw

from pipeline.config import RenderOptions
from pipeline.io.png import write_png
from pipeline.io.video import write_mp4
from pipeline.kinematics import RigTensors
from pipeline.memory import release_freed_memory
from pipeline.progress import ProgressFn, null_progress
from pipeline.render.camera import Cameras, frame_cameras, pixel_rays, project
from pipeline.render.formats import ClipRange, FormatWriter, premultiplied_rgba, shrink, webm_available
from pipeline.render.frames import render_layers
from pipeline.render.pipelined import run_pipelined
from pipeline.render.raster import rasterize
from pipeline.render.shading import Lighting, Material, VertexNormalSums, weld
from pipeline.rigging.facing import drawing_normal
from pipeline.types import Animation

PREVIEW_LIGHTING = Lighting(ambient=0.42, diffuse=0.68, direction=(-0.45, 0.6, 0.66), sky=0.45)
SHEET_FRAMES = 8
SHEET_COLUMNS = 4
SHEET_TILE = 256
SHADOW_CELLS = 128
# Samples rasterized per pass: big passes mean fewer torch ops per frame (each op has a fixed
# cost, high on a busy CPU); 8 Mi samples keep the z-buffer at 64 MiB.
PREVIEW_SAMPLES_PER_PASS = 1 << 23


@dataclass
class Stage:
    """Everything that stays fixed over the clip: cameras, floor look, shadow map placement.

    cameras: N = 1 view, or T (orbit, follow); the floor each view sees is computed per chunk of
    frames (`floor`), so memory does not grow with the clip.
    """

    cameras: Cameras
    region: tuple[float, float, float, float]       # x0, z0, x1, z1 of the shadow map
    size: int                                       # image side in pixels
    height: float                                   # character size: grid spacing, fades
    background: tuple[float, float, float]

    @property
    def num_views(self) -> int:
        return int(self.cameras.world_to_view.shape[0])

    def floor(self, v0: int, v1: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Views v0..v1−1 → (floor/background colour (n, H, W, 3), shadow-map coordinates of
        each floor pixel (n, H, W, 2) in [−1, 1], 9 where no floor is seen)."""
        cams = self.cameras
        view = Cameras(cams.world_to_view[v0:v1], cams.eye[v0:v1], cams.fov_y, cams.aspect)
        rays = pixel_rays(view.world_to_view[:, :1], view, self.size, self.size)[:, 0]  # (n, H, W, 3)
        eye = view.eye[:, 0][:, None, None, :]
        down = rays[..., 1] < -1e-4
        t = torch.where(down, -eye[..., 1] / rays[..., 1].clamp(max=-1e-4), torch.zeros_like(rays[..., 1]))
        xz = (eye + t[..., None] * rays)[..., [0, 2]]                  # (n, H, W, 2) on y = 0
        h = self.height
        bg = torch.tensor(self.background, dtype=torch.float32)
        lines = _grid_lines(xz, spacing=_nice_spacing(h / 2), width=0.012 * h)
        floor = bg * 0.94 * (1 - 0.10 * lines[..., None])
        # Fade the floor into the background away from the character: a studio cyclorama look.
        x0, z0, x1, z1 = self.region
        centre = torch.tensor([(x0 + x1) / 2, (z0 + z1) / 2])
        reach = 0.5 * math.hypot(x1 - x0, z1 - z0)
        fade = ((torch.hypot(xz[..., 0] - centre[0], xz[..., 1] - centre[1]) - reach) / (2.5 * h)).clamp(0, 1)
        fade = torch.where(down, fade * fade * (3 - 2 * fade), torch.ones_like(fade))
        floor = floor * (1 - fade[..., None]) + bg * fade[..., None]
        uv = torch.stack([(xz[..., 0] - x0) / (x1 - x0) * 2 - 1, (xz[..., 1] - z0) / (z1 - z0) * 2 - 1], -1)
        return floor, torch.where(down[..., None], uv, torch.full_like(uv, 9.0))


# Frames skinned at once by `posed_vertices`: skinning keeps per-vertex matrices of every frame
# it poses (about 0.2 MB per frame for a 4k-vertex drawing), so a long clip goes in pieces.
POSE_CHUNK = 48


def posed_vertices(animation: Animation, device: str | torch.device = "cpu") -> torch.Tensor:
    """Skinned vertices plus secondary residuals. Returns (T, V, 3) float32, no gradient."""
    rt = RigTensors.from_rig(animation.rig, device=device)
    m = animation.motion
    rot, root, offsets = (torch.from_numpy(x).to(device) for x in (m.rot, m.root, m.offsets))
    with torch.no_grad():
        verts = torch.cat([rt.pose(rot[t:t + POSE_CHUNK], root[t:t + POSE_CHUNK], offsets[t:t + POSE_CHUNK])[0]
                           for t in range(0, len(rot), POSE_CHUNK)])
        sec = animation.secondary
        if sec is not None and len(sec.vertex_ids) and sec.residuals.shape[0] == verts.shape[0]:
            ids = torch.from_numpy(sec.vertex_ids).to(device)
            verts = verts.index_add(1, ids, torch.from_numpy(sec.residuals).to(device))
    return verts


def character_size(vertices: torch.Tensor) -> float:
    """Largest extent of the character in any one frame (root travel excluded). (T, V, 3)."""
    return max(float((vertices.amax(1) - vertices.amin(1)).amax()), 1e-3)


def is_closed_and_oriented(faces: np.ndarray, vertices: np.ndarray | None = None) -> bool:
    """True when every edge is shared by exactly two faces with opposite directions, so back
    faces can never be seen and culling them is safe. With ``vertices`` (V, 3), coincident
    vertices (UV seams of imported meshes) are welded first."""
    if vertices is not None:
        faces = weld(torch.tensor(vertices), torch.tensor(faces)).numpy()      # copies: may be read-only
    a = faces[:, [0, 1, 2]].reshape(-1).astype(np.int64)
    b = faces[:, [1, 2, 0]].reshape(-1).astype(np.int64)
    n = int(faces.max()) + 1
    directed = np.sort(a * n + b)
    if (directed[1:] == directed[:-1]).any():           # an edge used twice in one direction
        return False
    # Every directed edge unique: closed and oriented ⇔ the reversed edges are the same set.
    return bool(np.array_equal(directed, np.sort(b * n + a)))


def build_stage(vertices: torch.Tensor, size: int, options: RenderOptions, facing=None) -> Stage:
    """Cameras framed on the motion and the floor region around it. ``facing``: (3,) normal
    of the drawing's front face, for the "auto" view."""
    cams = frame_cameras(vertices, options.view, facing=facing)
    lo, hi = vertices.amin(1).amin(0), vertices.amax(1).amax(0)
    h = character_size(vertices)                     # sets floor grid and margins
    margin = 0.35 * h
    region = (float(lo[0]) - margin, float(lo[2]) - margin, float(hi[0]) + margin, float(hi[2]) + margin)
    return Stage(cams, region, size, h, options.background)


def _nice_spacing(x: float) -> float:
    """Round to 1, 2 or 5 × 10^k."""
    k = 10 ** math.floor(math.log10(max(x, 1e-6)))
    return min((1, 2, 5, 10), key=lambda m: abs(m * k - x)) * k


def _grid_lines(xz: torch.Tensor, spacing: float, width: float) -> torch.Tensor:
    """Anti-aliased grid line coverage (N, H, W): each line's distance is compared with the
    pixel's footprint on the floor (a finite-difference 'fwidth')."""
    cover = torch.zeros(xz.shape[:-1])
    for axis in range(2):
        u = xz[..., axis]
        du_y, du_x = torch.gradient(u, dim=(1, 2))
        foot = (du_x.abs() + du_y.abs()).clamp(min=1e-6)
        d = (u / spacing - torch.round(u / spacing)).abs() * spacing
        line = (0.5 + (0.5 * width - d) / foot).clamp(0, 1)
        # Far away the lines get thinner than a pixel: fade them rather than let them alias.
        line = line * (width / foot).clamp(max=1.0)
        cover = torch.maximum(cover, line)
    return cover


def shadow_grid(region) -> tuple[float, int, int]:
    """(cell size, columns G' along x, rows G along z) of the contact-shadow map over ``region``."""
    x0, z0, x1, z1 = region
    cell = max(x1 - x0, z1 - z0) / SHADOW_CELLS
    return cell, max(8, math.ceil((x1 - x0) / cell)), max(8, math.ceil((z1 - z0) / cell))


# Shadow = 0.55 · blur(core) + 0.45 · blur(wide) of the weighted coverage; σ in character heights.
SHADOW_BLURS = ((0.55, 0.03), (0.45, 0.10))


def gaussian_kernel(sigma: float) -> torch.Tensor:
    """Normalised 1-D Gaussian taps (2r + 1,), r = max(1, ⌊3σ⌋); σ in cells."""
    radius = max(1, int(3 * sigma))
    x = torch.arange(-radius, radius + 1, dtype=torch.float32)
    k = torch.exp(-0.5 * (x / max(sigma, 1e-3)) ** 2)
    return k / k.sum()


def shadow_maps(vertices: torch.Tensor, faces: torch.Tensor, region, height: float) -> torch.Tensor:
    """Soft contact shadow per frame. vertices: (T, V, 3) → (T, 1, G, G') in [0, 1].

    The character is rasterized from below (orthographic, nearest = lowest point), each cell is
    weighted by how close that lowest point is to the ground, then blurred twice (a tight
    contact core plus a wide penumbra)."""
    x0, z0, x1, z1 = region
    cell, gw, gh = shadow_grid(region)
    ymin = float(vertices[..., 1].min())
    screen = torch.stack([(vertices[..., 0] - x0) / cell, (vertices[..., 2] - z0) / cell,
                          vertices[..., 1] - ymin + 1.0], -1)
    r = rasterize(screen, faces, gh, gw)
    lowest = torch.where(r.covered, 1.0 / r.inv_depth.clamp(min=1e-6) - 1.0 + ymin, torch.zeros(()))
    weight = r.covered.float() * torch.exp(-lowest.clamp(min=0) / (0.25 * height))
    w = weight[:, None]
    out = sum(share * _blur(w, sigma * height / cell) for share, sigma in SHADOW_BLURS)
    return torch.as_tensor(out).clamp(0, 1)


def _blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (N, 1, H, W), edges replicated."""
    k = gaussian_kernel(sigma).to(img.dtype)
    radius = len(k) // 2
    img = Fn.conv2d(Fn.pad(img, (radius, radius, 0, 0), mode="replicate"), k.view(1, 1, 1, -1))
    return Fn.conv2d(Fn.pad(img, (0, 0, radius, radius), mode="replicate"), k.view(1, 1, -1, 1))


@dataclass
class Timeline:
    """Which clip frame each preview frame shows: clips one after another at one frame rate.

    fps: the preview's rate (the fastest clip's); frames: (clip index, clip frame) per preview
    frame; starts: first preview frame of each clip.
    """

    fps: float
    frames: list[tuple[int, int]]
    starts: list[int]

    @classmethod
    def of(cls, animations: Sequence[Animation]) -> "Timeline":
        fps = max(a.fps for a in animations)
        frames: list[tuple[int, int]] = []
        starts = []
        for c, anim in enumerate(animations):
            starts.append(len(frames))
            # A slower clip repeats frames (nearest key), so every clip keeps its duration.
            count = anim.num_frames if anim.fps == fps else int(round(anim.duration * fps)) + 1
            frames += [(c, min(anim.num_frames - 1, int(round(k * anim.fps / fps)))) for k in range(count)]
        return cls(float(fps), frames, starts)

    def clip_at(self, t: int) -> int:
        return self.frames[t][0]


def _as_list(animation: Animation | Sequence[Animation]) -> list[Animation]:
    return [animation] if isinstance(animation, Animation) else list(animation)


def timeline_vertices(animations: Sequence[Animation], timeline: Timeline,
                      device: str | torch.device = "cpu") -> torch.Tensor:
    """Posed vertices of every preview frame, (T_preview, V, 3)."""
    per_clip = [posed_vertices(a, device) for a in animations]
    if len(per_clip) == 1:
        return per_clip[0]
    return torch.stack([per_clip[c][f] for c, f in timeline.frames])


def preview_renderer(requested: str = "auto") -> tuple[str, str | None]:
    """Which renderer draws the preview: ("opengl" | "torch", why not OpenGL or None).

    "auto" and "opengl" use OpenGL when this process can open a headless context
    (`pipeline.render.gl`), the torch rasterizer otherwise; "torch" always uses torch."""
    if requested == "torch":
        return "torch", None
    from pipeline.render.gl import gl_unavailable_reason  # noqa: PLC0415 (OpenGL is optional)

    reason = gl_unavailable_reason()
    return ("torch", f"OpenGL unavailable: {reason}") if reason else ("opengl", None)


@dataclass
class PreviewScene:
    """What every frame of one preview shares. vertices: (T, V, 3) posed, world space;
    faces: (F, 3) int64; size: output side in pixels (even)."""

    vertices: torch.Tensor
    faces: torch.Tensor
    stage: Stage
    material: Material
    cull: bool
    size: int
    supersample: int

    @classmethod
    def build(cls, animation: Animation | Sequence[Animation], options: RenderOptions,
              device: str | torch.device = "cpu") -> "PreviewScene":
        """One animation, or several clips of one rig one after another (`Timeline`)."""
        animations = _as_list(animation)
        rig = animations[0].rig
        size = options.size + options.size % 2                          # yuv420p needs even sizes
        verts = timeline_vertices(animations, Timeline.of(animations), device)
        stage = build_stage(verts.cpu(), size, options, facing=drawing_normal(rig))
        return cls(verts, torch.tensor(rig.mesh.faces, device=device), stage,
                   Material.from_mesh(rig.mesh, device),
                   is_closed_and_oriented(rig.mesh.faces, rig.mesh.vertices), size, int(options.supersample))

    def screen_points(self, limit: int = 4000) -> np.ndarray:
        """Pixel positions (N, 2) of up to ``limit`` vertices per frame, every frame, in its view."""
        step = max(1, self.vertices.shape[1] // limit)
        points = self.vertices[:, ::step].cpu()
        w2v = self.stage.cameras.world_to_view
        w2v = w2v.expand(points.shape[0], -1, -1, -1) if w2v.shape[0] == 1 else w2v
        with torch.no_grad():
            pix = project(points, w2v[:, :1], self.stage.cameras, self.size, self.size)[:, 0]
        return pix[..., :2].reshape(-1, 2).numpy()

    @property
    def num_frames(self) -> int:
        return int(self.vertices.shape[0])

    def cameras(self, t0: int, t1: int) -> Cameras:
        """The views of frames t0..t1−1: the single fixed view, or one per frame."""
        cams = self.stage.cameras
        if self.stage.num_views == 1:
            return cams
        return Cameras(cams.world_to_view[t0:t1], cams.eye[t0:t1], cams.fov_y, cams.aspect)

    def shadows(self, t0: int, t1: int) -> torch.Tensor:
        """(n, 1, G, G') contact shadows of frames t0..t1−1."""
        return shadow_maps(self.vertices[t0:t1].cpu(), self.faces.cpu(), self.stage.region, self.stage.height)


def _torch_chunks(scene: PreviewScene, chunk: int, device):
    """Yield (t0, frames (n, H, W, 3) uint8, alpha (n, H, W) float, the character alone
    (n, H, W, 4) uint8, colour premultiplied by alpha) with the torch rasterizer."""
    fixed_floor = scene.stage.floor(0, 1) if scene.stage.num_views == 1 else None
    for t0 in range(0, scene.num_frames, chunk):
        t1 = min(scene.num_frames, t0 + chunk)
        if fixed_floor is None:                                         # orbit, follow: per-frame views
            floor, grid = scene.stage.floor(t0, t1)
        else:
            floor, grid = (x.expand(t1 - t0, -1, -1, -1) for x in fixed_floor)
        with torch.no_grad():
            layers = render_layers(scene.vertices[t0:t1], scene.faces, scene.cameras(t0, t1), scene.size,
                                   material=scene.material, lighting=PREVIEW_LIGHTING,
                                   supersample=scene.supersample, soft_edges=False, cull_backfaces=scene.cull,
                                   keep_faces=False, device=device, max_pixels=PREVIEW_SAMPLES_PER_PASS)
        rgb, alpha = layers.rgb[:, 0].cpu(), layers.alpha[:, 0].cpu()
        shade = Fn.grid_sample(scene.shadows(t0, t1), grid, mode="bilinear", padding_mode="zeros",
                               align_corners=False)[:, 0]
        ground = floor * (1 - 0.5 * shade[..., None])
        out = rgb + (1 - alpha[..., None]) * ground
        frames = (out.clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
        yield t0, frames, alpha.numpy(), premultiplied_rgba(rgb.numpy(), alpha.numpy())


def _gl_chunks(scene: PreviewScene, chunk: int, options: RenderOptions, with_colour: bool = True):
    """Yield (t0, frames (n, H, W, 3) uint8, alpha (n, H, W) float, the character alone
    (n, H, W, 4) uint8 premultiplied, or None without ``with_colour``) with OpenGL."""
    from pipeline.render.gl import GLFrameSource, gl_context  # noqa: PLC0415

    faces = scene.faces.cpu()
    normal_sums = VertexNormalSums(faces, scene.vertices.shape[1])
    source = GLFrameSource(gl_context(), faces, scene.material, scene.vertices.shape[1], scene.size,
                           scene.supersample, PREVIEW_LIGHTING, options.background, scene.cull)
    try:
        source.set_stage(scene.stage.region, scene.stage.height, _nice_spacing(scene.stage.height / 2))
        for t0 in range(0, scene.num_frames, chunk):
            t1 = min(scene.num_frames, t0 + chunk)
            verts = scene.vertices[t0:t1].cpu()
            yield t0, *source.render(verts, normal_sums(verts), scene.cameras(t0, t1), with_colour=with_colour)
    finally:
        source.release()


def render_preview_layers(animation: Animation | Sequence[Animation], options: RenderOptions, *,
                          chunk: int = 8, device: str | torch.device = "cpu",
                          progress: ProgressFn = null_progress, renderer: str = "torch", on_scene=None,
                          with_colour: bool = True):
    """Yield, for every preview frame (one animation, or clips one after another: `Timeline`):
    (frame index, (H, W, 3) uint8 RGB over the floor, character alpha (H, W) float, the
    character alone (H, W, 4) uint8, colour premultiplied by alpha), drawn by ``renderer``
    ("opengl" or "torch"; see `preview_renderer`), ``chunk`` frames at a time: only one chunk's
    images exist at once. ``on_scene(scene)``, when given, first sees the `PreviewScene`. Without
    ``with_colour`` the layer is None where the renderer does not give it for free (OpenGL)."""
    scene = PreviewScene.build(animation, options, device)
    if on_scene is not None:
        on_scene(scene)
    T = scene.num_frames
    chunks = (_gl_chunks(scene, chunk, options, with_colour) if renderer == "opengl"
              else _torch_chunks(scene, chunk, device))
    for t0, frames, alpha, colour in chunks:
        for i in range(len(frames)):
            yield t0 + i, frames[i], alpha[i], None if colour is None else colour[i]
        t1 = t0 + len(frames)
        progress(0.9 * t1 / T, f"rendered frame {t1}/{T}")


def render_preview_frames(animation: Animation | Sequence[Animation], options: RenderOptions, *,
                          chunk: int = 8, device: str | torch.device = "cpu",
                          progress: ProgressFn = null_progress, renderer: str = "torch"):
    """Yield (frame index, (H, W, 3) uint8 RGB, character alpha (H, W) float) for every frame
    (`render_preview_layers` without the character's own colour)."""
    for t, frame, alpha, _ in render_preview_layers(animation, options, chunk=chunk, device=device,
                                                    progress=progress, renderer=renderer, with_colour=False):
        yield t, frame, alpha


def write_preview(animation: Animation | Sequence[Animation], out_dir: Path | str,
                  options: RenderOptions | None = None, progress: ProgressFn = null_progress, *,
                  device: str | torch.device = "cpu", renderer: str | None = None) -> dict[str, Path]:
    """Write preview.mp4, thumbnail.png, contact_sheet.png, preview.gif, sprites.png,
    sprites.json and, on request (``options.webm``, when PyAV has libvpx), preview.webm into ``out_dir``.

    The MP4 is H.264/yuv420p/+faststart at the animation's fps with exactly T frames (several
    clips: their frames one after another at the fastest clip's fps, each frame captioned with
    its clip's name); frame size is ``options.size`` (rounded up to even). Frames go to the
    encoders as they are drawn. The renderer is ``renderer`` ("opengl" | "torch"), or the one
    `preview_renderer` picks for ``options.renderer``. Returns {artifact name: path}.
    """
    options = options or RenderOptions()
    renderer = renderer or preview_renderer(options.renderer)[0]
    animations = _as_list(animation)
    timeline = Timeline.of(animations)
    names = [a.name for a in animations] if len(animations) > 1 else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sheet_ids = _sheet_frames(timeline)
    kept: dict[int, np.ndarray] = {}
    best: dict[str, Any] = {"score": -1.0, "frame": None}
    formats = format_writer(animations, timeline, options)
    formats.open_webm(out_dir / "preview.webm")

    def encoded(layers):
        """The frames for the MP4, every other format fed on the way (in the encoding thread)."""
        for t, frame, alpha, colour in layers:
            # Copies: a frame is a view of its whole chunk, which must not outlive the chunk.
            # The contact sheet takes the frame before its caption: its own label names the clip.
            if t in sheet_ids:
                kept[t] = frame.copy()
            frame = frame if names is None else caption(frame, names[timeline.clip_at(t)])
            formats.add(t, frame, colour)
            score = _extent(alpha)
            if score > best["score"]:
                best.update(score=score, frame=frame.copy())
            yield frame

    layers = render_preview_layers(animations, options, device=device, progress=progress, renderer=renderer,
                                   on_scene=lambda scene: formats.set_crop(scene.screen_points(), scene.size))
    try:
        # Drawn here (where the OpenGL context is), encoded in a second thread meanwhile.
        paths = {"preview.mp4": run_pipelined(
            layers, lambda frames: write_mp4(encoded(frames), out_dir / "preview.mp4", timeline.fps))}
        progress(0.93, "writing the GIF, sprite sheet, thumbnail and contact sheet")
        # The GIF, sprite sheet and WebM encoders (C, GIL released) run beside the two pictures.
        with ThreadPoolExecutor(max_workers=2) as pool:
            written = [pool.submit(write) for write in formats.writers(out_dir)]
            paths["thumbnail.png"] = _save_png(best["frame"], out_dir / "thumbnail.png")
            labels = [_sheet_label(timeline, t, names) for t in sheet_ids]
            sheet = contact_sheet([kept[t] for t in sheet_ids], labels, options.background)
            paths["contact_sheet.png"] = _save_png(sheet, out_dir / "contact_sheet.png")
            for part in written:
                paths.update(part.result())
    except BaseException:
        formats.abort()
        raise
    release_freed_memory()               # the encoder's and renderer's buffers, before the report
    progress(1.0, "preview written")
    return paths


def format_writer(animations: Sequence[Animation], timeline: Timeline, options: RenderOptions) -> FormatWriter:
    """The GIF / sprite sheet / WebM writer for this preview's clips."""
    ends = timeline.starts[1:] + [len(timeline.frames)]
    clips = [ClipRange(a.name, s, e - s) for a, s, e in zip(animations, timeline.starts, ends)]
    size = options.size + options.size % 2
    return FormatWriter(clips, timeline.fps, options.gif_size, options.sprite_size, options.transparent,
                        webm_size=size if options.webm and webm_available() else 0)


def _sheet_frames(timeline: Timeline) -> list[int]:
    """Preview frames for the contact sheet: evenly spaced over [0, T) (the last frame of a loop
    repeats the first, so it is left out); with several clips, one row of `SHEET_COLUMNS`
    frames per clip."""
    T = len(timeline.frames)
    clips = len(timeline.starts)
    if clips == 1:
        n = min(SHEET_FRAMES, T)
        return [i * T // n for i in range(n)]
    ids = []
    for c, start in enumerate(timeline.starts):
        end = timeline.starts[c + 1] if c + 1 < clips else T
        ids += [start + i * (end - start) // SHEET_COLUMNS for i in range(SHEET_COLUMNS)]
    return ids


def _sheet_label(timeline: Timeline, t: int, names: list[str] | None) -> str:
    clip, frame = timeline.frames[t]
    seconds = frame / timeline.fps if names is None else (t - timeline.starts[clip]) / timeline.fps
    return f"t = {seconds:.2f} s" if names is None else f"{names[clip]} · {seconds:.2f} s"


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``text`` in a dark band at its top left."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    scale = max(1, frame.shape[0] // 256)
    font = _caption_font(12 * scale)
    box = draw.textbbox((0, 0), text, font=font)
    pad = 4 * scale
    draw.rectangle((0, 0, box[2] + 2 * pad, box[3] + 2 * pad), fill=(40, 42, 48))
    draw.text((pad, pad), text, fill=(245, 245, 245), font=font)
    return np.asarray(image)


def _caption_font(size: int):
    from PIL import ImageFont  # noqa: PLC0415

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has one bitmap size
        return ImageFont.load_default()


def _extent(alpha: np.ndarray) -> float:
    """Area of the silhouette's bounding box: large for open, extended poses."""
    inside = alpha > 0.5
    rows, cols = np.flatnonzero(inside.any(1)), np.flatnonzero(inside.any(0))   # cheaper than nonzero
    if len(rows) == 0:
        return 0.0
    return float((cols[-1] - cols[0] + 1) * (rows[-1] - rows[0] + 1))


def contact_sheet(frames: list[np.ndarray], labels: list[str],
                  background: tuple[float, float, float]) -> np.ndarray:
    """A grid of frames, each labelled (its time, and its clip). frames: (H, W, 3) uint8 →
    (H', W', 3)."""
    cols = min(SHEET_COLUMNS, len(frames))
    rows = math.ceil(len(frames) / cols)
    gap = 6
    bg = tuple(int(c * 255 * 0.85) for c in background)
    sheet = Image.new("RGB", (cols * SHEET_TILE + (cols + 1) * gap, rows * SHEET_TILE + (rows + 1) * gap), bg)
    draw = ImageDraw.Draw(sheet)
    for i, (frame, label) in enumerate(zip(frames, labels)):
        r, c = divmod(i, cols)
        x, y = gap + c * (SHEET_TILE + gap), gap + r * (SHEET_TILE + gap)
        tile = shrink(Image.fromarray(frame), SHEET_TILE)              # area averaging: 2 × is `reduce`
        sheet.paste(tile, (x, y))
        draw.text((x + 6, y + 4), label, fill=(60, 60, 70))
    return np.asarray(sheet)


def _save_png(image: np.ndarray, path: Path) -> Path:
    return write_png(path, image)
