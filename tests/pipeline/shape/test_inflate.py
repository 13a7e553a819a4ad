"""Inflation: closed manifold meshes, analytic height profiles, holes, face budget, UVs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from pipeline.shape.inflate import inflate, inside_loop


def _disk(r=150, size=400):
    m = np.zeros((size, size), np.uint8)
    cv2.circle(m, (size // 2, size // 2), r, 1, -1)
    return m.astype(bool)


def _world(im):
    return trimesh.Trimesh(im.vertices * [1, -1, 1], im.faces, process=False)


def _check_closed(im):
    tm = _world(im)
    assert tm.is_watertight
    assert tm.is_winding_consistent
    assert tm.volume > 0                      # outward orientation
    assert tm.area_faces.min() > 1e-6          # no degenerate faces
    return tm


def test_disk_is_closed_and_has_the_analytic_height():
    im = inflate(_disk(150), face_budget=4000)
    tm = _check_closed(im)
    # −Δf = 1 on a disk of radius R: f(0) = R²/4, so h(0) = √(2 f(0)) = R/√2.
    centre = np.argmin(np.linalg.norm(im.vertices[:, :2] - 200, axis=1))
    assert im.half_depth[centre] == pytest.approx(150 / np.sqrt(2), rel=0.04)
    # Thickness grows with local width: half as wide → half as deep.
    small = inflate(_disk(75), face_budget=4000)
    assert small.half_depth.max() == pytest.approx(im.half_depth.max() / 2, rel=0.05)
    # Volume 2∫h dA = 4πR³ / (3√2): a sphere flattened by 1/√2.
    assert tm.volume == pytest.approx(4 * np.pi * 150 ** 3 / (3 * np.sqrt(2)), rel=0.04)


def test_long_strip_has_a_round_cross_section():
    m = np.zeros((200, 900), bool)
    m[60:140, 50:850] = True                  # half-width a = 40
    im = inflate(m, face_budget=6000)
    _check_closed(im)
    # The outline runs through the centres of the edge pixels: rows 60 and 139.
    a, centre = 39.5, 99.5
    y = im.vertices[:, 1] - centre
    mid = (np.abs(im.vertices[:, 0] - 450) < 40) & (np.abs(y) < 0.8 * a)
    # On a strip −Δf = 1 gives f = (a² − y²)/2 and h = √(a² − y²): a circle of radius a.
    expect = np.sqrt(a ** 2 - y[mid] ** 2)
    assert np.abs(im.half_depth[mid] - expect).max() < 0.05 * a


def test_holes_stay_holes():
    m = _disk(150)
    cv2.circle(m.view(np.uint8), (200, 200), 50, 0, -1)
    im = inflate(m, face_budget=4000)
    tm = _check_closed(im)
    assert tm.euler_number == 0                # a torus: genus 1
    # Nothing is inside the hole.
    assert (np.linalg.norm(im.vertices[:, :2] - 200, axis=1) < 48).sum() == 0


@pytest.mark.parametrize("budget", [1500, 8000])
def test_face_budget_is_respected(budget):
    im = inflate(_disk(180), face_budget=budget)
    assert 0.75 * budget <= len(im.faces) <= 1.1 * budget


def test_front_and_back_share_the_drawing_as_texture():
    im = inflate(_disk(150), face_budget=3000)
    u, v = im.vertices[:, 0], im.vertices[:, 1]
    np.testing.assert_allclose(im.uv[:, 0], (u + 0.5) / 400, atol=1e-5)
    np.testing.assert_allclose(im.uv[:, 1], (v + 0.5) / 400, atol=1e-5)
    front, back = im.front & (im.vertices[:, 2] > 0), ~im.front
    assert back.sum() == front.sum()           # every inner front vertex has a mirrored twin
    assert (im.vertices[back, 2] < 0).all()
    # A back vertex sits behind its twin and samples the same texel: the drawing seen mirrored.
    twin = {tuple(np.round(p, 6)): i for i, p in enumerate(im.vertices[front][:, :2])}
    fu = im.uv[front]
    for p, uv in zip(im.vertices[back][:25, :2], im.uv[back][:25]):
        np.testing.assert_allclose(uv, fu[twin[tuple(np.round(p, 6))]])


def test_an_outline_whose_resampling_crosses_itself_is_still_inflated(tmp_path):
    # A phone-stored JPEG of a drawing, read upright at 256 px, gave a silhouette with a neck
    # thinner than the outline's spacing; its resampled outline crossed itself and the
    # triangulation failed. The neck is dropped instead.
    from PIL import Image

    from pipeline.shape.inflate import _without_thin_necks
    from pipeline.shape.image_io import load_image, resize_long_side
    from pipeline.shape.silhouette import silhouette_from_rgba
    from tests.pipeline.rigging import sketches

    exif = Image.Exif()
    exif[0x0112] = 6
    path = tmp_path / "photo.jpg"
    Image.fromarray(np.ascontiguousarray(np.rot90(sketches.six_armed().image[..., :3], 1))).save(
        path, "JPEG", quality=90, exif=exif.tobytes())
    work, _ = resize_long_side(load_image(path), 256)
    mask = silhouette_from_rgba(work)
    necks = _without_thin_necks(mask, 3.0)
    assert 0.7 * mask.sum() < necks.sum() < mask.sum()
    mesh = inflate(mask, face_budget=1500)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert 1000 < len(mesh.faces) < 1800


def _inside_by_ray(loop: np.ndarray, p: np.ndarray) -> bool:
    """One point, one edge at a time: a horizontal ray to the left, counting crossings."""
    count = 0
    for (ax, ay), (bx, by) in zip(loop, np.roll(loop, -1, axis=0)):
        if (ay > p[1]) != (by > p[1]) and p[0] < ax + (p[1] - ay) * (bx - ax) / (by - ay):
            count += 1
    return count % 2 == 1


def test_inside_loop_on_a_hand_drawn_l_shape():
    # An L: the 2 × 2 square without its top-right unit square.
    loop = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    points = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5], [-0.5, 1.0], [2.5, 0.5], [1.0, 3.0]])
    assert inside_loop(loop, points).tolist() == [True, True, True, False, False, False, False]


def test_inside_loop_matches_ray_casting_on_a_ragged_outline():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    r = 1 + 0.4 * np.sin(7 * t) + 0.1 * rng.standard_normal(300)        # star-like, self-touching dents
    loop = np.stack([r * np.cos(t), r * np.sin(t)], 1)
    points = rng.uniform(-1.6, 1.6, (2000, 2))
    fast = inside_loop(loop, points)
    assert fast.tolist() == [_inside_by_ray(loop, p) for p in points]
    assert 0.2 < fast.mean() < 0.6                                       # both sides are exercised
