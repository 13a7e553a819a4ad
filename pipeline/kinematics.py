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


# Taylor coefficients of a = sin θ/θ and b = (1 − cos θ)/θ² in powers of θ²: (2, 3) rows a, b.
_SERIES = ((1.0, -1 / 6, 1 / 120), (0.5, -1 / 24, 1 / 720))


def _rodrigues_features(rot: torch.Tensor) -> torch.Tensor:
    """(3, ...) axis-angle r, component first → (12, ...) u = [a·r, b·r rᵀ] (r rᵀ row-major), whose
    fixed linear map `_local_map` plus the identity gives R = I + a[r]ₓ + b[r]ₓ², because
    [r]ₓ² = r rᵀ − (r·r) I is itself linear in r rᵀ.

    a = sin θ / θ and b = (1 − cos θ) / θ², with Taylor series near θ = 0 so that neither they nor
    their gradients are ever evaluated at θ = 0."""
    theta_sq = (rot * rot).sum(0)
    small = theta_sq < _SMALL_ANGLE_SQ
    safe_sq = torch.where(small, 1.0, theta_sq)
    theta = safe_sq.sqrt()
    coef = torch.stack([torch.sin(theta) / theta, (1 - torch.cos(theta)) / safe_sq])    # (2, ...) a, b
    if bool(small.any()):          # (all false: where would pick the closed forms, gradients too)
        c = torch.tensor(_SERIES, dtype=rot.dtype, device=rot.device).reshape(2, 3, *([1] * theta_sq.ndim))
        series = c[:, 0] + theta_sq * (c[:, 1] + theta_sq * c[:, 2])
        coef = torch.where(small, series, coef)
    scaled = coef[:, None] * rot                                            # (2, 3, ...) a·r, b·r
    outer = (rot[:, None] * scaled[1][None]).reshape(9, *rot.shape[1:])     # b r_i r_k
    return torch.cat([scaled[0], outer])


@lru_cache(maxsize=16)
def _local_map(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(16, 15) constant: [u (12) | t (3)] of one joint → its local transform less the identity,
    [R − I | t] flattened row-major as a 4 × 4 with a zero bottom row (u from `_rodrigues_features`)."""
    M = torch.zeros(16, 15, dtype=dtype, device=device)
    cross = {(0, 1): (2, -1.0), (0, 2): (1, 1.0), (1, 0): (2, 1.0), (1, 2): (0, -1.0), (2, 0): (1, -1.0),
             (2, 1): (0, 1.0)}                                              # [r]ₓ[i, j] = sign · r_k
    for i in range(3):
        for j in range(3):
            if (i, j) in cross:
                k, sign = cross[(i, j)]
                M[4 * i + j, k] = sign                                      # a [r]ₓ
            M[4 * i + j, 3 + 3 * i + j] += 1.0                              # b r rᵀ
            if i == j:
                M[4 * i + j, [3, 7, 11]] -= 1.0                             # − b (r·r) I
        M[4 * i + 3, 12 + i] = 1.0
    return M


def axis_angle_to_matrix(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle θn̂ → (..., 3, 3) rotation matrices, R = I + a[r]ₓ + b[r]ₓ².

    a = sin θ / θ and b = (1 − cos θ) / θ², with Taylor series near θ = 0.
    """
    if rot.shape[-1] != 3:
        raise ShapeError(f"rot: expected (..., 3), got {tuple(rot.shape)}")
    batch = rot.shape[:-1]
    u = _rodrigues_features(rot.movedim(-1, 0)).reshape(12, -1)
    rows = _local_map(rot.dtype, rot.device)[[0, 1, 2, 4, 5, 6, 8, 9, 10], :12]     # the R − I entries
    eye = torch.eye(3, dtype=rot.dtype, device=rot.device).reshape(9, 1)
    return (rows @ u + eye).movedim(0, -1).reshape(*batch, 3, 3)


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


@dataclass(frozen=True)
class _FKPlan:
    """Pointer-jumping schedule of one kinematic tree (built once per tree, device and dtype).

    Transforms are kept in "positions": 0 is an identity that stands for "above the root", then
    the joints sorted by depth. Step k composes every node with its ancestor 2^k levels up, so after
    ⌊log₂ depth⌋ + 1 steps every node holds its global transform: a handful of batched products
    for the whole tree instead of one pair per tree level. A node shallower than 2^k has the
    identity there and keeps its transform, so step k only touches the suffix of positions from
    the first node of depth ≥ 2^k on.

    order: (J,) the joints in position order (positions 1..J); steps: per step, the suffix's first
    position and (n,) the positions of its nodes' ancestors; joint_positions: (J,) position of every
    joint; identity: (3, 4, J + 1, 1) the top rows of identities, added to [R − I | t] of the joints
    and to the zero position 0.
    """

    order: torch.Tensor
    steps: tuple[tuple[int, torch.Tensor], ...]
    joint_positions: torch.Tensor
    identity: torch.Tensor
    root: torch.Tensor             # (1,) index of the root joint, where the root translation goes


@lru_cache(maxsize=64)
def _fk_plan(parents: tuple[int, ...], device: torch.device, dtype: torch.dtype) -> _FKPlan:
    J = len(parents)
    depth = [0] * J
    for j in range(1, J):
        depth[j] = depth[parents[j]] + 1
    order = sorted(range(J), key=lambda j: depth[j])
    position = {j: 1 + i for i, j in enumerate(order)}
    up = [0] + [0 if parents[j] < 0 else position[parents[j]] for j in order]   # parent's position
    depths = [-1] + [depth[j] for j in order]
    def index(values: list[int]) -> torch.Tensor:
        return torch.tensor(values, dtype=torch.int64, device=device)

    steps = []
    reach = 1                                          # ancestors in `up` are `reach` levels up
    while reach <= max(depths):
        start = next(i for i, d in enumerate(depths) if d >= reach)
        steps.append((start, index(up[start:])))
        up = [up[a] for a in up]
        reach *= 2
    identity = torch.eye(4, dtype=dtype, device=device)[:3, :, None, None].expand(3, 4, J + 1, 1).contiguous()
    return _FKPlan(index(order), tuple(steps), index([position[j] for j in range(J)]), identity, index([0]))


def _check_parents(parents: tuple[int, ...]) -> None:
    if not parents or parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(parents) if j):
        raise ShapeError("parents must be topological: parents[0] == -1 and 0 <= parents[j] < j")


