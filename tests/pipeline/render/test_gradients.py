"""Gradients w.r.t. vertex positions: finite differences, and a pose fit that converges."""

import math

import pytest
import torch

from pipeline.kinematics import axis_angle_to_matrix
from pipeline.render import Material, render_frames, render_layers
from tests.pipeline.render.conftest import front_camera
from tests.pipeline.render.meshes import checker, cube, uv_sphere


def test_pixel_gradients_match_central_differences_off_visibility_changes():
    m = uv_sphere(radius=0.8, rings=10, segs=16)
    dt = torch.float64
    v0 = torch.from_numpy(m.vertices).to(dt)[None]
    f = torch.from_numpy(m.faces)
    mat = Material.from_mesh(m, dtype=dt)
    cam = front_camera(3.0, dtype=dt)
    gen = torch.Generator().manual_seed(1)
    # Coincident vertices (seam, poles) move together, as skinned duplicates do.
    _, canon = torch.unique(torch.round(v0[0] * 1e5), dim=0, return_inverse=True)
    delta = (torch.randn(v0.shape, generator=gen, dtype=dt) * 0.3)[:, canon]

    def image(v):
        return render_frames(v, f, cam, 48, material=mat, sigma=0.6)

    def faces_of(v):
        return render_layers(v, f, cam, 48, material=mat).face

    analytic = torch.autograd.functional.jvp(image, v0, delta)[1]   # grid_sample lacks forward AD
    eps = 1e-4
    numeric = (image(v0 + eps * delta) - image(v0 - eps * delta)) / (2 * eps)
    same = (faces_of(v0) == faces_of(v0 + eps * delta)) & (faces_of(v0) == faces_of(v0 - eps * delta))
    # Pixels whose 3×3 neighbourhood keeps its faces: their soft-band membership is unchanged too.
    stable = (-torch.nn.functional.max_pool2d(-same[0].double(), 3, 1, 1)).bool()
    mask = stable[:, None].expand_as(analytic)
    a, n = analytic[mask], numeric[mask]
    assert mask.float().mean() > 0.9
    assert float(n.abs().max()) > 0.01                      # the test sees real gradients
    assert float((a - n).norm() / n.norm()) < 5e-2
    # The soft silhouette carries gradient onto background pixels next to the outline.
    outline = (faces_of(v0)[0] < 0) & stable[0]
    assert float(analytic[0, 0][:, outline[0]].abs().sum()) > 0


@pytest.mark.slow
def test_fitting_the_pose_of_a_textured_cube_reduces_the_loss_by_90_percent():
    m = cube(0.8, texture=checker(4, 8))
    v = torch.from_numpy(m.vertices)
    f = torch.from_numpy(m.faces)
    mat = Material.from_mesh(m)
    cam = front_camera(3.2)

    def render(rot, shift):
        posed = v @ axis_angle_to_matrix(rot).T + shift
        return render_frames(posed[None], f, cam, 64, material=mat, sigma=1.0)

    with torch.no_grad():
        target = render(torch.tensor([0.35, -0.55, 0.15]), torch.tensor([0.10, -0.06, 0.0]))
    rot = torch.tensor([0.05, -0.2, 0.0], requires_grad=True)
    shift = torch.zeros(3, requires_grad=True)
    opt = torch.optim.Adam([rot, shift], lr=0.03)
    losses = []
    for _ in range(100):
        opt.zero_grad()
        loss = ((render(rot, shift) - target) ** 2).mean()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert min(losses[-10:]) < 0.1 * losses[0]
    assert math.isfinite(losses[-1])


def test_frames_and_views_batch_like_single_renders_and_chunking_changes_nothing():
    from pipeline.render import orbit_cameras
    from pipeline.render.camera import Cameras
    m = cube(0.6)
    f = torch.from_numpy(m.faces)
    base = torch.from_numpy(m.vertices) + torch.tensor([0.0, 0.3, 0.0])
    verts = torch.stack([base, base + torch.tensor([0.1, 0.0, 0.0])])            # T = 2
    cams = orbit_cameras(verts, torch.tensor([0.0, 60.0, 150.0]), torch.tensor([10.0, 20.0, 30.0]))
    mat = Material.from_mesh(m)
    batch = render_frames(verts, f, cams, 40, material=mat)
    assert batch.shape == (2, 3, 3, 40, 40)
    one = Cameras(cams.world_to_view[:, 1:2], cams.eye[:, 1:2], cams.fov_y)
    single = render_frames(verts[1:], f, one, 40, material=mat)
    assert torch.allclose(batch[1, 1], single[0, 0], atol=1e-5)   # batched matmul rounding only
    chunked = render_frames(verts, f, cams, 40, material=mat, max_pixels=40 * 40)
    assert torch.allclose(batch, chunked, atol=1e-6)


def test_silhouette_alone_carries_enough_gradient_to_fit_a_translation():
    # Flat, unlit colour: the only signal is where the outline lies, so this fit works only if
    # the soft silhouette passes gradients to the vertices.
    from pipeline.render import Lighting
    m = uv_sphere(radius=0.5, rings=12, segs=24)
    v = torch.from_numpy(m.vertices)
    f = torch.from_numpy(m.faces)
    flat = Lighting(ambient=1.0, diffuse=0.0)
    mat = Material(base_color=(0.2, 0.3, 0.8))
    cam = front_camera(3.0)

    def render(shift):
        return render_frames((v + shift)[None], f, cam, 48, material=mat, lighting=flat, sigma=1.0)

    goal = torch.tensor([0.25, -0.15, 0.0])
    with torch.no_grad():
        target = render(goal)
    shift = torch.zeros(3, requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.02)
    for _ in range(60):
        opt.zero_grad()
        ((render(shift) - target) ** 2).mean().backward()
        opt.step()
    assert torch.allclose(shift.detach()[:2], goal[:2], atol=0.02)
