"""Bone-heat skinning weights (Baran & Popović, "Automatic rigging and animation of 3D characters").

Each joint owns the segments from it to its children. A leaf joint (a hand, a foot, a head, a tail
or wing tip) owns its extremity: the outer end of its last bone, from one limb radius before the
joint (at most half the bone) to two radii past it, so rotating a hand moves the hand; its parent's
segment stops where the leaf's begins. Every vertex is
attached to the nearest bone it can *see* (the straight segment to the bone stays inside the
shape), with heat H_i = c / d_i² where d_i is that distance. Weights of joint j solve
(L + M H) w_j = M H p_j with the cotangent Laplacian L, lumped mass M and p_j the indicator of
vertices attached to j — one sparse factorisation, one back-substitution per joint. The result is
non-negative, smooth along the surface, sums to one and stays on the limb that contains the
vertex, because heat only enters through visible bones.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from pipeline.shape.inflate import cotangent_laplacian

InsideFn = Callable[[np.ndarray], np.ndarray]  # (N, 3) points → (N,) bool inside the shape


def joint_segments(positions: np.ndarray, parents: np.ndarray, leaf_radius: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segments owned by each joint: (S, 3) starts, (S, 3) ends, (S,) owning joint.

    positions: (J, 3); parents: (J,); leaf_radius: (J,) local thickness at each joint. Without
    it a leaf owns only its own point; with it a leaf owns its extremity (module docstring).
    """
    J = len(positions)
    P = np.asarray(positions, np.float64)
    has_child = np.zeros(J, bool)
    has_child[np.asarray(parents[1:], np.int64)] = True
    starts, ends, owner = [], [], []
    leaf_seg: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for j in np.nonzero(~has_child)[0]:
        p = int(parents[j])
        bone = P[j] - P[p] if p >= 0 else np.zeros(3)
        length = float(np.linalg.norm(bone))
        if leaf_radius is None or length < 1e-9:
            leaf_seg[int(j)] = (P[j], P[j])
            continue
        d, r = bone / length, float(leaf_radius[j])
        leaf_seg[int(j)] = (P[j] - d * min(0.5 * length, r), P[j] + d * 2.0 * r)
    for c in range(1, J):
        p = int(parents[c])
        starts.append(P[p])
        ends.append(leaf_seg[c][0] if c in leaf_seg else P[c])
        owner.append(p)
    for leaf, (a, b) in leaf_seg.items():
        starts.append(a)
        ends.append(b)
        owner.append(leaf)
    return np.asarray(starts, np.float64), np.asarray(ends, np.float64), np.asarray(owner, np.int64)


def limb_radius(vertices: np.ndarray, positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(J,) thickness of the limb at each joint: distance to the nearest vertex (V, 3) from the
    joint or from the middle of the bone into it, whichever is deeper — a hand or head joint
    placed at the tip of its limb, near the surface, still gets the limb's thickness."""
    P = np.asarray(positions, np.float64)
    par = np.asarray(parents, np.int64)
    mid = 0.5 * (P + P[np.maximum(par, 0)])
    tree = cKDTree(vertices)
    return np.maximum(tree.query(P)[0], tree.query(mid)[0])


def point_segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points (V, 3) to segments (S, 3)-(S, 3) → ((V, S) distance, (V, S, 3) closest point)."""
    ab = b - a                                            # (S, 3)
    denom = np.maximum((ab * ab).sum(1), 1e-18)
    t = np.clip(((x[:, None, :] - a[None]) * ab[None]).sum(2) / denom, 0.0, 1.0)  # (V, S)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(x[:, None, :] - closest, axis=2), closest


def visible_segments(vertices: np.ndarray, closest: np.ndarray, inside: InsideFn | None,
                     candidates: np.ndarray, samples: int = 8) -> np.ndarray:
    """(V, K) bool: is the straight path vertex → closest point of candidate k inside the shape?"""
    V, K = candidates.shape
    vis = np.ones((V, K), bool)
    if inside is None:
        return vis
    t = np.linspace(0.15, 1.0, samples)
    for k in range(K):
        c = closest[np.arange(V), candidates[:, k]]                 # (V, 3)
        pts = vertices[:, None, :] + t[None, :, None] * (c - vertices)[:, None, :]
        vis[:, k] = inside(pts.reshape(-1, 3)).reshape(V, samples).all(axis=1)
    return vis


def bone_heat_weights(vertices: np.ndarray, faces: np.ndarray, positions: np.ndarray,
                      parents: np.ndarray, inside: InsideFn | None = None,
                      heat: float = 1.0, candidates: int = 6) -> np.ndarray:
    """Dense (V, J) skinning weights by bone heat.

    vertices: (V, 3); faces: (F, 3); positions: (J, 3) joints; parents: (J,) topological;
    inside: optional visibility oracle (points (N, 3) → (N,) bool) of the solid.
    """
    V, J = len(vertices), len(positions)
    if J == 1:
        return np.ones((V, 1))
    X = vertices.astype(np.float64)
    leaf_radius = limb_radius(X, positions, parents)
    a, b, owner = joint_segments(positions, parents, leaf_radius)
    seg = np.zeros(V, np.int64)
    d = np.zeros(V)
    for lo in range(0, V, 8192):  # bounded memory: (chunk, S, 3) closest points at a time
        x = X[lo: lo + 8192]
        dist, closest = point_segment_distance(x, a, b)
        order = np.argsort(dist, axis=1)[:, : min(candidates, len(a))]               # (v, K)
        vis = visible_segments(x, closest, inside, order)
        first = np.where(vis.any(axis=1), vis.argmax(axis=1), 0)                     # nearest visible
        rows = np.arange(len(x))
        seg[lo: lo + len(x)] = order[rows, first]
        d[lo: lo + len(x)] = dist[rows, order[rows, first]]
    d = np.maximum(d, 1e-6 * max(np.ptp(vertices, axis=0).max(), 1e-9))
    attach = owner[seg]
    # Ties between a joint's child segment and the parent's segment (at the joint itself) do not
    # matter: heat diffuses across them.
    L, mass = cotangent_laplacian(vertices.astype(np.float64), faces)
    Hm = sp.diags(mass * heat / d ** 2)
    A = (L + Hm).tocsc()
    solve = spla.factorized(A)
    P = np.zeros((V, J))
    P[np.arange(V), attach] = 1.0
    rhs = Hm @ P
    W = np.column_stack([solve(rhs[:, j]) if rhs[:, j].any() else np.zeros(V) for j in range(J)])
    W = np.clip(W, 0.0, None)
    W[W < 1e-4] = 0.0
    total = W.sum(1, keepdims=True)
    empty = total[:, 0] <= 1e-9
    W[empty, attach[empty]] = 1.0
    return W / W.sum(1, keepdims=True)


def top4(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense (V, J) weights → top-4 (V, 4) int64 indices and (V, 4) float32 weights summing to 1."""
    k = min(4, W.shape[1])
    idx = np.argsort(-W, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(W, idx, 1)
    if k < 4:
        idx = np.pad(idx, ((0, 0), (0, 4 - k)))
        w = np.pad(w, ((0, 0), (0, 4 - k)))
    w = w / np.maximum(w.sum(1, keepdims=True), 1e-12)
    return idx.astype(np.int64), w.astype(np.float32)
