"""The OpenGL preview against the torch renderer, frame by frame, on bodies of every material
(texture, vertex colours, plain clay), closed and open meshes, fixed and following cameras.

Side-by-side pictures (torch | OpenGL | 8 × |difference|) go to test-artifacts/render/.
"""

import numpy as np
import pytest
from PIL import Image

from pipeline.config import RenderOptions
from pipeline.render import gl
from pipeline.render.preview import render_preview_frames, preview_renderer, write_preview
from pipeline.types import Animation, Mesh, MotionParams, Rig
from tests.pipeline.render.meshes import checker, uv_sphere
from tools.synthetic import make_rig

pytestmark = pytest.mark.skipif(gl.gl_context() is None,
                                reason=f"no OpenGL here: {gl.gl_unavailable_reason()}")

# Bounds in 8-bit levels. The two rasterizers differ only in which pixels an edge's samples
# fall on (OpenGL's fill rule against the torch scan-line rule), the shadow's depth
# interpolation and texture-filter rounding, so differences are a few levels on a few edge pixels.
MEAN_BOUND = 0.6          # mean |difference| over the whole frame
CHARACTER_MEAN_BOUND = 3.0  # mean |difference| over the pixels the character covers in either
ALPHA_BOUND = 0.01         # mean |coverage difference|


def _walk(rig: Rig, frames: int, travel: float) -> MotionParams:
    J = rig.skeleton.num_joints
    s = np.arange(frames) / (frames - 1)
    rot = np.zeros((frames, J, 3), np.float32)
    for j, (label, side) in enumerate(zip(rig.skeleton.labels, rig.skeleton.sides)):
        sign = 1 if side == "left" else -1
        if label in ("leg_upper", "arm_upper"):
            rot[:, j, 0] = 0.5 * sign * np.sin(2 * np.pi * s) * (1 if label == "leg_upper" else -1)
    root = np.zeros((frames, 3), np.float32)
    root[:, 2] = travel * s
    return MotionParams(rot, root, np.zeros((frames, J, 3)))


def _textured(rig: Rig, repeat: float = 1.0) -> Rig:
    """The rig with a cylindrical UV map (u wraps ``repeat`` times: REPEAT addressing)."""
    v = rig.mesh.vertices
    u = (np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi) + 0.5) * repeat
    uv = np.stack([u, 1 - v[:, 1] / v[:, 1].max()], 1).astype(np.float32)
    mesh = Mesh(v, rig.mesh.faces, uv=uv, texture=checker(8, 8, seed=3))
    return Rig(mesh, rig.skeleton, rig.skin_indices, rig.skin_weights, rig.inverse_bind, rig.morphology)


def _open_sheet_rig() -> Rig:
    """A UV sphere cut open (its top cap removed): back faces show, so no culling. Plain clay."""
    base = make_rig("biped")
    sphere = uv_sphere(radius=0.3, rings=10, segs=16)
    keep = sphere.faces[(sphere.vertices[sphere.faces][:, :, 1] < 0.2).all(1)]
    verts = sphere.vertices + np.array([0.0, 0.35, 0.0], np.float32)
    V = len(verts)
    idx = np.zeros((V, 4), np.int64)
    w = np.zeros((V, 4), np.float32)
    w[:, 0] = 1.0
    return Rig(Mesh(verts, keep), base.skeleton, idx, w, base.inverse_bind, "non-living")


CASES = {
    # name: (rig, travel m, view, supersample)
    "textured biped, following camera": (lambda: _textured(make_rig("biped")), 2.5, "auto", 2),
    "vertex-coloured quadruped, three-quarter": (lambda: make_rig("quadruped"), 0.0, "three_quarter", 2),
    "texture repeated 3×, front, 3×3 samples": (lambda: _textured(make_rig("biped"), 3.0), 0.2, "front", 3),
    "open clay shell, side, 1 sample": (_open_sheet_rig, 0.3, "side", 1),
}


def _frames(anim: Animation, options: RenderOptions, renderer: str):
    out = [(f.copy(), a.copy()) for _, f, a in render_preview_frames(anim, options, renderer=renderer)]
    return np.stack([f for f, _ in out]), np.stack([a for _, a in out])


