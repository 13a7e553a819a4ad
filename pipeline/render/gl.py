"""The preview drawn with OpenGL: moderngl on a headless EGL context (Mesa's llvmpipe on a CPU, the
GPU's driver where there is one).

The preview needs no gradients, so it does not need the differentiable torch rasterizer; this
draws the same picture as `pipeline.render.preview`'s torch path (same cameras, lighting, floor,
grid, fade and contact shadow). Per frame:

1. the contact shadow: the character seen from below into a small map, read back and blurred
   twice with OpenCV;
2. a view seen once (a following camera): floor and shadow in one full-frame pass, then the
   character at ``supersample`` × the output size (a regular grid of samples per pixel, as the
   torch path takes; premultiplied RGB with coverage in alpha, depth-tested, inside its screen
   box), then a pass over that box that averages each pixel's samples and composites them over
   the ground (and, when the caller wants the character alone, writes them to a second target);
3. a view that holds (a fixed camera): its floor is drawn once and kept on the CPU
   (`HeldFloor`). Per frame only the character is drawn and averaged as above, read back inside
   its box, and blended with OpenCV over the kept ground, which is redrawn only where this or
   the last frame's shadow is. llvmpipe would spend most of a frame on full-frame ground passes.

One context per process (`gl_context`), created on first use: a forked worker child opens its own.
When no context can be opened (no libEGL, no driver) `gl_unavailable_reason` says why and the
caller draws with torch instead.
"""

from __future__ import annotations

import math
import os
import threading
from typing import Any

import cv2
import numpy as np
import torch

from pipeline.render.camera import Cameras
from pipeline.render.preview import SHADOW_BLURS, gaussian_kernel, shadow_grid
from pipeline.render.shading import Lighting, Material

_CHARACTER_VS = """
#version 330
uniform mat4 view_proj;     // world → clip
uniform mat3 view_rot;      // world → camera rotation
in vec3 pos;
in vec3 nrm;
in vec2 uv;
in vec3 col;
out vec3 n_cam;
out float n_up;
out vec2 v_uv;
out vec3 v_col;
void main() {
    gl_Position = view_proj * vec4(pos, 1.0);
    // The CPU sends area-weighted sums (`VertexNormalSums`): unit normals are interpolated.
    vec3 n = nrm / max(length(nrm), 1e-12);
    n_cam = view_rot * n;
    n_up = n.y;
    v_uv = uv;
    v_col = col;
}
"""

# mode 0: texture, 1: vertex colours, 2: base colour (the torch path's `_albedo` order).
_CHARACTER_FS = """
#version 330
uniform sampler2D albedo_map;
uniform int mode;
uniform vec3 base_color;
uniform vec3 light;
uniform float ambient;
uniform float diffuse;
uniform float sky;
in vec3 n_cam;
in float n_up;
in vec2 v_uv;
in vec3 v_col;
out vec4 color;
void main() {
    // Two-sided: a back face is lit from the side we see.
    float side = gl_FrontFacing ? 1.0 : -1.0;
    float inv_len = side / max(length(n_cam), 1e-12);
    float lambert = max(dot(light, n_cam) * inv_len, 0.0);
    float amb = ambient * (1.0 - sky + sky * (0.5 + 0.5 * n_up * inv_len));
    vec3 albedo = base_color;
    if (mode == 0) {
        // glTF REPEAT, but only for coordinates really outside [0, 1] (as the torch path).
        vec2 outside = vec2(lessThan(v_uv, vec2(-1e-4))) + vec2(greaterThan(v_uv, vec2(1.0 + 1e-4)));
        vec2 t = mix(v_uv, v_uv - floor(v_uv), min(outside, 1.0));
        albedo = texture(albedo_map, t).rgb;
    } else if (mode == 1) {
        albedo = v_col;
    }
    color = vec4(albedo * (amb + diffuse * lambert), 1.0);
}
"""

_QUAD_VS = """
#version 330
in vec2 corner;
void main() { gl_Position = vec4(corner, 0.0, 1.0); }
"""

# Where each pixel's ray meets the floor, relative to the eye, and that point's footprint (how
# far it moves from one pixel to the next). A camera that follows a walk only translates (same
# rotation, same height), so these stay the same from frame to frame: they are drawn once per
# rotation and eye height, and the floor of every frame is read off them (`_FLOOR_FS`).
# Out: (Δx, Δz, |∂x| + |∂x|′, |∂z| + |∂z|′), the footprints negative where the ray misses the floor.
_FLOOR_RAYS_FS = """
#version 330
uniform vec2 size;              // output W, H
uniform mat3 view_to_world;
uniform float eye_height;
uniform vec2 focal;             // NDC focal lengths f_x, f_y
out vec4 hit;
void main() {
    vec2 ndc = gl_FragCoord.xy / size * 2.0 - 1.0;
    vec3 ray = view_to_world * normalize(vec3(ndc.x / focal.x, ndc.y / focal.y, -1.0));
    bool down = ray.y < -1e-4;
    float t = down ? -eye_height / min(ray.y, -1e-4) : 0.0;
    vec2 rel = t * ray.xz;
    vec2 foot = max(vec2(fwidth(rel.x), fwidth(rel.y)), vec2(1e-6));
    hit = vec4(rel, down ? foot : -foot);
}
"""

