"""Renderer benchmark: preview (render + encode) and differentiable forward + backward.

    .venv/bin/python bench/render.py [--frames 48] [--size 512] [--supersample 2] [--device cpu]
    ../baseline/.venv/bin/python bench/render.py --no-gl     # the same cases with other code
    .venv/bin/python bench/render.py --frames-only           # the frames alone, both cameras

The preview rows run once per preview renderer this code has ("opengl", "torch"), both as
frames alone (ms per frame, no encoding) and as the whole write_preview (render + encode).

Prints one table. Throughput is pixel-samples × faces per second, so CPU and GPU runs (and
other meshes) compare on one scale; it is given per wall second and per CPU second of this
process (on a shared machine the CPU time is the fair measure of the code's cost). For the
OpenGL row the CPU column misses llvmpipe's own worker threads. When moderngl can open an
offscreen EGL context, the same posed mesh is also drawn with OpenGL (Mesa llvmpipe on a CPU-only
machine) for comparison.
"""

from __future__ import annotations

import os

# Before torch loads OpenMP: idle worker threads sleep instead of spinning. On a shared,
# oversubscribed CPU spinning threads make torch ops 5–15× slower in wall time.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import inspect  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from pipeline.config import RenderOptions  # noqa: E402
from pipeline.io.video import write_mp4  # noqa: E402
from pipeline.render import Material, frame_cameras, render_frames  # noqa: E402
from pipeline.render.preview import posed_vertices, render_preview_frames, write_preview  # noqa: E402
from tools.synthetic import make_rig  # noqa: E402
from pipeline.types import Animation, Mesh, MotionParams, Rig  # noqa: E402


def textured_biped(rings: int = 16, segs: int = 20) -> Rig:
    """The synthetic biped at ~10k faces with a cylindrical UV map and a 256² texture."""
    rig = make_rig("biped", rings=rings, segs=segs)
    v = rig.mesh.vertices
    u = np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi) + 0.5
    uv = np.stack([u, 1 - v[:, 1] / v[:, 1].max()], 1)
    y, x = np.mgrid[0:256, 0:256] / 256
    tex = np.stack([0.55 + 0.35 * np.sin(12 * np.pi * x), 0.5 + 0.3 * np.cos(10 * np.pi * y),
                    0.6 + 0.3 * np.sin(8 * np.pi * (x + y))], -1)
    mesh = Mesh(v, rig.mesh.faces, uv=uv, texture=(tex * 255).astype(np.uint8))
    return Rig(mesh, rig.skeleton, rig.skin_indices, rig.skin_weights, rig.inverse_bind, rig.morphology)


def walk(rig: Rig, frames: int, travel: float = 0.5) -> MotionParams:
    """Legs and arms swinging while the root moves ``travel`` m forward (+Z)."""
    J = rig.skeleton.num_joints
    s = np.arange(frames) / (frames - 1)
    rot = np.zeros((frames, J, 3), np.float32)
    for j, (label, side) in enumerate(zip(rig.skeleton.labels, rig.skeleton.sides)):
        sign = 1 if side == "left" else -1
        if label == "leg_upper":
            rot[:, j, 0] = 0.5 * sign * np.sin(2 * np.pi * s)
        if label == "arm_upper":
            rot[:, j, 0] = -0.5 * sign * np.sin(2 * np.pi * s)
    root = np.zeros((frames, 3), np.float32)
    root[:, 2] = travel * s
    return MotionParams(rot, root, np.zeros((frames, J, 3)))


def best_of(fn, repeat: int) -> tuple[float, float]:
    """(best wall seconds, CPU seconds of that run). On a shared machine the CPU time says what
    the code costs; the wall time says what this run saw."""
    runs = []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        runs.append((time.perf_counter() - t, time.process_time() - c))
    return min(runs)


def preview_renderers() -> list[str]:
    """The preview renderers of the code under test (older code has only the torch one)."""
    if "renderer" not in inspect.signature(write_preview).parameters:
        return ["torch (only renderer)"]
    from pipeline.render.preview import preview_renderer
    return ["opengl", "torch"] if preview_renderer("auto")[0] == "opengl" else ["torch"]