@pytest.mark.parametrize("name", list(CASES))
def test_opengl_preview_matches_the_torch_renderer_frame_by_frame(name, artifacts):
    make, travel, view, ss = CASES[name]
    rig = make()
    anim = Animation(rig, _walk(rig, 6, travel), fps=24)
    options = RenderOptions(size=128, supersample=ss, view=view)
    ref, ref_alpha = _frames(anim, options, "torch")
    new, new_alpha = _frames(anim, options, "opengl")
    assert new.shape == ref.shape == (6, 128, 128, 3) and new.dtype == np.uint8
    diff = np.abs(new.astype(np.int32) - ref.astype(np.int32))
    body = (ref_alpha > 0) | (new_alpha > 0)
    for t in range(len(ref)):
        assert body[t].mean() > 0.01, "the character is in view"
        assert diff[t].mean() < MEAN_BOUND, (t, diff[t].mean())
        assert diff[t][body[t]].mean() < CHARACTER_MEAN_BOUND, (t, diff[t][body[t]].mean())
        assert np.abs(new_alpha[t] - ref_alpha[t]).mean() < ALPHA_BOUND
    # The frames differ over time (the character moves), both renderers alike.
    assert np.abs(ref[len(ref) // 3].astype(int) - ref[0].astype(int)).mean() > 0.3
    t = len(ref) // 2
    side = np.concatenate([ref[t], new[t], np.clip(diff[t] * 8, 0, 255).astype(np.uint8)], 1)
    Image.fromarray(side).resize((side.shape[1] * 2, side.shape[0] * 2), Image.Resampling.NEAREST).save(
        artifacts / f"gl_vs_torch_{name.split(',')[0].replace(' ', '_')}.png")


def test_the_contact_shadow_is_the_torch_paths_shadow_map():
    """The shadow map drawn by OpenGL (from below, blurred twice) equals `shadow_maps`."""
    from pipeline.render.preview import PREVIEW_LIGHTING, PreviewScene, _nice_spacing
    from pipeline.render.shading import vertex_normals

    rig = make_rig("quadruped")
    scene = PreviewScene.build(Animation(rig, _walk(rig, 4, 0.3), fps=24), RenderOptions(size=64))
    source = gl.GLFrameSource(gl.gl_context(), scene.faces, scene.material, scene.vertices.shape[1], 64, 2,
                              PREVIEW_LIGHTING, (0.9, 0.9, 0.9), scene.cull)
    try:
        source.set_stage(scene.stage.region, scene.stage.height, _nice_spacing(scene.stage.height / 2))
        for t in range(4):
            v = scene.vertices[t:t + 1]
            source.render(v, vertex_normals(v, scene.faces), scene.cameras(t, t + 1))
            w, h = source.shadow.size
            ours = np.frombuffer(source.shadow.read(), np.float32).reshape(h, w)
            ref = scene.shadows(t, t + 1)[0, 0].numpy()
            assert ours.shape == (ref.shape[0] + 2, ref.shape[1] + 2)
            assert np.all(ours[[0, -1]] == 0) and np.all(ours[:, [0, -1]] == 0)   # the zero border
            assert ref.max() > 0.2
            np.testing.assert_allclose(ours[1:-1, 1:-1], ref, atol=2e-3)
    finally:
        source.release()


def test_the_renderer_choice_falls_back_to_torch_and_says_why(monkeypatch, tmp_path):
    assert preview_renderer("auto") == ("opengl", None)
    assert preview_renderer("opengl") == ("opengl", None)
    assert preview_renderer("torch") == ("torch", None)
    monkeypatch.setenv("S2M_PREVIEW_GL", "0")
    name, why = preview_renderer("auto")
    assert name == "torch" and "S2M_PREVIEW_GL=0" in why
    # write_preview follows the choice: with OpenGL off it never touches the OpenGL path.
    import pipeline.render.preview as preview

    def no_gl(*args, **kwargs):
        raise AssertionError("the OpenGL path ran")

    monkeypatch.setattr(preview, "_gl_chunks", no_gl)
    rig = make_rig("biped")
    anim = Animation(rig, _walk(rig, 4, 0.0), fps=24)
    paths = write_preview(anim, tmp_path, RenderOptions(size=64, supersample=1, view="front"))
    from pipeline.io.video import probe_mp4
    assert probe_mp4(paths["preview.mp4"]).frames == 4


def test_frames_are_streamed_chunk_by_chunk():
    """The OpenGL path yields frames before the clip is drawn, in order, each chunk in its own
    buffer (no stack of every frame)."""
    rig = make_rig("biped")
    anim = Animation(rig, _walk(rig, 20, 0.0), fps=24)
    frames = render_preview_frames(anim, RenderOptions(size=64, supersample=1, view="front"),
                                   chunk=8, renderer="opengl")
    seen, buffers = [], set()
    for t, frame, alpha in frames:
        seen.append(t)
        buffers.add(id(frame.base))
        assert frame.shape == (64, 64, 3) and alpha.shape == (64, 64)
    assert seen == list(range(20)) and len(buffers) == 3            # chunks of 8, 8 and 4


def test_a_second_preview_in_the_process_reuses_the_compiled_programs():
    from pipeline.render.preview import PREVIEW_LIGHTING, PreviewScene, _nice_spacing

    rig = make_rig("biped")
    scene = PreviewScene.build(Animation(rig, _walk(rig, 4, 0.0), fps=24), RenderOptions(size=64))
    sources = []
    for _ in range(2):
        source = gl.GLFrameSource(gl.gl_context(), scene.faces, scene.material, scene.vertices.shape[1], 64, 2,
                                  PREVIEW_LIGHTING, (0.9, 0.9, 0.9), scene.cull)
        source.set_stage(scene.stage.region, scene.stage.height, _nice_spacing(scene.stage.height / 2))
        sources.append((source.character, source.floor_ground, source.resolve, source.shadow_program))
        source.release()
    assert all(a is b for a, b in zip(*sources))


def test_the_opengl_character_colour_matches_the_torch_layers():
    """The character alone (premultiplied colour, for the GIF, sprites and WebM) from OpenGL's
    resolved samples against the torch renderer's layer."""
    from pipeline.render.preview import render_preview_layers

    rig = _textured(make_rig("biped"))
    anim = Animation(rig, _walk(rig, 4, 0.0), fps=24)
    options = RenderOptions(size=96, supersample=2, view="front")
    ref = [c for _, _, _, c in render_preview_layers(anim, options, renderer="torch")]
    new = [c for _, _, _, c in render_preview_layers(anim, options, renderer="opengl")]
    for a, b in zip(ref, new):
        assert b.shape == a.shape == (96, 96, 4) and b.dtype == a.dtype == np.uint8
        assert a[..., 3].max() == 255 and (a[..., 3] == 0).mean() > 0.5   # the character is there, alone
        diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
        assert diff.mean() < 0.6 * 3 and diff.max() < 0.6 * 255
        assert (b[..., :3] <= b[..., 3:]).all()                           # premultiplied


def test_redrawing_only_the_changed_ground_gives_the_same_frames(monkeypatch):
    """A fixed camera redraws the ground only where the last frame's character or shadow was or
    this frame's shadow is; that must give byte for byte the frames of a full redraw."""
    rig = _textured(make_rig("biped"))
    anim = Animation(rig, _walk(rig, 6, 0.6), fps=24)                    # walks across a fixed view
    options = RenderOptions(size=128, supersample=2, view="three_quarter")
    partial, partial_alpha = _frames(anim, options, "opengl")
    monkeypatch.setattr(gl.GLFrameSource, "_shadow_screen_box", lambda self, view_proj, cells: (0, 0, 128, 128))
    full, full_alpha = _frames(anim, options, "opengl")
    assert np.array_equal(partial, full) and np.array_equal(partial_alpha, full_alpha)
    assert np.abs(full[-1].astype(int) - full[0].astype(int)).max() > 50   # the character moved


def test_a_held_view_blended_on_the_cpu_matches_the_full_gl_frames(monkeypatch):
    """A fixed camera's frames after the first are the kept ground, redrawn where the shadow
    changed, with the read-back character blended over it by OpenCV. Drawn instead the way a
    view seen once is (floor, shadow and blend all in GL), they differ by at most a level of
    rounding, and only at a few pixels."""
    rig = _textured(make_rig("biped"))
    anim = Animation(rig, _walk(rig, 6, 0.6), fps=24)
    options = RenderOptions(size=128, supersample=2, view="three_quarter")
    held, held_alpha = _frames(anim, options, "opengl")
    monkeypatch.setattr(gl.GLFrameSource, "_view_holds", lambda self, key: False)
    full, full_alpha = _frames(anim, options, "opengl")
    diff = np.abs(held.astype(int) - full.astype(int))
    assert diff.max() <= 1 and (diff > 0).mean() < 0.02
    assert np.array_equal(held_alpha, full_alpha)
    assert np.array_equal(held[0], full[0])                             # the first frame is GL's in both
    assert np.abs(full[-1].astype(int) - full[0].astype(int)).max() > 50   # the character moved
