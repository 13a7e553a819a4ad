"""FK and LBS against an independent slow reference, gradient checks, numerical safety."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pipeline.errors import ShapeError
from pipeline.kinematics import (
    RigTensors, axis_angle_to_matrix, axis_angle_to_quaternion, blend_heights, blend_vertices,
    dense_skin_weights, forward_kinematics, linear_blend_skinning, matrix_to_axis_angle,
    quaternion_to_axis_angle, skinning_matrix, skinning_transforms,
)
from tools.synthetic import random_rig


def reference_fk(rot, root, offsets, rest_offsets, parents):
    """Loops over frames and joints in float64 with SciPy's rotations: G_j = G_p · [R | o + δ]."""
    T, J = rot.shape[:2]
    G = np.zeros((T, J, 4, 4))
    for t in range(T):
        for j in range(J):
            L = np.eye(4)
            L[:3, :3] = Rotation.from_rotvec(rot[t, j]).as_matrix()
            L[:3, 3] = rest_offsets[j] + offsets[t, j]
            if parents[j] == -1:
                Troot = np.eye(4)
                Troot[:3, 3] = root[t]
                G[t, j] = Troot @ L
            else:
                G[t, j] = G[t, parents[j]] @ L
    return G


def reference_lbs(verts, idx, w, G, inverse_bind):
    T, V = G.shape[0], len(verts)
    out = np.zeros((T, V, 3))
    vh = np.c_[verts, np.ones(V)]
    for t in range(T):
        for k in range(idx.shape[1]):
            A = G[t][idx[:, k]] @ inverse_bind[idx[:, k]]          # (V, 4, 4)
            out[t] += w[:, k:k + 1] * np.einsum("vij,vj->vi", A, vh)[:, :3]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fk_lbs_match_slow_reference(seed):
    rig = random_rig(num_joints=12, num_vertices=300, seed=seed)
    rng = np.random.default_rng(seed)
    T, J = 5, rig.skeleton.num_joints
    rot = rng.normal(0, 1.0, (T, J, 3))
    root = rng.normal(0, 0.5, (T, 3))
    offsets = rng.normal(0, 0.05, (T, J, 3))
    rt = RigTensors.from_rig(rig)
    verts, G = rt.pose(torch.tensor(rot, dtype=torch.float32), torch.tensor(root, dtype=torch.float32),
                       torch.tensor(offsets, dtype=torch.float32))
    G_ref = reference_fk(rot, root, offsets, rig.skeleton.rest_offsets.astype(np.float64), rig.skeleton.parents)
    V_ref = reference_lbs(rig.mesh.vertices.astype(np.float64), rig.skin_indices,
                          rig.skin_weights.astype(np.float64), G_ref, rig.inverse_bind.astype(np.float64))
    scale = np.abs(V_ref).max()
    assert np.abs(G.numpy() - G_ref).max() / np.abs(G_ref).max() <= 1e-5
    assert np.abs(verts.numpy() - V_ref).max() / scale <= 1e-5


