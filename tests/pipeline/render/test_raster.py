"""Visibility: exact pixel sets for hand-computed triangles, watertight meshes, depth order, and
analytic coverage of a quad and a sphere's silhouette."""

import math

import numpy as np
import torch

from pipeline.render import Material, rasterize, render_layers
from pipeline.render.shading import face_adjacency
from tests.pipeline.render.conftest import front_camera
from tests.pipeline.render.meshes import quad, uv_sphere


def screen_tri(points, depth=2.0):
    v = torch.tensor([[x, y, depth] for x, y in points], dtype=torch.float32)[None]
    return v, torch.tensor([[0, 1, 2]])


def test_right_triangle_covers_exactly_the_pixel_centres_inside():
    # Centres (j+½, i+½) lie inside iff i + j ≤ 7.2 − 1, i.e. i + j ≤ 7: 8+7+…+1 = 36 pixels.
    v, f = screen_tri([(0, 0), (8.2, 0), (0, 8.2)])
    r = rasterize(v, f, 12, 12)
    i, j = np.mgrid[0:12, 0:12]
    assert np.array_equal(r.face[0].numpy() == 0, i + j <= 7)
    # Winding does not matter without culling; culling keeps only counter-clockwise (as seen) faces.
    assert (rasterize(v, f.flip(1), 12, 12).face[0] == 0).sum() == 36
    front = rasterize(v, f, 12, 12, cull_backfaces=True).face[0] == 0
    back = rasterize(v, f.flip(1), 12, 12, cull_backfaces=True).face[0] == 0
    assert front.sum() + back.sum() == 36 and min(front.sum(), back.sum()) == 0


def test_jittered_grid_is_watertight_and_depth_is_one_over_w():
    # A 9×9 vertex grid with jittered interior vertices covering [0, 32]²: no crack, no hole.
    g = torch.linspace(0, 32, 9)
    yy, xx = torch.meshgrid(g, g, indexing="ij")
    gen = torch.Generator().manual_seed(0)
    jitter = (torch.rand(2, 9, 9, generator=gen) - 0.5) * 3.0
    jitter[:, [0, -1], :] = 0
    jitter[:, :, [0, -1]] = 0
    pts = torch.stack([xx + jitter[0], yy + jitter[1], torch.full_like(xx, 4.0)], -1).reshape(1, -1, 3)
    faces = []
    for r in range(8):
        for c in range(8):
            a = r * 9 + c
            faces += [[a, a + 1, a + 10], [a, a + 10, a + 9]]
    r = rasterize(pts, torch.tensor(faces), 32, 32)
    assert bool(r.covered.all())
    assert torch.allclose(r.inv_depth, torch.full((1, 32, 32), 0.25))


def test_nearer_face_wins_whatever_the_order():
    near, _ = screen_tri([(0, 0), (10, 0), (0, 10)], depth=1.0)
    far, _ = screen_tri([(0, 0), (10, 0), (0, 10)], depth=3.0)
    v = torch.cat([far, near], 1)
    for faces, winner in (([[0, 1, 2], [3, 4, 5]], 1), ([[3, 4, 5], [0, 1, 2]], 0)):
        r = rasterize(v, torch.tensor(faces), 10, 10)
        assert (r.face[0][r.covered[0]] == winner).all()


def test_batch_images_are_independent():
    a, f = screen_tri([(0, 0), (6.2, 0), (0, 6.2)])
    b, _ = screen_tri([(10, 10), (3.7, 10), (10, 3.7)])
    r = rasterize(torch.cat([a, b]), f, 12, 12)
    assert np.array_equal(r.face[0].numpy(), rasterize(a, f, 12, 12).face[0].numpy())
    assert np.array_equal(r.face[1].numpy(), rasterize(b, f, 12, 12).face[0].numpy())


def test_small_fragment_budget_gives_the_same_image():
    sphere = uv_sphere(rings=12, segs=24)
    v = torch.from_numpy(sphere.vertices)[None]
    cam = front_camera(3.0)
    from pipeline.render.camera import project
    s = project(v, cam.for_frames(1), cam, 64, 64)[:, 0]
    f = torch.from_numpy(sphere.faces)
    assert torch.equal(rasterize(s, f, 64, 64).face, rasterize(s, f, 64, 64, max_fragments=97).face)


def test_unit_quad_coverage_matches_its_projected_area():
    # Quad of side 1 at distance d: its side spans f·(1/d)·H/2 pixels.
    H, d, fov = 96, 3.0, 40.0
    m = quad()
    side = (1 / math.tan(math.radians(fov / 2))) / d * H / 2
    layers = render_layers(torch.from_numpy(m.vertices)[None], torch.from_numpy(m.faces),
                           front_camera(d, fov), H, material=Material.from_mesh(m))
    assert abs(float(layers.alpha.sum()) - side ** 2) < 0.01 * side ** 2
    hard = int((layers.face >= 0).sum())
    assert abs(hard - side ** 2) <= 4 * side  # whole pixels only: at most one row/column per edge


def test_sphere_silhouette_radius_within_one_pixel():
    # The silhouette of a sphere (radius r, distance D) is a circle of NDC radius f·r/√(D² − r²).
    H, D, fov = 128, 4.0, 40.0
    m = uv_sphere(rings=48, segs=96)
    f = 1 / math.tan(math.radians(fov / 2))
    expected = f / math.sqrt(D * D - 1) * H / 2
    layers = render_layers(torch.from_numpy(m.vertices)[None], torch.from_numpy(m.faces),
                           front_camera(D, fov), H, material=Material.from_mesh(m))
    alpha = layers.alpha[0, 0]
    assert abs(math.sqrt(float(alpha.sum()) / math.pi) - expected) < 1.0
    ys, xs = torch.nonzero(layers.face[0, 0] >= 0, as_tuple=True)
    radius_rows = (ys.max() - ys.min() + 1) / 2
    assert abs(float(radius_rows) - expected) < 1.0
    # Soft edges stay soft: some partial alphas, all inside [0, 1].
    assert ((alpha > 0.05) & (alpha < 0.95)).sum() > 2 * math.pi * expected * 0.5
    assert float(alpha.min()) >= 0 and float(alpha.max()) <= 1


def test_face_adjacency_welds_seams_of_a_closed_sphere():
    m = uv_sphere(rings=6, segs=8)
    faces = torch.from_numpy(m.faces)
    assert (face_adjacency(faces) < 0).any()          # by index: the UV seam is open
    adj = face_adjacency(faces, torch.from_numpy(m.vertices))
    assert (adj >= 0).all()
    for f in range(len(m.faces)):
        for k in range(3):
            assert f in adj[adj[f, k]].tolist()