def _renderer_kwargs(renderer: str) -> dict:
    return {} if renderer.startswith("torch (") else {"renderer": renderer}


def bench_preview(anim: Animation, size: int, ss: int, repeat: int, device: str, renderer: str) -> float:
    with tempfile.TemporaryDirectory() as d:
        return best_of(lambda: write_preview(anim, Path(d), RenderOptions(size=size, supersample=ss),
                                             device=device, **_renderer_kwargs(renderer)), repeat)


def bench_frames(anim: Animation, size: int, ss: int, repeat: int, device: str, renderer: str):
    """The frames alone (no encoding, no thumbnail)."""
    options = RenderOptions(size=size, supersample=ss)
    return best_of(lambda: sum(1 for _ in render_preview_frames(anim, options, device=device,
                                                                **_renderer_kwargs(renderer))), repeat)


def bench_differentiable(anim: Animation, size: int, frames: int, repeat: int, device: str) -> float:
    verts = posed_vertices(anim, device)[:frames].clone().requires_grad_(True)
    faces = torch.from_numpy(anim.rig.mesh.faces).to(device)
    cams = frame_cameras(verts.detach(), "three_quarter")
    mat = Material.from_mesh(anim.rig.mesh, device)

    def step():
        img = render_frames(verts, faces, cams, size, material=mat)
        img.mean().backward()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
    return best_of(step, repeat)


