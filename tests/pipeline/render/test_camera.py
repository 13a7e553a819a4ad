"""Cameras: look-at algebra, auto-framing of a whole motion, presets and batched views."""

import math

import pytest
import torch

from pipeline.errors import InputError
from pipeline.render.camera import (frame_cameras, look_at, orbit_cameras, pixel_rays,
                                    preset_angles, project)
from tools.synthetic import make_rig
from pipeline.kinematics import pose_numpy


def test_look_at_maps_eye_to_origin_and_target_down_minus_z():
    eye = torch.tensor([2.0, 1.0, 3.0])
    target = torch.tensor([0.0, 0.5, 0.0])
    M = look_at(eye, target)
    assert torch.allclose(M[:3, :3] @ M[:3, :3].T, torch.eye(3), atol=1e-6)
    assert torch.allclose(M @ torch.cat([eye, torch.ones(1)]), torch.tensor([0.0, 0, 0, 1]), atol=1e-6)
    t = M @ torch.cat([target, torch.ones(1)])
    assert torch.allclose(t[:2], torch.zeros(2), atol=1e-6)
    assert math.isclose(float(-t[2]), float((target - eye).norm()), rel_tol=1e-6)
    assert float(M[1, 1]) > 0                                 # world up stays up on screen


def walking_vertices():
    rig = make_rig("quadruped")
    T, J = 12, rig.skeleton.num_joints
    rot = torch.zeros(T, J, 3)
    rot[:, 1:, 0] = 0.6 * torch.sin(torch.linspace(0, 2 * math.pi, T))[:, None]
    root = torch.zeros(T, 3)
    root[:, 2] = torch.linspace(0, 1.5, T)                    # walks 1.5 m forwards
    v, _ = pose_numpy(rig, rot.numpy(), root.numpy(), torch.zeros(T, J, 3).numpy())
    return torch.from_numpy(v)


@pytest.mark.parametrize("view", ["auto", "front", "three_quarter", "side", "orbit"])
def test_auto_framing_keeps_every_vertex_of_every_frame_in_view(view):
    v = walking_vertices()
    cams = frame_cameras(v, view)
    # the walk travels 1.5 character heights, so "auto" follows it with one view per frame
    assert cams.world_to_view.shape[0] == (len(v) if view in ("orbit", "auto") else 1)
    s = project(v, cams.for_frames(len(v)), cams, 100, 100)
    assert float(s[..., 2].min()) > 0
    assert float(s[..., :2].min()) >= 0 and float(s[..., :2].max()) <= 100
    # Tight: the whole motion fills most of the frame along at least one axis.
    extent = (s[..., :2].amax((0, 2)) - s[..., :2].amin((0, 2))).amax()
    assert float(extent) > (55 if view == "orbit" else 70)
    # The ground is visible: the bottom centre ray goes down and hits y = 0 in front.
    rays = pixel_rays(cams.world_to_view, cams, 100, 100)
    assert float(rays[..., -1, 50, 1].max()) < 0
    # Unit rays; between the four centre pixels they average to the view axis (−Z of the view).
    torch.testing.assert_close(rays.norm(dim=-1), torch.ones(rays.shape[:-1]), atol=1e-5, rtol=0)
    centre = torch.nn.functional.normalize(rays[..., 49:51, 49:51, :].mean((-3, -2)), dim=-1)
    axis = -cams.world_to_view[..., 2, :3]                             # view −Z in world coords
    torch.testing.assert_close(centre, axis, atol=1e-5, rtol=0)


def test_auto_view_looks_at_the_face_of_a_profile_drawing():
    from pipeline.render.camera import auto_angles

    # a flat slab facing +Z (front-view drawing) and one turned to face ±X (profile drawing)
    slab = torch.tensor([[x, y, z] for x in (-0.4, 0.4) for y in (0.0, 1.0) for z in (-0.05, 0.05)])
    assert auto_angles(slab[None]) == (35.0, 16.0)
    assert auto_angles(slab[None][..., [2, 1, 0]]) == (65.0, 14.0)
    assert auto_angles(slab[None][..., [2, 1, 0]], facing=torch.tensor([-1.0, 0, 0])) == (-65.0, 14.0)


def test_auto_view_follows_a_travelling_character():
    v = walking_vertices()
    cams = frame_cameras(v, "auto")
    target_z = (cams.eye[:, 0] - 0).detach()
    # the camera moves with the walker (1.5 m along +Z) but stays at one distance from it
    assert float(target_z[-1, 2] - target_z[0, 2]) > 1.0
    s = project(v, cams.for_frames(len(v)), cams, 100, 100)
    assert float(s[..., :2].min()) >= 0 and float(s[..., :2].max()) <= 100
    still = frame_cameras(v[:1].expand(len(v), -1, -1), "auto")
    assert still.world_to_view.shape[0] == 1                         # standing still: one view


def test_orbit_loops_and_k_views_batch():
    az, el = preset_angles("orbit", 9)
    assert float(az[-1, 0] - az[0, 0]) == pytest.approx(360.0)
    v = walking_vertices()
    cams = orbit_cameras(v, torch.tensor([0.0, 90.0, 180.0, 270.0]), torch.full((4,), 10.0))
    assert cams.world_to_view.shape == (1, 4, 4, 4) and cams.num_views == 4
    # Each view looks along its requested direction: the camera's +Z axis points back at it.
    back = cams.world_to_view[0, :, 2, :3]
    expected = torch.tensor([[0.0, 0, 1], [1, 0, 0], [0, 0, -1], [-1, 0, 0]]) * math.cos(math.radians(10))
    expected[:, 1] = math.sin(math.radians(10))
    assert torch.allclose(back, expected, atol=1e-5)
    s = project(v, cams.for_frames(len(v)), cams, 64, 64)
    assert float(s[..., :2].min()) >= 0 and float(s[..., :2].max()) <= 64
    with pytest.raises(InputError):
        preset_angles("top", 4)