def _compose(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Products of rigid transforms given by their top rows, batch last: (3, 4, ...) · (3, 4, ...)
    → (3, 4, ...). On a CPU a broadcast multiply and sum over thousands of small products is
    several times faster than `bmm`."""
    bottom = torch.zeros_like(B[:1])
    bottom[:, 3] = 1
    return (A[:, :, None] * torch.cat([B, bottom])[None]).sum(1)


def forward_kinematics(rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor,
                       rest_offsets: torch.Tensor, parents) -> torch.Tensor:
    """Global joint transforms G.

    rot: (T, J, 3) axis-angle; root: (T, 3); offsets: (T, J, 3) δ; rest_offsets: (J, 3) o;
    parents: J ints, topological. Returns (T, J, 4, 4) (a view of a batch-last (4, 4, J, T) tensor).
    The chains are composed by pointer jumping (`_FKPlan`): the Python loop runs ⌊log₂ depth⌋ + 1
    times, one gather and one batched product each, whatever the number of joints.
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
    plan = _fk_plan(parents, rot.device, rot.dtype)
    # batch last: (3, J, T) components first, frames innermost
    t_local = (rest_offsets.T[:, :, None] + offsets.permute(2, 1, 0)).index_add(1, plan.root, root.T[:, None])
    u = torch.cat([_rodrigues_features(rot.permute(2, 1, 0)), t_local])                   # (15, J, T)
    local = (_local_map(rot.dtype, rot.device)[:12] @ u.reshape(15, J * T)).reshape(3, 4, J, T)
    # [R − I | t] in position order after a zero position 0: the identities complete both
    G = torch.nn.functional.pad(local.index_select(2, plan.order), (0, 0, 1, 0)) + plan.identity
    for start, ancestors in plan.steps:                                                   # (3, 4, J + 1, T)
        G = torch.cat([G[:, :, :start], _compose(G.index_select(2, ancestors), G[:, :, start:])], 2)
    G = G.index_select(2, plan.joint_positions)
    bottom = torch.zeros_like(G[:1])
    bottom[:, 3] = 1
    return torch.cat([G, bottom]).permute(3, 2, 0, 1)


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


def skinning_matrix(rest_vertices: torch.Tensor, weights: torch.Tensor,
                    inverse_bind: torch.Tensor | None = None) -> torch.Tensor:
    """X (V, 4J) with X[i, 4j + c] = w_ij · (v_i, 1)_c, so that skinned vertices are one product
    X · A with A = G·B (see `blend_vertices`). rest_vertices: (V, 3); weights: (V, J) dense, top-4
    per row. With ``inverse_bind`` (J, 4, 4) the bind is folded in, X[i, 4j + c] = w_ij · (B_j (v_i, 1))_c,
    so that X · G skins with the global transforms themselves (no G·B product per frame).

    Sparse CSR when J > `SPARSE_SKINNING_JOINTS` (a row has ≤ 16 nonzeros), dense otherwise."""
    V, J = weights.shape
    check_shape("rest_vertices", rest_vertices.shape, (V, 3))
    ones = torch.ones(V, 1, dtype=rest_vertices.dtype, device=rest_vertices.device)
    vh = torch.cat([rest_vertices, ones], 1)                   # (V, 4)
    if inverse_bind is None:
        bound = vh[:, None, :]                                 # (V, 1, 4)
    else:
        check_shape("inverse_bind", inverse_bind.shape, (J, 4, 4))
        bound = torch.einsum("jcd,vd->vjc", inverse_bind, vh)  # (V, J, 4) B_j (v_i, 1)
    X = (weights[:, :, None] * bound).reshape(V, J * 4)
    if J <= SPARSE_SKINNING_JOINTS:
        return X
    with warnings.catch_warnings():          # torch calls its CSR support "beta" on every use
        warnings.simplefilter("ignore", UserWarning)
        return X.to_sparse_csr()


def blend_vertices(X: torch.Tensor, transforms: torch.Tensor) -> torch.Tensor:
    """Skinned vertices from a `skinning_matrix` X (V, 4J) and transforms (T, J, 4, 4): A = G·B,
    or G itself when X has the inverse bind folded in.

    v_{t,i} = Σ_j Σ_c X[i, 4j + c] · A_{t,j}[:3, c]: a single (V, 4J) × (4J, 3T) product for every
    frame at once, whose backward is one more product (no (V, T, 3, 4) intermediate).
    Returns (T, V, 3)."""
    T, J = transforms.shape[:2]
    if X.shape[1] != 4 * J:
        raise ShapeError(f"skinning matrix for {X.shape[1] // 4} joints, transforms for {J}")
    A = transforms[:, :, :3, :].permute(1, 3, 0, 2).reshape(J * 4, T * 3)     # [(j, c), (t, r)]
    return (X @ A).view(-1, T, 3).transpose(0, 1)


def blend_heights(X: torch.Tensor, transforms: torch.Tensor) -> torch.Tensor:
    """Only the heights y of `blend_vertices`: (T, V), a (V, 4J) × (4J, T) product (a third of
    the full one) for callers that read nothing else, such as the ground terms."""
    T, J = transforms.shape[:2]
    if X.shape[1] != 4 * J:
        raise ShapeError(f"skinning matrix for {X.shape[1] // 4} joints, transforms for {J}")
    A_y = transforms[:, :, 1, :].reshape(T, J * 4)                              # [t, (j, c)]
    return (X @ A_y.T).T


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
        """The `skinning_matrix` of the rest vertices and weights with the inverse bind folded
        in (built on first use): ``blend_vertices(skin, G)`` skins with global transforms G."""
        if self._skin is None:
            self._skin = skinning_matrix(self.vertices, self.weights, self.inverse_bind)
        return self._skin

    @classmethod
    def from_rig(cls, rig: Rig, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32) -> "RigTensors":
        J = rig.skeleton.num_joints
        # copies (torch.tensor): a kept rig's arrays are read-only (`pipeline.io.rig_memo`)
        idx = torch.tensor(rig.skin_indices, device=device)
        w = torch.tensor(rig.skin_weights, device=device, dtype=dtype)
        return cls(
            vertices=torch.tensor(rig.mesh.vertices, device=device, dtype=dtype),
            faces=torch.tensor(rig.mesh.faces, device=device),
            weights=dense_skin_weights(idx, w, J),
            rest_offsets=torch.from_numpy(rig.skeleton.rest_offsets).to(device, dtype),
            inverse_bind=torch.tensor(rig.inverse_bind, device=device, dtype=dtype),
            parents=tuple(int(p) for p in rig.skeleton.parents),
        )

    def pose(self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor]:
        """Motion → (skinned vertices (T, V, 3), global joint transforms (T, J, 4, 4))."""
        G = forward_kinematics(rot, root, offsets, self.rest_offsets, self.parents)
        return blend_vertices(self.skin, G), G


def pose_numpy(rig: Rig, rot: np.ndarray, root: np.ndarray, offsets: np.ndarray,
               dtype: torch.dtype = torch.float32) -> tuple[np.ndarray, np.ndarray]:
    """Convenience for non-differentiable callers: numpy motion → (verts (T,V,3), G (T,J,4,4))."""
    rt = RigTensors.from_rig(rig, dtype=dtype)
    with torch.no_grad():
        v, G = rt.pose(torch.as_tensor(rot, dtype=dtype), torch.as_tensor(root, dtype=dtype),
                       torch.as_tensor(offsets, dtype=dtype))
    return v.numpy(), G.numpy()