# The floor a view sees, as `preview.Stage.floor` computes it: colour (grid lines, fade) and the
# shadow-map coordinates of each pixel (9 where the ray misses the floor).
_FLOOR_COMMON = """
#version 330
uniform sampler2D rays;         // (W, H) from _FLOOR_RAYS_FS
uniform vec2 eye_xz;
uniform vec3 background;
uniform float spacing;          // grid spacing
uniform float line_width;
uniform vec4 region;            // x0, z0, x1, z1 of the shadow map
uniform vec2 centre;            // region centre (x, z)
uniform float reach;
uniform float fade_length;

float grid_line(float u, float foot) {
    float d = abs(u / spacing - round(u / spacing)) * spacing;
    float line = clamp(0.5 + (0.5 * line_width - d) / foot, 0.0, 1.0);
    return line * min(line_width / foot, 1.0);   // thinner than a pixel far away: fade, not alias
}

// This pixel's floor colour; its shadow-map uv in [−1, 1] (9 where the ray misses the floor).
vec3 floor_at(ivec2 pixel, out vec2 shadow_uv_out) {
    vec4 hit = texelFetch(rays, pixel, 0);
    bool down = hit.z > 0.0;
    vec2 xz = eye_xz + hit.xy;
    float lines = max(grid_line(xz.x, abs(hit.z)), grid_line(xz.y, abs(hit.w)));
    vec3 rgb = background * 0.94 * (1.0 - 0.10 * lines);
    float fade = clamp((length(xz - centre) - reach) / fade_length, 0.0, 1.0);
    fade = down ? fade * fade * (3.0 - 2.0 * fade) : 1.0;
    vec2 uv = vec2((xz.x - region.x) / (region.z - region.x), (xz.y - region.y) / (region.w - region.y)) * 2.0 - 1.0;
    shadow_uv_out = down ? uv : vec2(9.0);
    return rgb * (1.0 - fade) + background * fade;
}
"""

# The floor kept for a fixed view, read by every frame's `_GROUND_FS`.
_FLOOR_FS = _FLOOR_COMMON + """
layout(location = 0) out vec4 floor_color;
layout(location = 1) out vec4 shadow_coord;
void main() {
    vec2 uv;
    floor_color = vec4(floor_at(ivec2(gl_FragCoord.xy), uv), 1.0);
    shadow_coord = vec4(uv, 0.0, 1.0);
}
"""

# Darkening by the contact shadow (alpha 0: no character yet), shared by the two ground passes.
_SHADE = """
uniform sampler2D shadow;       // contact shadow of this frame, one zero texel of border
uniform vec4 shadow_uv;         // texcoord = uv·xy + zw
vec4 shaded(vec3 floor_rgb, vec2 uv) {
    float shade = uv.x < 8.0 ? texture(shadow, uv * shadow_uv.xy + shadow_uv.zw).r : 0.0;
    return vec4(floor_rgb * (1.0 - 0.5 * shade), 0.0);
}
"""

# The shadowed floor of a view seen for one frame only (a following camera): floor and shadow in
# one pass, with nothing kept.
_FLOOR_GROUND_FS = _FLOOR_COMMON + _SHADE + """
out vec4 color;
void main() {
    vec2 uv;
    vec3 rgb = floor_at(ivec2(gl_FragCoord.xy), uv);
    color = shaded(rgb, uv);
}
"""

# The mean of each pixel's s × s character samples, blended over the ground as premultiplied
# colour (ONE, ONE_MINUS_SRC_ALPHA): rgb + (1 − alpha) · ground, alpha = coverage. Drawn only
# inside the character's box on screen. The same mean goes to a second target, cleared to zero,
# where the blend leaves it as it is: the character alone.
_RESOLVE_FS = """
#version 330
uniform sampler2D character;    // the box's samples from the corner: premultiplied rgb, coverage in a
uniform ivec2 origin;           // the box's corner in output pixels
layout(location = 0) out vec4 color;
layout(location = 1) out vec4 character_alone;
void main() {
    ivec2 base = (ivec2(gl_FragCoord.xy) - origin) * SS;
    vec4 acc = vec4(0.0);
    for (int i = 0; i < SS; ++i)            // SS (samples per axis) is a constant: unrolled
        for (int j = 0; j < SS; ++j)
            acc += texelFetch(character, base + ivec2(j, i), 0);
    color = acc / float(SS * SS);
    character_alone = color;
}
"""

# The contact shadow, as `preview.shadow_maps` computes it: the character seen from below
# (orthographic, the lowest surface wins the depth test), each cell weighted by how close that
# surface is to the ground; then two separable Gaussian blurs (a contact core and a penumbra),
# done on the CPU (`GLFrameSource._blur_shadow`).
_SHADOW_VS = """
#version 330
uniform vec4 to_cells;          // clip x = x·a + b, clip y = z·c + d (rows along z)
uniform vec2 depth;             // clip z = (y − lo)·scale − 1
in vec3 pos;
out float height;
void main() {
    gl_Position = vec4(pos.x * to_cells.x + to_cells.y, pos.z * to_cells.z + to_cells.w,
                       (pos.y - depth.x) * depth.y - 1.0, 1.0);
    height = pos.y;
}
"""

