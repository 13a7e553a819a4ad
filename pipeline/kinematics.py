"""Forward kinematics and linear blend skinning as pure tensor functions (the paper's eqs. for
L_{t,j}, G_{t,j} and v_{t,i}).

    L_{t,j} = [M(R_{t,j}) | o_j + δ_{t,j}],   G_root = T(t_root)·L_root,   G_j = G_p(j)·L_j
    v_{t,i} = Σ_j w_ij · G_{t,j} · B_j · v_i,  B_j = (G_j^rest)^-1

Every function is differentiable with respect to rotations, root translation and offsets, and
safe at zero rotation (no NaN gradients). Shapes: T frames, J joints, V vertices.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import torch

from pipeline.errors import ShapeError, check_shape
from pipeline.types import Rig

# Below this squared angle the Rodrigues coefficients switch to their Taylor series, so that
# neither sin(θ)/θ nor its gradient is ever evaluated at θ = 0.
_SMALL_ANGLE_SQ = 1e-6


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) vectors → (..., 3, 3) cross-product matrices [v]ₓ."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape, 3)


def axis_angle_to_matrix(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle θn̂ → (..., 3, 3) rotation matrices, R = I + a[r]ₓ + b[r]ₓ².

    a = sin θ / θ and b = (1 − cos θ) / θ², with Taylor series near θ = 0.
    """
    if rot.shape[-1] != 3:
        raise ShapeError(f"rot: expected (..., 3), got {tuple(rot.shape)}")
    theta_sq = (rot * rot).sum(-1)
    small = theta_sq < _SMALL_ANGLE_SQ
    safe_sq = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    theta = safe_sq.sqrt()
    a = torch.where(small, 1 - theta_sq / 6 + theta_sq**2 / 120, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta_sq / 24 + theta_sq**2 / 720, (1 - torch.cos(theta)) / safe_sq)
    K = skew(rot)
    eye = torch.eye(3, dtype=rot.dtype, device=rot.device).expand(K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices → (..., 3) axis-angle with θ ∈ [0, π] (via quaternions)."""
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def axis_angle_to_quaternion(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle → (..., 4) unit quaternions (x, y, z, w), glTF's order."""
    theta_sq = (rot * rot).sum(-1, keepdim=True)
    small = theta_sq < _SMALL_ANGLE_SQ
    theta = torch.where(small, torch.ones_like(theta_sq), theta_sq).sqrt()
    s = torch.where(small, 0.5 - theta_sq / 48, torch.sin(theta / 2) / theta)  # sin(θ/2)/θ
    w = torch.where(small, 1 - theta_sq / 8, torch.cos(theta / 2))
    return torch.cat([rot * s, w], dim=-1)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (x, y, z, w) → (..., 3) axis-angle with θ ∈ [0, π]."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    q = torch.where(q[..., 3:4] < 0, -q, q)  # the short way round
    xyz, w = q[..., :3], q[..., 3:4]
    s = xyz.norm(dim=-1, keepdim=True)
    theta = 2 * torch.atan2(s, w)
    factor = torch.where(s < 1e-8, 2.0 / w.clamp_min(1e-12), theta / s.clamp_min(1e-12))
    return xyz * factor


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices → (..., 4) unit quaternions (x, y, z, w)."""
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = torch.stack([  # 4·q² along each of w, x, y, z; pick the largest for stability
        1 + tr, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
        1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
    ], -1)
    best = cands.argmax(-1)
    r = cands.gather(-1, best[..., None]).clamp_min(1e-12).sqrt()[..., 0]  # 2|q_best|
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s01, s02, s12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    options = torch.stack([
        torch.stack([d21, d02, d10, r * r], -1),
        torch.stack([r * r, s01, s02, d21], -1),
        torch.stack([s01, r * r, s12, d02], -1),
        torch.stack([s02, s12, r * r, d10], -1),
    ], -2) / (2 * r[..., None, None])
    q = options.gather(-2, best[..., None, None].expand(*best.shape, 1, 4))[..., 0, :]
    return q / q.norm(dim=-1, keepdim=True)


@lru_cache(maxsize=64)
def _levels(parents: tuple[int, ...]) -> tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]:
    """Joints grouped by depth: ((joints, their parents' positions in the previous level), ...)
    for depth 1, 2, ... (the root alone is level 0)."""
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    out = []
    previous: tuple[int, ...] = (0,)
    for d in range(1, max(depth, default=0) + 1):
        js = tuple(j for j in range(len(parents)) if depth[j] == d)
        out.append((js, tuple(previous.index(parents[j]) for j in js)))
        previous = js
    return tuple(out)


@lru_cache(maxsize=64)
def _level_order(parents: tuple[int, ...]) -> tuple[int, ...]:
    """Position of every joint in the depth-by-depth order `forward_kinematics` computes them in."""
    order = [0] + [j for joints, _ in _levels(parents) for j in joints]
    return tuple(order.index(j) for j in range(len(parents)))


def _check_parents(parents: tuple[int, ...]) -> None:
    if not parents or parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(parents) if j):
        raise ShapeError("parents must be topological: parents[0] == -1 and 0 <= parents[j] < j")


def forward_kinematics(rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor,
                       rest_offsets: torch.Tensor, parents) -> torch.Tensor:
    """Global joint transforms G.

    rot: (T, J, 3) axis-angle; root: (T, 3); offsets: (T, J, 3) δ; rest_offsets: (J, 3) o;
    parents: J ints, topological. Returns (T, J, 4, 4).
    Joints of one depth are composed in one batched matmul, so the Python loop runs over tree
    depth, not over joints.
    """
    parents = tuple(int(p) for p in parents)
    _check_parents(parents)
    T, J = rot.shape[:2]
    check_shape("rot", rot.shape, (T, J, 3))
    check_shape("root", root.shape, (T, 3))
    check_shape("offsets", offsets.shape, (T, J, 3))
    check_shape("rest_offsets", rest_offsets.shape, (J, 3))
    if len(parents) != J:
        raise ShapeError(f"{len(parents)} parents for {J} joints")
    R_local = axis_angle_to_matrix(rot)                        # (T, J, 3, 3)
    t_local = rest_offsets[None] + offsets                     # (T, J, 3)
    # Level by level: every parent is in the level before, so one gather per level finds them.
    R_prev, t_prev = R_local[:, :1], t_local[:, :1] + root[:, None]
    Rs, ts = [R_prev], [t_prev]
    for joints, parent_pos in _levels(parents):
        index = torch.tensor(joints, device=rot.device)
        pos = torch.tensor(parent_pos, device=rot.device)
        Rp, tp = R_prev.index_select(1, pos), t_prev.index_select(1, pos)   # (T, n, 3, 3), (T, n, 3)
        R_prev = Rp @ R_local.index_select(1, index)
        t_prev = (Rp @ t_local.index_select(1, index)[..., None])[..., 0] + tp
        Rs.append(R_prev); ts.append(t_prev)
    order = torch.tensor(_level_order(parents), device=rot.device)
    R = torch.cat(Rs, 1).index_select(1, order)                # (T, J, 3, 3) in joint order
    t = torch.cat(ts, 1).index_select(1, order)                # (T, J, 3)
    bottom = torch.tensor([0, 0, 0, 1], dtype=rot.dtype, device=rot.device).expand(T, J, 1, 4)
    return torch.cat([torch.cat([R, t[..., None]], -1), bottom], -2)


def skinning_transforms(G: torch.Tensor, inverse_bind: torch.Tensor) -> torch.Tensor:
    """(T, J, 4, 4) global transforms · (J, 4, 4) inverse bind → (T, J, 4, 4) G_j·B_j."""
    check_shape("inverse_bind", inverse_bind.shape, (G.shape[1], 4, 4))
    return G @ inverse_bind[None]


def dense_skin_weights(indices: torch.Tensor, weights: torch.Tensor, num_joints: int) -> torch.Tensor:
    """Sparse top-4 skin (V, 4) int64 + (V, 4) float → dense (V, J) weight matrix."""
    V = indices.shape[0]
    W = torch.zeros(V, num_joints, dtype=weights.dtype, device=weights.device)
    return W.scatter_add_(1, indices, weights)


# Above this many joints the skinning matrix is stored sparse (CSR): each row has only 16 of its
# 4J entries set (top-4 weights); below ~64 joints the dense GEMM is still the faster one.
SPARSE_SKINNING_JOINTS = 64


def skinning_matrix(rest_vertices: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """X (V, 4J) with X[i, 4j + c] = w_ij · (v_i, 1)_c, so that skinned vertices are one product
    X · A (see `blend_vertices`). rest_vertices: (V, 3); weights: (V, J) dense, top-4 per row.

    Sparse CSR when J > `SPARSE_SKINNING_JOINTS` (a row has ≤ 16 nonzeros), dense otherwise."""
    V, J = weights.shape
    check_shape("rest_vertices", rest_vertices.shape, (V, 3))
    ones = torch.ones(V, 1, dtype=rest_vertices.dtype, device=rest_vertices.device)
    vh = torch.cat([rest_vertices, ones], 1)                   # (V, 4)
    X = (weights[:, :, None] * vh[:, None, :]).reshape(V, J * 4)
    if J <= SPARSE_SKINNING_JOINTS:
        return X
    with warnings.catch_warnings():          # torch calls its CSR support "beta" on every use
        warnings.simplefilter("ignore", UserWarning)
        return X.to_sparse_csr()


def blend_vertices(X: torch.Tensor, transforms: torch.Tensor) -> torch.Tensor:
    """Skinned vertices from a `skinning_matrix` X (V, 4J) and transforms (T, J, 4, 4), A = G·B.

    v_{t,i} = Σ_j Σ_c X[i, 4j + c] · A_{t,j}[:3, c]: a single (V, 4J) × (4J, 3T) product for every
    frame at once, whose backward is one more product (no (V, T, 3, 4) intermediate).
    Returns (T, V, 3)."""
    T, J = transforms.shape[:2]
    if X.shape[1] != 4 * J:
        raise ShapeError(f"skinning matrix for {X.shape[1] // 4} joints, transforms for {J}")
    A = transforms[:, :, :3, :].permute(1, 3, 0, 2).reshape(J * 4, T * 3)     # [(j, c), (t, r)]
    return (X @ A).view(-1, T, 3).transpose(0, 1)


def linear_blend_skinning(rest_vertices: torch.Tensor, weights: torch.Tensor,
                          transforms: torch.Tensor) -> torch.Tensor:
    """Skinned vertices v_{t,i} = Σ_j w_ij (A_{t,j} v_i).

    rest_vertices: (V, 3); weights: (V, J) dense, rows sum to 1; transforms: (T, J, 4, 4), A = G·B.
    Returns (T, V, 3). `RigTensors.pose` keeps the skinning matrix instead of rebuilding it.
    """
    check_shape("weights", weights.shape, (rest_vertices.shape[0], transforms.shape[1]))
    return blend_vertices(skinning_matrix(rest_vertices, weights), transforms)


@dataclass
class RigTensors:
    """A rig as tensors on one device, ready for FK/LBS.

    vertices: (V, 3); faces: (F, 3) int64; weights: (V, J) dense; rest_offsets: (J, 3);
    inverse_bind: (J, 4, 4); parents: J ints.
    """

    vertices: torch.Tensor
    faces: torch.Tensor
    weights: torch.Tensor
    rest_offsets: torch.Tensor
    inverse_bind: torch.Tensor
    parents: tuple[int, ...]
    _skin: torch.Tensor | None = field(default=None, repr=False, compare=False)

    @property
    def skin(self) -> torch.Tensor:
        """The `skinning_matrix` of the rest vertices and weights (built on first use)."""
        if self._skin is None:
            self._skin = skinning_matrix(self.vertices, self.weights)
        return self._skin

    @classmethod
    def from_rig(cls, rig: Rig, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32) -> "RigTensors":
        J = rig.skeleton.num_joints
        idx = torch.from_numpy(rig.skin_indices).to(device)
        w = torch.from_numpy(rig.skin_weights).to(device, dtype)
        return cls(
            vertices=torch.from_numpy(rig.mesh.vertices).to(device, dtype),
            faces=torch.from_numpy(rig.mesh.faces).to(device),
            weights=dense_skin_weights(idx, w, J),
            rest_offsets=torch.from_numpy(rig.skeleton.rest_offsets).to(device, dtype),
            inverse_bind=torch.from_numpy(rig.inverse_bind).to(device, dtype),
            parents=tuple(int(p) for p in rig.skeleton.parents),
        )

    def pose(self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor]:
        """Motion → (skinned vertices (T, V, 3), global joint transforms (T, J, 4, 4))."""
        G = forward_kinematics(rot, root, offsets, self.rest_offsets, self.parents)
        verts = blend_vertices(self.skin, skinning_transforms(G, self.inverse_bind))
        return verts, G


def pose_numpy(rig: Rig, rot: np.ndarray, root: np.ndarray, offsets: np.ndarray,
               dtype: torch.dtype = torch.float32) -> tuple[np.ndarray, np.ndarray]:
    """Convenience for non-differentiable callers: numpy motion → (verts (T,V,3), G (T,J,4,4))."""
    rt = RigTensors.from_rig(rig, dtype=dtype)
    with torch.no_grad():
        v, G = rt.pose(torch.as_tensor(rot, dtype=dtype), torch.as_tensor(root, dtype=dtype),
                       torch.as_tensor(offsets, dtype=dtype))
    return v.numpy(), G.numpy()