def bench_moderngl(anim: Animation, size: int, samples: int, repeat: int) -> float | str:
    """Same posed frames through OpenGL (MSAA) + readback + the same H.264 encode."""
    try:
        import moderngl
        ctx = moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # no EGL / no moderngl: say why in the table
        return f"unavailable ({type(exc).__name__})"
    verts = posed_vertices(anim)
    T = verts.shape[0]
    faces = anim.rig.mesh.faces
    from pipeline.render.shading import vertex_normals
    normals = vertex_normals(verts, torch.from_numpy(faces)).numpy()
    cams = frame_cameras(verts, "three_quarter")
    fy = 1 / math.tan(cams.fov_y / 2)
    near, far = 0.05, 100.0
    P = np.array([[fy, 0, 0, 0], [0, fy, 0, 0], [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                  [0, 0, -1, 0]], np.float32)
    MVP = (P @ cams.world_to_view[0, 0].numpy()).astype(np.float32)
    prog = ctx.program(vertex_shader="""
        #version 330
        uniform mat4 mvp; uniform mat3 view_rot;
        in vec3 pos; in vec3 nrm; in vec2 uv;
        out vec3 n_cam; out vec2 v_uv;
        void main() { gl_Position = mvp * vec4(pos, 1.0); n_cam = view_rot * nrm; v_uv = uv; }""",
        fragment_shader="""
        #version 330
        uniform sampler2D tex; in vec3 n_cam; in vec2 v_uv; out vec4 color;
        void main() {
            vec3 l = normalize(vec3(-0.45, 0.6, 0.66));
            vec3 n = normalize(n_cam); if (!gl_FrontFacing) n = -n;
            color = vec4(texture(tex, v_uv).rgb * (0.42 + 0.68 * max(dot(n, l), 0.0)), 1.0); }""")
    prog["mvp"].write(MVP.T.copy().tobytes())
    prog["view_rot"].write(cams.world_to_view[0, 0, :3, :3].numpy().T.copy().astype(np.float32).tobytes())
    texture = ctx.texture(anim.rig.mesh.texture.shape[1::-1], 3, np.ascontiguousarray(anim.rig.mesh.texture).tobytes())
    texture.use(0)
    ibo = ctx.buffer(faces.astype(np.int32).tobytes())
    uv_buf = ctx.buffer(anim.rig.mesh.uv.astype(np.float32).tobytes())
    fbo = ctx.framebuffer([ctx.renderbuffer((size, size), 4, samples=samples)],
                          ctx.depth_renderbuffer((size, size), samples=samples))
    resolve = ctx.simple_framebuffer((size, size))
    ctx.enable(moderngl.DEPTH_TEST)

    def run():
        pos_buf = ctx.buffer(reserve=verts.shape[1] * 12)
        nrm_buf = ctx.buffer(reserve=verts.shape[1] * 12)
        vao = ctx.vertex_array(prog, [(pos_buf, "3f", "pos"), (nrm_buf, "3f", "nrm"), (uv_buf, "2f", "uv")], ibo)
        frames = []
        for t in range(T):
            pos_buf.write(verts[t].numpy().astype(np.float32).tobytes())
            nrm_buf.write(normals[t].astype(np.float32).tobytes())
            fbo.use()
            fbo.clear(0.93, 0.94, 0.96, 1.0)
            vao.render()
            ctx.copy_framebuffer(resolve, fbo)
            img = np.frombuffer(resolve.read(components=3), np.uint8).reshape(size, size, 3)[::-1]
            frames.append(img)
        with tempfile.TemporaryDirectory() as d:
            write_mp4(frames, Path(d) / "gl.mp4", anim.fps)
    return best_of(run, repeat)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--supersample", type=int, default=2, help="per axis: 2 → 4 samples/pixel")
    ap.add_argument("--diff-size", type=int, default=256)
    ap.add_argument("--diff-frames", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--no-gl", action="store_true", help="skip the moderngl comparison")
    ap.add_argument("--frames-only", action="store_true",
                    help="only the preview's frames-only cases (the per-frame figure #22 compares)")
    args = ap.parse_args()
    rig = textured_biped()
    anim = Animation(rig, walk(rig, args.frames), fps=24)
    F = len(rig.mesh.faces)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"mesh: {F} faces, {len(rig.mesh.vertices)} vertices, 256² texture; T = {args.frames}; "
          f"device {args.device}, {torch.get_num_threads()} torch threads, "
          f"load average {os.getloadavg()[0]:.1f}")
    ss = args.supersample
    samples = args.frames * (args.size * ss) ** 2
    rows = []
    follow = Animation(rig, walk(rig, args.frames, travel=3.0), fps=24)
    for renderer in preview_renderers():
        # 3 m is well past the "auto" view's follow threshold: one camera per frame.
        for label, clip in (("", anim), (", camera following a 3 m walk", follow)):
            rows.append((f"preview {args.size}² ×{ss * ss} spp{label}, {renderer}: frames only",
                         bench_frames(clip, args.size, ss, args.repeat, args.device, renderer), samples, None))
            if args.frames_only:
                continue
            rows.append((f"preview {args.size}² ×{ss * ss} spp{label}, {renderer}: render+encode",
                         bench_preview(clip, args.size, ss, args.repeat, args.device, renderer), samples,
                         6.0 if not label else None))
    if not args.frames_only:
        rows.append((f"differentiable fwd+bwd {args.diff_size}² × {args.diff_frames} frames",
                     bench_differentiable(anim, args.diff_size, args.diff_frames, args.repeat, args.device),
                     args.diff_frames * args.diff_size ** 2, 4.0))
    if not args.no_gl and not args.frames_only:
        gl = bench_moderngl(anim, args.size, ss * ss, args.repeat)
        name = f"moderngl EGL {ss * ss}×MSAA (no floor/shadow) +encode"
        rows.append((name, gl, samples, None) if not isinstance(gl, str) else (f"{name}: {gl}", None, 0, None))
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print("| case | wall s | CPU s | ms / frame (wall) | ms / frame (CPU) | target s | Gpix·face/s (wall) |")
    print("|---|---|---|---|---|---|---|")
    for name, t, px, target in rows:
        if t is None:
            print(f"| {name} | | | | | | |")
            continue
        wall, cpu = t
        goal = f"{target:.1f}" if target else ""
        n = args.diff_frames if name.startswith("differentiable") else args.frames
        print(f"| {name} | {wall:.2f} | {cpu:.2f} | {1000 * wall / n:.1f} | {1000 * cpu / n:.1f} | {goal} | "
              f"{px * F / wall / 1e9:.1f} |")


if __name__ == "__main__":
    main()