_SHADOW_FS = """
#version 330
uniform float falloff;          // 0.25 × character height
in float height;
out vec4 weight;
void main() { weight = vec4(exp(-max(height, 0.0) / falloff), 0.0, 0.0, 1.0); }
"""



_lock = threading.Lock()
_state: dict[str, Any] = {}


def gl_context():
    """This process's moderngl context (headless EGL), or None when OpenGL is unavailable.

    Opened once per process; the reason it could not be opened is kept for `gl_unavailable_reason`.
    ``S2M_PREVIEW_GL=0`` turns OpenGL off (the torch path then draws every preview).
    """
    if _turned_off():
        return None
    with _lock:
        if _state.get("pid") != os.getpid():            # first use, or a forked child
            _state.clear()
            _state["pid"] = os.getpid()
            _state["ctx"], _state["reason"] = _open_context()
        return _state["ctx"]


def gl_unavailable_reason() -> str | None:
    """Why `gl_context` gives None (None when it gives a context)."""
    if _turned_off():
        return "turned off (S2M_PREVIEW_GL=0)"
    gl_context()
    return _state.get("reason")


# Compiled programs stay with the context for the process's next previews (a worker's next job):
# compiling and JIT-translating them is a per-process cost, not a per-job one. The resolve pass
# differs per supersampling factor; only the most recent few programs are kept.
MAX_CACHED_PROGRAMS = 24


def _program(ctx, vertex_shader: str, fragment_shader: str):
    """The program of these sources on ``ctx``, compiled once per process."""
    with _lock:
        cache: dict = _state.setdefault("programs", {})
        key = (id(ctx), vertex_shader, fragment_shader)
        program = cache.pop(key, None)
        if program is None:
            program = ctx.program(vertex_shader=vertex_shader, fragment_shader=fragment_shader)
            while len(cache) >= MAX_CACHED_PROGRAMS:
                cache.pop(next(iter(cache))).release()                    # the least recently used
        cache[key] = program                                              # most recent last
        return program


def _turned_off() -> bool:
    return os.environ.get("S2M_PREVIEW_GL", "1") == "0"


def _open_context():
    try:
        import moderngl  # noqa: PLC0415 (optional: the torch path needs none of this)

        ctx = moderngl.create_context(standalone=True, backend="egl")
    except Exception as exc:  # no moderngl, no libEGL, no EGL device: any of them means torch
        return None, f"{type(exc).__name__}: {exc}".strip()[:300]
    return ctx, None


