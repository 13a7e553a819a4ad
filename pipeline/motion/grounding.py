"""Root translation derived from the motion itself: height from the lowest skinned vertex,
horizontal travel from the planted feet (so they do not skate), computed with the same FK/LBS
the rest of the pipeline uses."""

from __future__ import annotations

import numpy as np
import torch

from pipeline.kinematics import RigTensors, forward_kinematics, skinning_transforms


def pose_root_free(rt: RigTensors, rot: np.ndarray, skin_indices: np.ndarray, skin_weights: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """rot (T, J, 3) with zero root translation → (joint positions (T, J, 3), lowest vertex
    height (T,)).

    Only the height of each skinned vertex is needed, so it is computed from the sparse top-4
    skin directly: y_{t,i} = Σ_k w_ik · (G_{t,j_ik} B_{j_ik})[1, :] · [v_i, 1] — (T, V, 4) work
    instead of the dense (T, V, J) blend.
    """
    r = torch.as_tensor(rot, dtype=rt.vertices.dtype)
    T, J = r.shape[:2]
    zeros_root, zeros_off = torch.zeros(T, 3, dtype=r.dtype), torch.zeros(T, J, 3, dtype=r.dtype)
    with torch.no_grad():
        G = forward_kinematics(r, zeros_root, zeros_off, rt.rest_offsets, rt.parents)
        # float32 is ample for heights (µm) and halves the memory traffic of the gather
        row_y = skinning_transforms(G, rt.inverse_bind)[:, :, 1, :].float()          # (T, J, 4)
        idx = torch.as_tensor(np.array(skin_indices, np.int64))          # (V, 4) copies: may be read-only
        w = torch.as_tensor(np.array(skin_weights, np.float32))          # (V, 4)
        vh = torch.cat([rt.vertices.float(), torch.ones(len(rt.vertices), 1)], 1)     # (V, 4)
        lowest = torch.empty(T, dtype=torch.float32)
        for t0 in range(0, T, 32):                     # frame chunks keep the temporaries small
            ry = row_y[t0:t0 + 32]
            y = sum((w[:, k] * (ry[:, idx[:, k]] * vh).sum(-1) for k in range(idx.shape[1])),
                    torch.zeros(()))                                                    # (t, V)
            lowest[t0:t0 + 32] = y.min(1).values
    return G[:, :, :3, 3].numpy().astype(np.float64), lowest.numpy().astype(np.float64)


def yaw_matrix(theta: np.ndarray) -> np.ndarray:
    """(T,) yaw angles → (T, 3, 3) rotations about +Y."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros((len(theta), 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 1, 1], R[:, 2, 0], R[:, 2, 2] = c, s, 1.0, -s, c
    return R


def _fill_steps(v: np.ndarray, known: np.ndarray, cyclic: bool) -> np.ndarray:
    """Linear interpolation of the (S, 2) step velocities where ``known`` is False (wrapping round
    the loop for cyclic motion); zero when nothing is known."""
    S = len(v)
    if not known.any():
        return np.zeros_like(v)
    idx = np.nonzero(known)[0]
    out = v.copy()
    steps = np.arange(S)
    for d in range(v.shape[1]):
        if cyclic:
            xp = np.concatenate([idx - S, idx, idx + S])
            fp = np.tile(v[idx, d], 3)
        else:
            xp, fp = idx, v[idx, d]
        out[~known, d] = np.interp(steps[~known], xp, fp)
    return out


def derive_root(joints: np.ndarray, lowest: np.ndarray, contact_joints: list[int], planted: np.ndarray,
                flight_step: np.ndarray, air: np.ndarray, heading: np.ndarray, cyclic: bool) -> np.ndarray:
    """Root translation (T, 3).

    joints: (T, J, 3) root-free joint positions; lowest: (T,) root-free lowest vertex height;
    planted: (T, n_contacts) bool; flight_step: (T−1, 3) character-frame displacement per
    airborne step; air: (T,) extra height; heading: (T,) yaw. While a foot is planted at both
    ends of a step the root moves by minus that foot's root-relative displacement (averaged over
    planted feet), which keeps planted feet fixed in the world; steps with no planted foot
    interpolate the neighbouring ground speed and add ``flight_step`` turned by the heading.
    """
    T = len(joints)
    root = np.zeros((T, 3))
    root[:, 1] = -lowest + air
    steps = np.zeros((T - 1, 2))
    known = np.zeros(T - 1, dtype=bool)
    if contact_joints:
        feet = joints[:, contact_joints][:, :, [0, 2]]                 # (T, n, 2)
        both = planted[1:] & planted[:-1]                               # (T-1, n)
        d = feet[1:] - feet[:-1]
        count = both.sum(1)
        known = count > 0
        steps[known] = -(d * both[..., None]).sum(1)[known] / count[known, None]
    steps = _fill_steps(steps, known, cyclic)
    flight = np.einsum("tij,tj->ti", yaw_matrix(heading[:-1]), flight_step)[:, [0, 2]]
    steps[~known] += flight[~known]
    root[1:, 0] = np.cumsum(steps[:, 0])
    root[1:, 2] = np.cumsum(steps[:, 1])
    return root


def fit_root_steps(R: np.ndarray, joints: np.ndarray, contact_joints: list[int], planted: np.ndarray,
                   steps: np.ndarray, start: np.ndarray, flight_weight: float = 0.3) -> np.ndarray:
    """Horizontal root control points (N, 2) that minimise planted-foot sliding directly.

    R: (T, N) basis of the root curve; joints: (T, J, 3) root-free joint positions; steps:
    (T−1, 2) target root steps (used where no foot is planted, with weight ``flight_weight``);
    start: (2,) the root's x, z at frame 0 (held exactly). Each (step, planted foot) pair asks
    Δroot = −Δfoot; the least-squares answer spreads any disagreement between several planted
    feet evenly instead of letting a curve fit put it anywhere.
    """
    D = R[1:] - R[:-1]                                                  # (T-1, N)
    rows, rhs, w = [], [], []
    both = planted[1:] & planted[:-1] if contact_joints else np.zeros((len(D), 0), bool)
    feet = joints[:, contact_joints][:, :, [0, 2]] if contact_joints else None
    for t in range(len(D)):
        planted_now = np.nonzero(both[t])[0]
        if planted_now.size:
            assert feet is not None  # a foot is planted only where there are contact joints
            for f in planted_now:
                rows.append(D[t]); rhs.append(-(feet[t + 1, f] - feet[t, f])); w.append(1.0)
        else:
            rows.append(D[t]); rhs.append(steps[t]); w.append(flight_weight)
    A, b = np.array(rows), np.array(rhs)
    sw = np.sqrt(np.array(w))[:, None]
    A, b = A * sw, b * sw
    # Equality R_0 c = start through the KKT system of the normal equations.
    N = R.shape[1]
    K = np.zeros((N + 1, N + 1))
    K[:N, :N] = A.T @ A + 1e-9 * np.eye(N)
    K[:N, N] = K[N, :N] = R[0]
    sol = np.linalg.solve(K, np.concatenate([A.T @ b, start[None]], 0))
    return sol[:N]