def test_hand_computed_three_joint_chain():
    # root at (0,1,0); child 1 m up; grandchild 1 m further. Rotate the root 90° about +Z:
    # the chain then points along −X, and the root translation adds (2, 0, 0).
    rest_offsets = torch.tensor([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    rot = torch.zeros(1, 3, 3)
    rot[0, 0] = torch.tensor([0.0, 0.0, np.pi / 2])
    root = torch.tensor([[2.0, 0.0, 0.0]])
    G = forward_kinematics(rot, root, torch.zeros(1, 3, 3), rest_offsets, [-1, 0, 1])
    joints = G[0, :, :3, 3]
    expected = torch.tensor([[2.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    assert torch.allclose(joints, expected, atol=1e-6)
    # A vertex on the last bone, skinned to the middle joint, follows it rigidly.
    inv_bind = torch.linalg.inv(forward_kinematics(torch.zeros(1, 3, 3), torch.zeros(1, 3),
                                                   torch.zeros(1, 3, 3), rest_offsets, [-1, 0, 1])[0])
    W = torch.tensor([[0.0, 1.0, 0.0]])
    v = linear_blend_skinning(torch.tensor([[0.0, 2.5, 0.0]]), W, skinning_transforms(G, inv_bind))
    assert torch.allclose(v[0, 0], torch.tensor([0.5, 1.0, 0.0]), atol=1e-6)


def test_identity_pose_returns_rest_vertices():
    rig = random_rig(num_joints=20, num_vertices=500, seed=3)
    rt = RigTensors.from_rig(rig)
    v, _ = rt.pose(torch.zeros(2, 20, 3), torch.zeros(2, 3), torch.zeros(2, 20, 3))
    assert torch.allclose(v, rt.vertices.expand(2, -1, -1), atol=1e-5)


def test_gradcheck_float64():
    rig = random_rig(num_joints=5, num_vertices=12, seed=4)
    rt = RigTensors.from_rig(rig, dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    rot = torch.randn(2, 5, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    root = torch.randn(2, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    off = (0.1 * torch.randn(2, 5, 3, dtype=torch.float64, generator=gen)).requires_grad_()
    assert torch.autograd.gradcheck(lambda r, t, o: rt.pose(r, t, o)[0], (rot, root, off))


def test_zero_rotation_gradients_are_finite_and_correct():
    # d/dr of R(r)·x at r = 0 is −[x]ₓ: for x = e_y and a rotation about z, x moves along −x.
    r = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    x = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    (axis_angle_to_matrix(r) @ x)[0].backward()
    assert torch.allclose(r.grad, torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64))
    rig = random_rig(num_joints=6, num_vertices=30, seed=5)
    rt = RigTensors.from_rig(rig)
    rot = torch.zeros(3, 6, 3, requires_grad=True)
    v, _ = rt.pose(rot, torch.zeros(3, 3), torch.zeros(3, 6, 3))
    (v ** 2).sum().backward()
    assert torch.isfinite(rot.grad).all()


def test_rotation_conversions_round_trip():
    gen = torch.Generator().manual_seed(1)
    axis = torch.nn.functional.normalize(torch.randn(200, 3, dtype=torch.float64, generator=gen), dim=-1)
    angle = torch.rand(200, 1, dtype=torch.float64, generator=gen) * (np.pi - 1e-3)
    r = axis * angle
    R = axis_angle_to_matrix(r)
    ref = Rotation.from_rotvec(r.numpy()).as_matrix()
    assert np.abs(R.numpy() - ref).max() < 1e-12
    assert torch.allclose(matrix_to_axis_angle(R), r, atol=1e-9)
    q = axis_angle_to_quaternion(r)
    assert np.abs(q.numpy() - Rotation.from_rotvec(r.numpy()).as_quat()).max() < 1e-12
    assert torch.allclose(quaternion_to_axis_angle(q), r, atol=1e-9)


def test_float32_default_and_float64_on_request():
    rig = random_rig(num_joints=4, num_vertices=10, seed=6)
    assert RigTensors.from_rig(rig).vertices.dtype == torch.float32
    rt = RigTensors.from_rig(rig, dtype=torch.float64)
    v, G = rt.pose(torch.zeros(1, 4, 3, dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64),
                   torch.zeros(1, 4, 3, dtype=torch.float64))
    assert v.dtype == G.dtype == torch.float64


def test_shape_errors_and_parent_order():
    with pytest.raises(ShapeError):
        forward_kinematics(torch.zeros(2, 3, 3), torch.zeros(2, 3), torch.zeros(2, 3, 3),
                           torch.zeros(3, 3), [-1, 2, 0])
    with pytest.raises(ShapeError):
        forward_kinematics(torch.zeros(2, 3, 3), torch.zeros(3, 3), torch.zeros(2, 3, 3),
                           torch.zeros(3, 3), [-1, 0, 1])


def test_dense_weights_match_sparse():
    rig = random_rig(num_joints=9, num_vertices=40, seed=7)
    W = dense_skin_weights(torch.from_numpy(rig.skin_indices), torch.from_numpy(rig.skin_weights), 9)
    assert np.allclose(W.numpy(), rig.dense_weights())
    assert np.allclose(W.sum(1).numpy(), 1.0, atol=1e-6)


@pytest.mark.parametrize("J", [5, 70])
def test_skinning_matrix_product_matches_the_per_joint_sum_and_its_gradient(J):
    """Dense (few joints) and sparse CSR (many) skinning matrices against an explicit
    Σ_j w_ij A_j v_i, values and gradients w.r.t. the transforms."""
    from pipeline.kinematics import SPARSE_SKINNING_JOINTS

    g = torch.Generator().manual_seed(J)
    V, T = 50, 3
    idx = torch.stack([torch.randperm(J, generator=g)[:4] for _ in range(V)])
    w = torch.rand(V, 4, generator=g)
    W = dense_skin_weights(idx, w / w.sum(1, keepdim=True), J)
    rest = torch.randn(V, 3, generator=g, dtype=torch.float64).float()
    A = torch.randn(T, J, 4, 4, generator=g, requires_grad=True)
    X = skinning_matrix(rest, W)
    assert X.is_sparse_csr == (J > SPARSE_SKINNING_JOINTS)
    ours = blend_vertices(X, A)
    vh = torch.cat([rest, torch.ones(V, 1)], 1)
    ref = torch.einsum("vj,tjrc,vc->tvr", W, A[:, :, :3, :], vh)
    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=1e-5)
    seed = torch.randn(T, V, 3, generator=g)
    (ga,) = torch.autograd.grad((ours * seed).sum(), A)
    (gr,) = torch.autograd.grad((ref * seed).sum(), A)
    torch.testing.assert_close(ga, gr, atol=1e-4, rtol=1e-5)
    assert torch.all(ga[:, :, 3] == 0)                                 # the bottom row is never read



def matrix_product_rotation(rot):
    """R = I + a[r]ₓ + b[r]ₓ² with [r]ₓ² as an explicit matrix product (the textbook form)."""
    theta_sq = (rot * rot).sum(-1)
    small = theta_sq < 1e-6
    safe_sq = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    theta = safe_sq.sqrt()
    a = torch.where(small, 1 - theta_sq / 6 + theta_sq**2 / 120, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta_sq / 24 + theta_sq**2 / 720, (1 - torch.cos(theta)) / safe_sq)
    x, y, z = rot.unbind(-1)
    o = torch.zeros_like(x)
    K = torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*rot.shape, 3)
    return torch.eye(3, dtype=rot.dtype) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def level_by_level_fk(rot, root, offsets, rest_offsets, parents):
    """The straightforward FK: one tree depth after the other, G_j = G_p(j) · [R_j | o_j + δ_j].
    Returns (T, J, 4, 4)."""
    R = matrix_product_rotation(rot)
    t = rest_offsets[None] + offsets
    T, J = rot.shape[:2]
    depth = [0] * J
    for j in range(1, J):
        depth[j] = depth[parents[j]] + 1
    Rg: list = [None] * J
    tg: list = [None] * J
    for d in range(max(depth) + 1):
        for j in (j for j in range(J) if depth[j] == d):
            if d == 0:
                Rg[j], tg[j] = R[:, j], t[:, j] + root
            else:
                p = parents[j]
                Rg[j], tg[j] = Rg[p] @ R[:, j], (Rg[p] @ t[:, j, :, None])[..., 0] + tg[p]
    top = torch.cat([torch.stack(Rg, 1), torch.stack(tg, 1)[..., None]], -1)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=rot.dtype).expand(T, J, 1, 4)
    return torch.cat([top, bottom], -2)


@pytest.mark.parametrize("shape", ["random", "chain", "star", "single"])
def test_pointer_jumping_fk_matches_level_by_level_values_and_gradients(shape):
    """The pointer-jumping FK against the per-level reference on trees of every kind (a deep
    chain takes the most steps), float64: values and the gradients of a random read-out."""
    g = torch.Generator().manual_seed(11)
    J = {"random": 23, "chain": 13, "star": 9, "single": 1}[shape]
    if shape == "random":
        parents = [-1] + [int(torch.randint(0, j, (1,), generator=g)) for j in range(1, J)]
    else:
        parents = [-1] + [j - 1 if shape == "chain" else 0 for j in range(1, J)]
    T = 4
    rot = torch.randn(T, J, 3, dtype=torch.float64, generator=g)
    rot[0, : J // 2 + 1] = 0.0                                   # rest joints: the Taylor series
    rot[1, : J // 2 + 1] *= 1e-4
    rot.requires_grad_(True)
    root = torch.randn(T, 3, dtype=torch.float64, generator=g, requires_grad=True)
    off = (0.1 * torch.randn(T, J, 3, dtype=torch.float64, generator=g)).requires_grad_(True)
    rest = torch.randn(J, 3, dtype=torch.float64, generator=g, requires_grad=True)
    seed = torch.randn(T, J, 4, 4, dtype=torch.float64, generator=g)
    ours = forward_kinematics(rot, root, off, rest, parents)
    ref = level_by_level_fk(rot, root, off, rest, parents)
    torch.testing.assert_close(ours, ref, atol=1e-12, rtol=1e-12)
    grads = torch.autograd.grad((ours * seed).sum(), (rot, root, off, rest))
    ref_grads = torch.autograd.grad((ref * seed).sum(), (rot, root, off, rest))
    for ours_g, ref_g in zip(grads, ref_grads):
        torch.testing.assert_close(ours_g, ref_g, atol=1e-11, rtol=1e-11)


@pytest.mark.parametrize("dtype, tol", [(torch.float32, 1e-6), (torch.float64, 1e-14)])
def test_rotation_matrix_matches_the_matrix_product_form(dtype, tol):
    """R through r rᵀ against [r]ₓ @ [r]ₓ at zero, tiny and large angles, values and gradients."""
    g = torch.Generator().manual_seed(12)
    r = (torch.randn(64, 3, generator=g, dtype=torch.float64) * torch.logspace(-5, 0.5, 64)[:, None]).to(dtype)
    r[:4] = 0.0
    r.requires_grad_(True)
    seed = torch.randn(64, 3, 3, generator=g, dtype=torch.float64).to(dtype)
    ours, ref = axis_angle_to_matrix(r), matrix_product_rotation(r)
    torch.testing.assert_close(ours, ref, atol=tol, rtol=0)
    (ga,) = torch.autograd.grad((ours * seed).sum(), r)
    (gr,) = torch.autograd.grad((ref * seed).sum(), r)
    torch.testing.assert_close(ga, gr, atol=10 * tol, rtol=0)


@pytest.mark.parametrize("J", [9, 70])
def test_bound_skinning_matrix_and_heights_match_the_transform_product(J):
    """X with the inverse bind folded in (dense, or sparse for many joints), times G, equals X
    times G·B; heights are its y."""
    rig = random_rig(num_joints=J, num_vertices=60, seed=13)
    rt = RigTensors.from_rig(rig, dtype=torch.float64)
    g = torch.Generator().manual_seed(13)
    G = forward_kinematics(torch.randn(3, J, 3, dtype=torch.float64, generator=g),
                           torch.randn(3, 3, dtype=torch.float64, generator=g),
                           torch.zeros(3, J, 3, dtype=torch.float64), rt.rest_offsets, rt.parents)
    plain = blend_vertices(skinning_matrix(rt.vertices, rt.weights), skinning_transforms(G, rt.inverse_bind))
    bound = skinning_matrix(rt.vertices, rt.weights, rt.inverse_bind)
    torch.testing.assert_close(blend_vertices(bound, G), plain, atol=1e-12, rtol=0)
    torch.testing.assert_close(blend_heights(bound, G), plain[..., 1], atol=1e-12, rtol=0)