class GLFrameSource:
    """Draws the preview frames of one animation on a `gl_context`, one chunk at a time
    (`render`); nothing of a past chunk is kept. `release` frees its GL objects."""

    def __init__(self, ctx, faces: torch.Tensor, material: Material, vertex_count: int, size: int,
                 supersample: int, lighting: Lighting, background: tuple[float, float, float],
                 cull_backfaces: bool):
        self.ctx, self.size, self.ss, self.cull = ctx, int(size), int(supersample), cull_backfaces
        self._objects: list[Any] = []
        S, s = self.size, self.ss
        self.character = _program(ctx, _CHARACTER_VS, _CHARACTER_FS)
        self.floor_rays = _program(ctx, _QUAD_VS, _FLOOR_RAYS_FS)
        self.floor = _program(ctx, _QUAD_VS, _FLOOR_FS)
        self.floor_ground = _program(ctx, _QUAD_VS, _FLOOR_GROUND_FS)
        resolve_fs = _RESOLVE_FS.replace("#version 330\n", f"#version 330\n#define SS {s}\n", 1)
        self.resolve = _program(ctx, _QUAD_VS, resolve_fs)
        self.shadow_program = _program(ctx, _SHADOW_VS, _SHADOW_FS)
        self.positions = self._keep(ctx.buffer(reserve=vertex_count * 12))
        self.normals = self._keep(ctx.buffer(reserve=vertex_count * 12))
        uv, colors, mode = self._material(material, vertex_count)
        attributes = [(self.positions, "3f", "pos"), (self.normals, "3f", "nrm"),
                      (self._keep(ctx.buffer(uv.tobytes())), "2f", "uv"),
                      (self._keep(ctx.buffer(colors.tobytes())), "3f", "col")]
        index = self._keep(ctx.buffer(faces.to(torch.int32).cpu().numpy().tobytes()))
        self.mesh = self._keep(ctx.vertex_array(self.character, attributes, index_buffer=index,
                                                index_element_size=4))
        self.underside = self._keep(ctx.vertex_array(self.shadow_program, [(self.positions, "3f", "pos")],
                                                     index_buffer=index, index_element_size=4))
        corners = self._keep(ctx.buffer(np.array([[-1, -1], [3, -1], [-1, 3]], np.float32).tobytes()))
        self.corners = corners
        self.quads = {name: self._keep(ctx.vertex_array(program, [(corners, "2f", "corner")]))
                      for name, program in (("floor_rays", self.floor_rays), ("floor", self.floor),
                                            ("floor_ground", self.floor_ground),
                                            ("resolve", self.resolve))}
        # Render targets: the character's samples (`_sample_target`, sized to its box), the floor
        # (colour, shadow-map uv), the frame.
        self._sample_objects: list[Any] = []
        self.samples: Any = None
        self.sample_fbo: Any = None
        self._sample_size = (0, 0)
        # The floor of a view that holds, drawn once and read back (`HeldFloor`): colour in half
        # floats (0.06 of a level), shadow-map uv in two floats.
        self.floor_color, self.shadow_coord = self._texture((S, S), 4, "f2"), self._texture((S, S), 2, "f4")
        self.floor_fbo = self._keep(ctx.framebuffer([self.floor_color, self.shadow_coord]))
        self.rays = self._texture((S, S), 4, "f4")
        self.rays_fbo = self._keep(ctx.framebuffer([self.rays]))
        # 8 bits, as the video: the ground is rounded once before the character's edges are blended
        # over it (≤ 1 level at partly covered pixels), and reading the frame back is a copy.
        frame, alone = (self._keep(ctx.renderbuffer((S, S), 4, dtype="f1")) for _ in range(2))
        self.frame_fbo = self._keep(ctx.framebuffer([frame]))
        self.colour_fbo = self._keep(ctx.framebuffer([alone]))
        self.frame_and_colour_fbo = self._keep(ctx.framebuffer([frame, alone]))
        light = np.asarray(lighting.direction, np.float64)
        _uniforms(self.character, albedo_map=0, mode=mode,
                  base_color=tuple(float(c) for c in material.base_color),
                  light=tuple(float(x) for x in light / np.linalg.norm(light)),
                  ambient=float(lighting.ambient), diffuse=float(lighting.diffuse), sky=float(lighting.sky))
        _uniforms(self.floor_rays, size=(float(S), float(S)))
        for program in (self.floor, self.floor_ground):
            _uniforms(program, rays=7, background=tuple(float(c) for c in background))
        _uniforms(self.floor_ground, shadow=4)
        _uniforms(self.resolve, character=1)
        self._view: tuple | None = None            # the last frame's view
        self._rays_view: tuple | None = None
        self._held: HeldFloor | None = None        # the floor of the view that holds, on the CPU

    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def _texture(self, size: tuple[int, int], components: int, dtype: str):
        import moderngl  # noqa: PLC0415

        tex = self._keep(self.ctx.texture(size, components, dtype=dtype))
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return tex

    def _material(self, material: Material, V: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Per-vertex uv (V, 2), colours (V, 3) and the shader's albedo mode; uploads a texture."""
        import moderngl  # noqa: PLC0415

        uv = np.zeros((V, 2), np.float32)
        colors = np.zeros((V, 3), np.float32)
        if material.texture is not None and material.uv is not None:
            # 8 bits per channel, as the drawing's texture is: exact, and the fastest to filter.
            # (In torch: a seventh of numpy's time for a 1024 × 768 texture.)
            rgb = material.texture.detach().float().cpu().permute(1, 2, 0).mul(255).round_().to(torch.uint8)
            rgba = torch.cat([rgb, torch.full(rgb.shape[:2] + (1,), 255, dtype=torch.uint8)], -1)  # (Ht, Wt, 4)
            texture = self._keep(self.ctx.texture((rgba.shape[1], rgba.shape[0]), 4, rgba.numpy().tobytes()))
            texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
            texture.repeat_x = texture.repeat_y = False                                  # clamp to edge
            self.albedo = texture
            return np.ascontiguousarray(material.uv.float().cpu().numpy()), colors, 0
        self.albedo = None
        if material.colors is not None:
            return uv, np.ascontiguousarray(material.colors.float().cpu().numpy()), 1
        return uv, colors, 2

    def set_stage(self, region: tuple[float, float, float, float], height: float, spacing: float) -> None:
        """The floor's placement: shadow-map region (x0, z0, x1, z1), character size, grid spacing."""
        import moderngl  # noqa: PLC0415

        x0, z0, x1, z1 = (float(v) for v in region)
        for program in (self.floor, self.floor_ground):
            _uniforms(program, region=(x0, z0, x1, z1), centre=(0.5 * (x0 + x1), 0.5 * (z0 + z1)),
                      reach=0.5 * math.hypot(x1 - x0, z1 - z0), fade_length=2.5 * height,
                      spacing=float(spacing), line_width=0.012 * height)
        # Shadow map: cell (i, j) covers x0 + [j, j+1)·cell, z0 + [i, i+1)·cell, as in the torch path.
        cell, gw, gh = shadow_grid(region)
        self.weights = self._texture((gw, gh), 1, "f4")
        self.weight_fbo = self._keep(self.ctx.framebuffer([self.weights], self._keep(
            self.ctx.depth_renderbuffer((gw, gh)))))
        # One zero texel of border: bilinear lookups fade to zero past the edge, like the torch
        # path's zero-padded grid_sample.
        self.shadow = self._texture((gw + 2, gh + 2), 1, "f4")
        self.shadow.write(np.zeros((gh + 2, gw + 2), np.float32).tobytes())
        self.shadow.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.shadow.repeat_x = self.shadow.repeat_y = False
        _uniforms(self.shadow_program, falloff=0.25 * height,
                  to_cells=(2 / (cell * gw), -2 * x0 / (cell * gw) - 1, 2 / (cell * gh), -2 * z0 / (cell * gh) - 1))
        self.shadow_blurs = [(share, gaussian_kernel(sigma * height / cell).numpy()) for share, sigma in SHADOW_BLURS]
        # (x0, z0, cell, columns, rows, reach): a frame's blurs only change the cells within
        # `reach` (the widest kernel's radius) of its footprint.
        self.shadow_cells = (x0, z0, cell, gw, gh, max(len(k) // 2 for _, k in self.shadow_blurs))
        # uv ∈ [−1, 1] over gw × gh texels → texcoord in the map padded by one texel per side.
        _uniforms(self.floor_ground, shadow_uv=(0.5 * gw / (gw + 2), 0.5 * gh / (gh + 2),
                                                (0.5 * gw + 1) / (gw + 2), (0.5 * gh + 1) / (gh + 2)))
        self.shadow_padded = np.zeros((gh + 2, gw + 2), np.float32)     # the same map, for `HeldFloor`
        self._held = None

    def render(self, vertices: torch.Tensor, normals: torch.Tensor, cameras: Cameras, *,
               with_colour: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """One chunk of n frames. vertices, normals: (n, V, 3) world space (normals of any length:
        the vertex shader normalises them); cameras: one view (1, 1) or one per frame (n, 1).
        Call `set_stage` first.
        Returns (frames (n, H, W, 3) uint8 RGB, top row first; alpha (n, H, W) float32; with
        ``with_colour`` the character alone, colour premultiplied by alpha, (n, H, W, 4) uint8)."""
        n, S = vertices.shape[0], self.size
        frames = np.empty((n, S, S, 3), np.uint8)
        alpha = np.empty((n, S, S), np.float32)
        colour = np.zeros((n, S, S, 4), np.uint8) if with_colour else None
        positions = vertices.float().cpu().numpy()
        normal_data = normals.float().cpu().numpy()
        for i in range(n):
            view = min(i, cameras.world_to_view.shape[0] - 1)
            M = cameras.world_to_view[view, 0].double().cpu().numpy()           # (4, 4) world → view
            eye = cameras.eye[view, 0].double().cpu().numpy()
            self.positions.write(np.ascontiguousarray(positions[i]))
            self.normals.write(np.ascontiguousarray(normal_data[i]))
            shadow_cells = self._draw_shadow(positions[i])
            view_proj = _projection(cameras.focal, M, positions[i]) @ M
            box = _screen_box(view_proj, positions[i], S)
            shadow_box = self._shadow_screen_box(view_proj, shadow_cells)
            key = (M.tobytes(), eye.tobytes(), cameras.focal)
            if self._view_holds(key):
                self._held_frame(key, view_proj, M, box, shadow_box, frames[i], alpha[i],
                                 None if colour is None else colour[i])
                continue
            self._view = key
            self._draw_rays(M, eye, cameras.focal)
            self._ground_pass()
            if box is not None:
                self._draw_character(view_proj, M, box)
                self._resolve(box, with_colour=colour is not None)
                if colour is not None:
                    self._read_character_colour(box, colour[i])
            # GL's rows run bottom up: flip, then drop alpha into the frame (OpenCV: one pass each).
            rgba = cv2.flip(np.frombuffer(self.frame_fbo.read(components=4, dtype="f1"), np.uint8).reshape(S, S, 4), 0)
            cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB, dst=frames[i])
            np.multiply(cv2.extractChannel(rgba, 3), np.float32(1.0 / 255.0), out=alpha[i])
        return frames, alpha, colour

    def _view_holds(self, key: tuple) -> bool:
        """True when this frame sees the floor of the last one (a fixed camera, after its first
        frame): it is then drawn over the kept floor (`_held_frame`)."""
        return key == self._view

    def _held_frame(self, key: tuple, view_proj: np.ndarray, M: np.ndarray,
                    box: tuple[int, int, int, int] | None, shadow_box: tuple[int, int, int, int] | None,
                    frame: np.ndarray, alpha: np.ndarray, colour: np.ndarray | None) -> None:
        """A frame of a view that holds into ``frame`` (H, W, 3) uint8, ``alpha`` (H, W) and,
        when given, ``colour`` (H, W, 4): the kept ground redrawn where the shadow changed, the
        character's averaged samples read back inside ``box`` and blended over it."""
        if self._held is None or self._held.view != key:
            self._held = HeldFloor.read(self, key)
        ground = self._held.shade(self.shadow_padded, shadow_box)
        frame[:] = ground
        alpha.fill(0.0)
        if box is None:
            return
        self._draw_character(view_proj, M, box)
        character = self._resolve_alone(box)                             # (h, w, 4), top row first
        rows, cols = _rows_and_columns(box, self.size)
        blend_premultiplied(character, ground[rows, cols], out=frame[rows, cols])
        np.multiply(character[..., 3], np.float32(1.0 / 255.0), out=alpha[rows, cols])
        if colour is not None:
            colour[rows, cols] = character

    def _read_character_colour(self, box: tuple[int, int, int, int], out: np.ndarray) -> None:
        """The resolved character alone (premultiplied RGBA, 8 bits) inside ``box`` into ``out``
        (H, W, 4) uint8, top row first; ``out`` is zero outside the box."""
        rows, cols = _rows_and_columns(box, self.size)
        out[rows, cols] = self._colour_box(box)

    def _colour_box(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """`colour_fbo` inside ``box`` (x, y, w, h, GL's origin): (h, w, 4) uint8, top row first."""
        _, _, w, h = box                 # only the box; GL rows run bottom up
        rows = np.frombuffer(self.colour_fbo.read(viewport=box, components=4, dtype="f1"), np.uint8)
        return cv2.flip(rows.reshape(h, w, 4), 0)

    def _draw_shadow(self, positions: np.ndarray) -> tuple[int, int, int, int]:
        """This frame's contact shadow into ``self.shadow``. positions: (V, 3), already uploaded.
        Returns the cells (c0, r0, c1, r1) outside which the shadow is zero."""
        import moderngl  # noqa: PLC0415

        ctx = self.ctx
        lo, hi = float(positions[:, 1].min()), float(positions[:, 1].max())
        _uniforms(self.shadow_program, depth=(lo, 2.0 / max(hi - lo, 1e-6) * (1 - 1e-4)))
        self.weight_fbo.use()
        ctx.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        if self.cull:        # a closed mesh's lowest surface faces down: the rest can be culled
            ctx.enable(moderngl.CULL_FACE)
            ctx.front_face, ctx.cull_face = "ccw", "back"
        else:
            ctx.disable(moderngl.CULL_FACE)
        self.underside.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self._blur_shadow()
        (c0, c1), (r0, r1) = self._footprint_cells(positions)
        reach = self.shadow_cells[5] + 1            # + 1: a bilinear lookup reaches half a cell on
        return (c0 - reach, r0 - reach, c1 + reach, r1 + reach)

    def _blur_shadow(self) -> None:
        """The weights map read back, blurred twice (edges replicated, as `preview._blur`) and
        mixed, into the inside of ``self.shadow``. Two separable blurs of this small map cost
        llvmpipe about 2 ms of texture reads per frame and OpenCV a fraction of one; the read
        waits only for the underside pass, the first of the frame."""
        gw, gh = self.shadow_cells[3], self.shadow_cells[4]
        weights = np.frombuffer(self.weight_fbo.read(components=1, dtype="f4"), np.float32).reshape(gh, gw)
        shadow = np.zeros((gh, gw), np.float32)
        for share, taps in self.shadow_blurs:
            shadow += share * cv2.sepFilter2D(weights, cv2.CV_32F, taps, taps, borderType=cv2.BORDER_REPLICATE)
        np.clip(shadow, 0.0, 1.0, out=shadow)
        self.shadow.write(shadow, viewport=(1, 1, gw, gh))
        self.shadow_padded[1:-1, 1:-1] = shadow

    def _shadow_screen_box(self, view_proj: np.ndarray, cells: tuple[int, int, int, int]
                           ) -> tuple[int, int, int, int] | None:
        """(x, y, w, h) output pixels that cover the floor of shadow cells [c0, c1) × [r0, r1),
        with margin for bilinear lookups; the whole frame when a corner is behind the eye."""
        x0, z0, cell = self.shadow_cells[:3]
        c0, r0, c1, r1 = cells
        xs, zs = np.array([c0, c1, c0, c1]) * cell + x0, np.array([r0, r0, r1, r1]) * cell + z0
        corners = np.stack([xs, np.zeros(4), zs], 1).astype(np.float32)
        w = corners @ view_proj[3, :3].astype(np.float32) + np.float32(view_proj[3, 3])
        if (w <= 1e-6).any():
            return (0, 0, self.size, self.size)
        return _screen_box(view_proj, corners, self.size, margin=2)

    def _footprint_cells(self, positions: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
        """(columns [c0, c1), rows [r0, r1)) of the shadow-map cells under positions (V, 3)."""
        x0, z0, cell = self.shadow_cells[:3]
        lo, hi = positions[:, [0, 2]].min(0), positions[:, [0, 2]].max(0)
        c0, r0 = math.floor((lo[0] - x0) / cell), math.floor((lo[1] - z0) / cell)
        c1, r1 = math.ceil((hi[0] - x0) / cell) + 1, math.ceil((hi[1] - z0) / cell) + 1
        return (c0, c1), (r0, r1)

    def _draw_rays(self, M: np.ndarray, eye: np.ndarray, focal: tuple[float, float]) -> None:
        """Each pixel's ray to the floor (`_FLOOR_RAYS_FS`), unless rotation and eye height are
        those of the last view; and the eye's position for the floor passes."""
        import moderngl  # noqa: PLC0415

        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        rays_key = (M[:3, :3].tobytes(), float(eye[1]), focal)
        if rays_key != self._rays_view:                 # a new rotation or eye height
            self._rays_view = rays_key
            _uniforms(self.floor_rays, view_to_world=_column_major(M[:3, :3].T), eye_height=float(eye[1]),
                      focal=(float(focal[0]), float(focal[1])))
            self.rays_fbo.use()
            self.quads["floor_rays"].render(moderngl.TRIANGLES)
        for program in (self.floor, self.floor_ground):
            _uniforms(program, eye_xz=(float(eye[0]), float(eye[2])))

    def draw_floor(self) -> None:
        """The current view's floor (colour, shadow-map uv) into `floor_fbo`."""
        import moderngl  # noqa: PLC0415

        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        self.rays.use(7)
        self.floor_fbo.use()
        self.quads["floor"].render(moderngl.TRIANGLES)

    def _ground_pass(self) -> None:
        """Floor and shadow of a view seen once into the whole frame (alpha 0)."""
        import moderngl  # noqa: PLC0415

        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        self.rays.use(7)
        self.shadow.use(4)
        self.frame_fbo.use()
        self.quads["floor_ground"].render(moderngl.TRIANGLES)

    def _draw_character(self, view_proj: np.ndarray, M: np.ndarray, box: tuple[int, int, int, int]) -> None:
        """The character's samples inside ``box`` (x, y, w, h in output pixels, GL's origin at the
        bottom). view_proj: (4, 4) world → clip; M: (4, 4) world → view."""
        import moderngl  # noqa: PLC0415

        ctx, s = self.ctx, self.ss
        x, y, w, h = box
        fbo = self._sample_target(w * s, h * s)
        # The box's samples fill the target from its corner: clip coordinates are mapped so the box
        # spans the viewport (the same sample grid as the whole frame's), and the target is
        # cleared whole, which llvmpipe does tile by tile, at about a third of a scissored clear.
        S = self.size
        to_box = np.array([[S / w, 0, 0, (S - 2 * x) / w - 1], [0, S / h, 0, (S - 2 * y) / h - 1],
                           [0, 0, 1, 0], [0, 0, 0, 1]])
        _uniforms(self.character, view_proj=_column_major(to_box @ view_proj), view_rot=_column_major(M[:3, :3]))
        fbo.scissor = None
        fbo.viewport = (0, 0, w * s, h * s)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        if self.cull:
            ctx.enable(moderngl.CULL_FACE)
            ctx.front_face, ctx.cull_face = "ccw", "back"
        else:
            ctx.disable(moderngl.CULL_FACE)
        if self.albedo is not None:
            self.albedo.use(0)
        self.mesh.render(moderngl.TRIANGLES)

    def _sample_target(self, width: int, height: int):
        """The framebuffer of the character's samples, at least ``width`` × ``height``: grown (to
        a multiple of 64, llvmpipe's tile) when a frame's box needs more, otherwise kept."""
        if width <= self._sample_size[0] and height <= self._sample_size[1]:
            return self.sample_fbo
        for obj in reversed(self._sample_objects):
            obj.release()
        size = (max(self._sample_size[0], -(-width // 64) * 64), max(self._sample_size[1], -(-height // 64) * 64))
        depth = self.ctx.depth_renderbuffer(size)
        self.samples = self.ctx.texture(size, 4, dtype="f1")
        self.sample_fbo = self.ctx.framebuffer([self.samples], depth)
        self._sample_objects = [self.samples, depth, self.sample_fbo]
        self._sample_size = size
        return self.sample_fbo

    def _resolve(self, box: tuple[int, int, int, int], with_colour: bool) -> None:
        """Average the samples of each pixel in ``box`` and blend them over the ground; with
        ``with_colour`` also into `colour_fbo`, cleared there first, which keeps the character alone."""
        import moderngl  # noqa: PLC0415

        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        if with_colour:
            self.colour_fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=box)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        self.samples.use(1)
        _uniforms(self.resolve, origin=box[:2])
        target = self.frame_and_colour_fbo if with_colour else self.frame_fbo
        target.scissor = box
        target.use()
        self.quads["resolve"].render(moderngl.TRIANGLES)
        ctx.disable(moderngl.BLEND)
        target.scissor = None

    def _resolve_alone(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """The mean of each pixel's samples inside ``box`` (x, y, w, h, GL's origin), read back:
        (h, w, 4) uint8 premultiplied RGBA, top row first."""
        import moderngl  # noqa: PLC0415

        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        self.samples.use(1)
        _uniforms(self.resolve, origin=box[:2])
        self.colour_fbo.scissor = box
        self.colour_fbo.use()
        self.quads["resolve"].render(moderngl.TRIANGLES)
        self.colour_fbo.scissor = None
        return self._colour_box(box)

    def release(self) -> None:
        for obj in reversed(self._objects + self._sample_objects):
            obj.release()
        self._objects.clear()
        self._sample_objects.clear()


class HeldFloor:
    """The floor of a view that holds, kept on the CPU, and its ground (the floor darkened by
    the contact shadow) as the last frame left it. Images run top row first; S = output size.

    colour: (S, S, 3) float32, floor colour × 255; map_x, map_y: (S, S) float32, where each
    pixel looks up the padded shadow map (`cv2.remap` texel coordinates, far outside where no
    floor is seen); ground: (S, S, 3) uint8; shadow_box: GL pixels (x, y, w, h) where the last
    frame's shadow was (None: nowhere).
    """

    def __init__(self, view: tuple, colour: np.ndarray, map_x: np.ndarray, map_y: np.ndarray):
        self.view, self.colour, self.map_x, self.map_y = view, colour, map_x, map_y
        self.ground = np.empty(colour.shape, np.uint8)
        self.drawn = False                      # False: the ground is still to be drawn whole
        self.shadow_box: tuple[int, int, int, int] | None = None

    @classmethod
    def read(cls, source: "GLFrameSource", view: tuple) -> "HeldFloor":
        """Draw the source's current view's floor and read it back."""
        source.draw_floor()
        S = source.size
        colour = np.frombuffer(source.floor_color.read(), np.float16).reshape(S, S, 4)[::-1, :, :3]
        uv = np.frombuffer(source.shadow_coord.read(), np.float32).reshape(S, S, 2)[::-1]
        gw, gh = source.shadow_cells[3], source.shadow_cells[4]
        # uv ∈ [−1, 1] over the gw × gh cells; one zero texel of border; texel centres at +½.
        map_x = np.ascontiguousarray(0.5 * gw * (uv[..., 0] + 1) + 0.5, np.float32)
        map_y = np.ascontiguousarray(0.5 * gh * (uv[..., 1] + 1) + 0.5, np.float32)
        return cls(view, np.ascontiguousarray(colour, np.float32) * np.float32(255), map_x, map_y)

    def shade(self, shadow_padded: np.ndarray, shadow_box: tuple[int, int, int, int] | None) -> np.ndarray:
        """The ground under this frame's shadow (``shadow_padded``: (gh + 2, gw + 2), zero
        border), redrawn inside this and the last frame's shadow boxes. Returns `ground`."""
        S = len(self.ground)
        redraw: tuple[int, int, int, int] | None = (
            _union(self.shadow_box, shadow_box) if self.drawn else (0, 0, S, S))
        self.drawn, self.shadow_box = True, shadow_box
        if redraw is None:
            return self.ground
        rows, cols = _rows_and_columns(redraw, S)
        # Bilinear lookups as the GL sampler makes them; no floor (uv 9) → far outside → 0.
        shade = cv2.remap(shadow_padded, self.map_x[rows, cols], self.map_y[rows, cols], cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        lit = cv2.merge([1.0 - 0.5 * shade] * 3)
        # One OpenCV pass: the product rounded into 8 bits, as the GL pass writes it.
        self.ground[rows, cols] = cv2.multiply(self.colour[rows, cols], lit, dtype=cv2.CV_8U)
        return self.ground


def blend_premultiplied(character: np.ndarray, ground: np.ndarray, out: np.ndarray) -> None:
    """out = character + (1 − alpha) · ground in 8 bits, as GL's (ONE, ONE_MINUS_SRC_ALPHA)
    blend. character: (h, w, 4) premultiplied RGBA; ground, out: (h, w, 3) uint8."""
    rgb, inverse = character[..., :3], 255 - character[..., 3]
    cv2.add(rgb, cv2.multiply(ground, cv2.merge([inverse] * 3), scale=1.0 / 255.0), dst=out)


def _rows_and_columns(box: tuple[int, int, int, int], size: int) -> tuple[slice, slice]:
    """Array slices (rows top first, columns) of a GL box (x, y, w, h; origin bottom left)."""
    x, y, w, h = box
    return slice(size - y - h, size - y), slice(x, x + w)


def _uniforms(program, **values) -> None:
    """Set uniforms the compiled program kept (drivers drop unused ones); bytes are raw data."""
    for name, value in values.items():
        if name not in program:
            continue
        if isinstance(value, (bytes, bytearray)):
            program[name].write(value)
        else:
            program[name].value = value


def _column_major(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(m.T, np.float32).tobytes()


def _union(a: tuple[int, int, int, int] | None, b: tuple[int, int, int, int] | None
           ) -> tuple[int, int, int, int] | None:
    """The smallest (x, y, w, h) box holding both (None is empty)."""
    if a is None or b is None:
        return a or b
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    return x0, y0, max(a[0] + a[2], b[0] + b[2]) - x0, max(a[1] + a[3], b[1] + b[3]) - y0


def _screen_box(view_proj: np.ndarray, positions: np.ndarray, size: int, margin: int = 1
                ) -> tuple[int, int, int, int] | None:
    """(x, y, w, h) in output pixels (GL's origin, bottom left) of points (V, 3) in front of the
    eye, ``margin`` pixels around them; None when they are entirely off screen."""
    # Rows x, y, w of the clip coordinates, (3, V): row-wise minima are cheap, column-wise are not.
    rows = view_proj[[0, 1, 3], :3].astype(np.float32) @ positions.T + view_proj[[0, 1, 3], 3:].astype(np.float32)
    ndc = rows[:2] / np.maximum(rows[2], 1e-9)
    lo = np.floor((ndc.min(1) + 1) * 0.5 * size) - margin
    hi = np.ceil((ndc.max(1) + 1) * 0.5 * size) + margin
    x0, y0 = (int(np.clip(v, 0, size)) for v in lo)
    x1, y1 = (int(np.clip(v, 0, size)) for v in hi)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1 - x0, y1 - y0


def _projection(focal: tuple[float, float], world_to_view: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """OpenGL perspective matrix (4, 4) whose near and far planes bracket this frame's vertices
    (V, 3) (depth precision where the character is; the floor is drawn analytically)."""
    fx, fy = focal
    depth = -(positions @ world_to_view[2, :3].astype(np.float32) + np.float32(world_to_view[2, 3]))
    near = max(float(depth.min()) * 0.5, 1e-3)
    far = max(float(depth.max()) * 2.0, near * 4)
    return np.array([[fx, 0, 0, 0], [0, fy, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]], np.float64)
