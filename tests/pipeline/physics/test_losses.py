"""Physics losses: hand-computed values, and gradients that point the right way."""

import math

import pytest
import torch

from pipeline.errors import ShapeError
from pipeline.physics import losses as L


def grad_of(fn, x):
    x = x.clone().requires_grad_(True)
    fn(x).backward()
    return x.grad


def test_smooth_loss_hand_computed():
    # Φ over 4 frames, 1 dim: 0, 1, 3, 6 → velocities 1, 2, 3 (mean sq 14/3), accelerations 1, 1 (mean 1)
    phi = torch.tensor([[0.0], [1.0], [3.0], [6.0]])
    assert float(L.smooth_loss(phi, 1.0, 0.0)) == pytest.approx(14 / 3)
    assert float(L.smooth_loss(phi, 0.0, 1.0)) == pytest.approx(1.0)
    assert float(L.smooth_loss(phi, 2.0, 3.0)) == pytest.approx(2 * 14 / 3 + 3)
    # a constant and a linear motion have no acceleration
    lin = torch.arange(5.0)[:, None] * torch.tensor([[1.0, -2.0]])
    assert float(L.smooth_loss(lin, 0.0, 1.0)) == 0.0
    with pytest.raises(ShapeError):
        L.smooth_loss(torch.zeros(2, 3))


def test_smooth_loss_gradient_flattens_a_spike():
    phi = torch.zeros(5, 1)
    phi[2] = 1.0
    g = grad_of(lambda p: L.smooth_loss(p), phi)
    assert g[2, 0] > 0          # descending lowers the spike
    assert g[1, 0] < 0 and g[3, 0] < 0   # and raises its neighbours


def test_motion_features_layout():
    rot = torch.arange(12.0).reshape(2, 2, 3)
    root = torch.tensor([[10.0, 11, 12], [13, 14, 15]])
    phi = L.motion_features(rot, root)
    assert phi.shape == (2, 9)
    assert phi[1].tolist() == [6, 7, 8, 9, 10, 11, 13, 14, 15]


def test_rom_loss_hand_computed():
    # joint 0 limit 0.4, angle 0.5 → excess 0.1; joint 1 limit 1.5, angle 1.0 → 0. Mean over T·J = 2·2.
    rot = torch.tensor([[[0.5, 0.0, 0.0], [0.0, 1.0, 0.0]],
                        [[0.0, 0.3, 0.4], [0.0, 0.0, 0.0]]])   # frame 1: |r0| = 0.5 again, r1 at zero
    limits = torch.tensor([0.4, 1.5])
    assert float(L.rom_loss(rot, limits)) == pytest.approx(2 * 0.01 / 4)
    g = grad_of(lambda r: L.rom_loss(r, limits), rot)
    assert torch.isfinite(g).all()                              # finite at the zero rotation
    assert g[0, 0, 0] > 0 and g[1, 0, 1] > 0 and g[1, 0, 2] > 0  # shrinks the over-rotation
    assert float(g[:, 1].abs().max()) == 0.0                    # inside the limit: free


def test_sym_loss_hand_computed():
    rot = torch.zeros(2, 3, 3)
    rot[0, 1, 0] = 0.6      # left
    rot[0, 2, 2] = -0.2     # right (sign does not matter, magnitude does)
    rot[1, 1, 1] = 0.3
    rot[1, 2, 0] = 0.3
    assert float(L.sym_loss(rot, [(1, 2)])) == pytest.approx((0.4 ** 2 + 0.0) / 2, rel=1e-5)
    assert float(L.sym_loss(rot, [])) == 0.0
    g = grad_of(lambda r: L.sym_loss(r, [(1, 2)]), rot)
    # descent shrinks the larger magnitude and grows the smaller one (−0.2 moves towards −0.4)
    assert g[0, 1, 0] > 0 and g[0, 2, 2] > 0


def test_cyclic_loss_hand_computed():
    phi = torch.tensor([[0.0], [1.0], [1.5], [0.5]])
    # pose: (0 − 0.5)² = 0.25; velocities: first 1, last −1 → (1 − (−1))² = 4
    assert float(L.cyclic_loss(phi)) == pytest.approx(4.25)
    loop = torch.sin(torch.linspace(0, 2 * math.pi, 25))[:, None]
    assert float(L.cyclic_loss(loop)) == pytest.approx(0.0, abs=1e-10)
    g = grad_of(L.cyclic_loss, phi)
    assert g[-1, 0] > 0 or g[0, 0] < 0                         # pulls the ends together


def test_ground_loss_hand_computed():
    verts = torch.tensor([[[0.0, -0.1, 0.0], [0.0, 0.5, 0.0]],
                          [[0.0, -0.2, 0.0], [0.0, 0.0, 0.0]]])
    assert float(L.ground_loss(verts)) == pytest.approx((0.01 + 0.04) / 4)
    g = grad_of(L.ground_loss, verts)
    assert g[0, 0, 1] < 0 and g[1, 0, 1] < 0                   # descending lifts them
    assert float(g[0, 1].abs().sum()) == 0.0


def test_contact_loss_hand_computed():
    # one foot, 4 frames; planted at frames 1..3 (0-based 1, 2, 3); moves 0.1 in x then 0.2 in z
    pos = torch.tensor([[[0.0, 0, 0]], [[0.1, 0, 0]], [[0.1, 5.0, 0.2]], [[0.1, 0, 0.2]]])
    h = torch.tensor([[0.0], [1.0], [1.0], [1.0]])
    # velocities (xz): 0.01, 0.04, 0 at frames 1, 2, 3 (vertical motion ignored) → 0.05 / 3
    assert float(L.contact_loss(pos, h, eps=0.0)) == pytest.approx(0.05 / 3)
    assert float(L.contact_loss(pos, torch.zeros(4, 1))) == 0.0
    g = grad_of(lambda p: L.contact_loss(p, h), pos)
    assert g[2, 0, 2] > 0 and g[1, 0, 2] < 0                   # the z step shrinks
    assert float(g[..., 1].abs().max()) == 0.0


def test_contact_indicator():
    pos = torch.tensor([[[0.0, 0.01, 0.0], [0.0, 0.2, 0.0]]])
    assert L.contact_indicator(pos, 0.03).tolist() == [[1.0, 0.0]]


def test_offset_loss_hand_computed():
    d = torch.zeros(3, 2, 3)
    d[1, 0, 0] = 0.3
    d[2, 1, 2] = 0.4
    # magnitudes: (0 + 0.09 + 0.16)/3; differences: ‖δ1−δ0‖² = 0.09, ‖δ2−δ1‖² = 0.09 + 0.16
    assert float(L.offset_loss(d, 2.0)) == pytest.approx(0.25 / 3 + 2.0 * (0.09 + 0.25) / 2)
    g = grad_of(lambda x: L.offset_loss(x, 1.0), d)
    assert g[1, 0, 0] > 0 and g[2, 1, 2] > 0


def test_prior_and_floor_loss():
    phi0 = torch.zeros(2, 3)
    phi = torch.tensor([[1.0, 0, 0], [0, 2.0, 0]])
    assert float(L.prior_loss(phi, phi0)) == pytest.approx((1 + 4) / 2)
    verts = torch.tensor([[[0.0, 0.1, 0], [0, 0.3, 0]], [[0, -0.2, 0], [0, 0.4, 0]], [[0, 0.5, 0], [0, 0.9, 0]]])
    grounded = torch.tensor([True, True, False])
    assert float(L.floor_loss(verts, grounded)) == pytest.approx((0.01 + 0.04) / 2)
    g = grad_of(lambda v: L.floor_loss(v, grounded), verts)
    assert g[0, 0, 1] > 0 and g[1, 0, 1] < 0                   # float down, sunk up
    assert float(g[2].abs().sum()) == 0.0                      # airborne frame is free
    assert float(L.floor_loss(verts, torch.zeros(3, dtype=torch.bool))) == 0.0


def test_gradcheck_float64():
    torch.manual_seed(0)
    rot = torch.randn(5, 3, 3, dtype=torch.float64, requires_grad=True)
    limits = torch.tensor([0.2, 0.5, 0.8], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda r: L.rom_loss(r, limits) + L.sym_loss(r, [(1, 2)])
                                    + L.smooth_loss(r.reshape(5, -1)) + L.cyclic_loss(r.reshape(5, -1)),
                                    (rot,))
