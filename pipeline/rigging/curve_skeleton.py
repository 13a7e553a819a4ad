"""Curve skeletons of 2D silhouettes and 3D voxel solids, as joint trees.

A thinned skeleton (one pixel/voxel wide) with its radius function (distance to the boundary) is
turned into a graph, cycles are cut at their thinnest point (a maximum spanning tree on radius),
spurs that do not stick out of their junction's inscribed ball are pruned, and the remaining
branches are subdivided into bones. The same code serves pixels (D = 2) and voxels (D = 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree


@dataclass
class Branch:
    """A path of skeleton points between two key points (junctions or ends).

    points: (P, D) float64 grid coordinates from ``start`` to ``end``; radius: (P,) float64.
    """

    start: int
    end: int
    points: np.ndarray
    radius: np.ndarray
    idx: np.ndarray | None = None  # (P,) indices of the points in the skeleton graph

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


@dataclass
class JointTree:
    """Joints extracted from a curve skeleton, in grid coordinates.

    positions: (J, D) float64; parents: (J,) int64 topological (root 0); radius: (J,) float64
    local thickness; chain: (J,) int64 index of the branch each joint was placed on (−1 root);
    is_end: (J,) bool joints at a skeleton end point.
    """

    positions: np.ndarray
    parents: np.ndarray
    radius: np.ndarray
    chain: np.ndarray
    is_end: np.ndarray
    branches: list[Branch] = field(default_factory=list)


def _grid_graph(skel: np.ndarray, radius_map: np.ndarray) -> tuple[np.ndarray, np.ndarray, sp.csr_matrix]:
    """Skeleton cells → (coords (N, D), radius (N,), symmetric sparse adjacency with lengths)."""
    coords = np.argwhere(skel)
    index = -np.ones(skel.shape, np.int64)
    index[tuple(coords.T)] = np.arange(len(coords))
    rows, cols, vals = [], [], []
    D = skel.ndim
    for step in product((-1, 0, 1), repeat=D):
        off = np.array(step)
        if not off.any() or tuple(off) < (0,) * D:  # each undirected neighbour pair once
            continue
        nb = coords + off
        ok = np.all((nb >= 0) & (nb < skel.shape), axis=1)
        j = -np.ones(len(coords), np.int64)
        j[ok] = index[tuple(nb[ok].T)]
        has = j >= 0
        rows.append(np.nonzero(has)[0])
        cols.append(j[has])
        vals.append(np.full(has.sum(), np.linalg.norm(off)))
    r, c, v = (np.concatenate(x) if x else np.zeros(0) for x in (rows, cols, vals))
    n = len(coords)
    A = sp.coo_matrix((v, (r.astype(np.int64), c.astype(np.int64))), (n, n)).tocsr()
    return coords.astype(np.float64), radius_map[tuple(coords.T)].astype(np.float64), A + A.T


def skeleton_tree(skel: np.ndarray, radius_map: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[list[int]]]:
    """Largest connected piece of a thinned skeleton as a tree (adjacency lists).

    Cycles (from holes) are cut where the shape is thinnest: the spanning tree maximises radius
    along kept edges. Returns (coords (N, D), radius (N,), neighbours per point).
    """
    coords, radius, A = _grid_graph(skel, radius_map)
    if len(coords) == 0:
        return coords, radius, []
    ncomp, label = connected_components(A, directed=False)
    keep = np.nonzero(label == np.argmax(np.bincount(label)))[0]
    coords, radius, A = coords[keep], radius[keep], A[keep][:, keep].tocoo()
    # Cost is high for thin edges; a tiny length term prefers axis steps over diagonals.
    rmax = radius.max() + 1.0
    cost = (rmax - np.minimum(radius[A.row], radius[A.col])) + 1e-3 * A.data
    T = minimum_spanning_tree(sp.csr_matrix((cost, (A.row, A.col)), A.shape)).tocoo()
    nbrs: list[list[int]] = [[] for _ in range(len(coords))]
    for a, b in zip(T.row.tolist(), T.col.tolist()):
        nbrs[a].append(b)
        nbrs[b].append(a)
    return coords, radius, nbrs


def _branches(nbrs: list[list[int]], coords: np.ndarray, radius: np.ndarray, alive: np.ndarray) -> list[Branch]:
    """Split a tree into branches between key points (degree ≠ 2)."""
    deg = np.array([sum(alive[n] for n in nb) if alive[i] else 0 for i, nb in enumerate(nbrs)])
    keys = [i for i in range(len(nbrs)) if alive[i] and deg[i] != 2]
    if not keys:  # a closed loop cannot happen in a tree; a single point can
        alive_idx = np.nonzero(alive)[0]
        keys = [int(alive_idx[0])] if len(alive_idx) else []
    out: list[Branch] = []
    seen: set[tuple[int, int]] = set()
    for k in keys:
        for first in nbrs[k]:
            if not alive[first] or (k, first) in seen:
                continue
            path, prev, cur = [k], k, first
            while True:
                path.append(cur)
                nxt = [n for n in nbrs[cur] if alive[n] and n != prev]
                if deg[cur] != 2 or not nxt:
                    break
                prev, cur = cur, nxt[0]
            seen.add((path[-1], path[-2]))
            seen.add((k, first))
            idx = np.array(path)
            out.append(Branch(path[0], path[-1], coords[idx], radius[idx], idx))
    return out


def prune_spurs(nbrs: list[list[int]], coords: np.ndarray, radius: np.ndarray,
                ratio: float = 0.6, min_length: float = 3.0, mirror_col: float | None = None
                ) -> tuple[np.ndarray, list[Branch]]:
    """Remove end branches that barely leave their junction's inscribed ball.

    An end branch of length L ending with radius r at a junction of radius R sticks out of that
    ball by L + r − R; it is kept when that exceeds ``ratio``·R (and ``min_length`` cells).
    With ``mirror_col`` (the column of a symmetric shape's axis) a pruned branch whose mirror
    image is a kept one is put back: a pair of flippers that both barely clear a round body
    must not lose one of them to stroke noise. Returns (alive (N,) bool, branches of the tree).
    """
    alive, branches, pruned = _prune(nbrs, coords, radius, ratio, min_length)
    if mirror_col is None or not pruned:
        return alive, branches
    ends = [i for i in np.nonzero(alive)[0] if sum(alive[n] for n in nbrs[i]) == 1]
    tips = coords[ends].astype(np.float64).reshape(-1, coords.shape[1])
    restored = False
    for tip, idx, length in pruned:
        mirrored = np.array([tip[0], 2 * mirror_col - tip[1]])
        if abs(tip[1] - mirror_col) < 0.25 * length or len(tips) == 0:
            continue                                   # on the axis itself: no partner to match
        removed = set(idx.tolist())
        attached = any(alive[n] for i in removed for n in nbrs[i] if n not in removed)
        if attached and np.linalg.norm(tips - mirrored, axis=1).min() <= max(0.35 * length, 2.0):
            alive[idx] = True       # (only while the junction it hung from is still there)
            restored = True
    return (alive, _branches(nbrs, coords, radius, alive)) if restored else (alive, branches)


def _prune(nbrs: list[list[int]], coords: np.ndarray, radius: np.ndarray, ratio: float,
           min_length: float) -> tuple[np.ndarray, list[Branch], list[tuple[np.ndarray, np.ndarray, float]]]:
    """The pruning loop of `prune_spurs`; also returns each pruned spur as (tip coords, point
    indices removed, length)."""
    alive = np.ones(len(coords), bool)
    pruned: list[tuple[np.ndarray, np.ndarray, float]] = []
    for _ in range(50):
        branches = _branches(nbrs, coords, radius, alive)
        deg = np.array([sum(alive[n] for n in nb) if alive[i] else 0 for i, nb in enumerate(nbrs)])
        worst, worst_score = None, np.inf
        for b in branches:
            ends = [e for e in (b.start, b.end) if deg[e] == 1]
            if len(ends) != 1:
                continue
            R = radius[b.start if ends[0] == b.end else b.end]
            protrusion = b.length + radius[ends[0]] - R
            score = protrusion - max(ratio * R, min_length)
            if score < 0 and score < worst_score:
                worst, worst_score = b, score
        if worst is None:
            return alive, branches, pruned
        tip_first = worst.end if deg[worst.end] == 1 else worst.start
        # Remove every point of the spur except the junction it hangs from.
        assert worst.idx is not None  # `_branches` records every branch's point indices
        removed = worst.idx[1:] if tip_first == worst.end else worst.idx[:-1]
        alive[removed] = False
        pruned.append((coords[tip_first].astype(np.float64), removed, float(worst.length)))
    return alive, _branches(nbrs, coords, radius, alive), pruned


def _resample_path(points: np.ndarray, radius: np.ndarray, fractions: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Points and radii at the given arc-length fractions (0 = start, 1 = end) of a polyline."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.asarray(fractions) * arc[-1]
    P = np.stack([np.interp(t, arc, points[:, d]) for d in range(points.shape[1])], axis=1)
    return P, np.interp(t, arc, radius)


MAX_BONES_PER_BRANCH = 10   # a long snake or tentacle; a straight limb keeps at most 4


def split_at_bends(points: np.ndarray, radius: np.ndarray, fractions: list[float], size: float,
                   keep_last: bool = False) -> list[float]:
    """Add joints where a bone would cut a corner of its path.

    points: (P, D) path, radius: (P,) local half-width along it; ``fractions``: sorted arc-length
    fractions of the joints after the path's start (its parent joint). A bone whose path strays from
    its chord by more than 0.6 of the local half-width (the chord leaves the body) or 0.03·``size``
    is split at the point
    farthest from it, until none does or the branch has `MAX_BONES_PER_BRANCH` bones. Both new
    bones must be at least two half-widths and 0.05·``size`` long. With ``keep_last`` the bone
    ending at the limb's tip stays whole: the tip joint owns the end of the body only when the
    bone before it reaches that far (a foot turned sideways stays the foot). Straight limbs are
    left as they are; a wavy snake gets a joint in every bend.
    """
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] <= 0:
        return fractions
    f = arc / arc[-1]
    out = sorted(fractions)
    while len(out) < MAX_BONES_PER_BRANCH:
        worst, where = 0.0, None
        bones = list(zip([0.0] + out[:-1], out))
        for a, b in bones[:-1] if keep_last else bones:
            inside = np.nonzero((f > a) & (f < b))[0]
            if len(inside) == 0:
                continue
            (pa, pb), _ = _resample_path(points, radius, np.array([a, b]))
            d = pb - pa
            t = np.clip(((points[inside] - pa) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
            off = np.linalg.norm(points[inside] - (pa + t[:, None] * d), axis=1)
            r = float(np.median(radius[inside]))
            limit = max(0.6 * r, 0.03 * size)
            shortest = max(2.0 * r, 0.05 * size) / arc[-1]
            ok = (f[inside] - a >= shortest) & (b - f[inside] >= shortest)
            if not ok.any():
                continue
            k = int(np.argmax(np.where(ok, off, -1.0)))
            if off[k] > limit and off[k] / limit > worst:
                worst, where = off[k] / limit, float(f[inside[k]])
        if where is None:
            return out
        out = sorted(out + [where])
    return out


def _smooth_path(points: np.ndarray, window: int = 5) -> np.ndarray:
    """Moving-average a grid path (keeping its ends) so joints do not sit on pixel stairs."""
    if len(points) <= 2 or window < 2:
        return points
    k = np.ones(window) / window
    pad = np.pad(points, ((window // 2, window // 2), (0, 0)), mode="edge")
    sm = np.stack([np.convolve(pad[:, d], k, mode="valid") for d in range(points.shape[1])], axis=1)
    sm[0], sm[-1] = points[0], points[-1]
    return sm


def split_at_thickest(branches: list[Branch], radius: np.ndarray, min_ratio: float = 1.5) -> list[Branch]:
    """Make the thickest skeleton point a key point when no junction is nearly as thick.

    A fish or a snake has its junctions at the thin tail or fins; the body's centre is the
    widest point of a branch, and the root belongs there.
    """
    if not branches:
        return branches
    keys = {b.start for b in branches} | {b.end for b in branches}
    deg: dict[int, int] = {}
    for b in branches:
        deg[b.start] = deg.get(b.start, 0) + 1
        deg[b.end] = deg.get(b.end, 0) + 1
    junction_r = max((radius[k] for k in keys if deg[k] >= 3), default=0.0)
    bi, pi = max(((i, int(np.argmax(b.radius))) for i, b in enumerate(branches)),
                 key=lambda t: branches[t[0]].radius[t[1]])
    b = branches[bi]
    if b.radius[pi] < min_ratio * junction_r or pi in (0, len(b.points) - 1) or b.idx is None:
        return branches
    mid = int(b.idx[pi])
    first = Branch(b.start, mid, b.points[: pi + 1], b.radius[: pi + 1], b.idx[: pi + 1])
    second = Branch(mid, b.end, b.points[pi:], b.radius[pi:], b.idx[pi:])
    return branches[:bi] + [first, second] + branches[bi + 1:]


def choose_root(branches: list[Branch], radius: np.ndarray, coords: np.ndarray) -> int:
    """Key point to root the tree at: a thick junction near the middle of the tree.

    Score = radius × centrality, where centrality falls with the farthest path length from the
    point (its eccentricity) relative to the tree's smallest eccentricity. Degree-2 key points
    (made by `split_at_thickest`) count as junctions.
    """
    keys = sorted({b.start for b in branches} | {b.end for b in branches})
    if not branches:
        return int(np.argmax(radius))
    adj: dict[int, list[tuple[int, float]]] = {k: [] for k in keys}
    for b in branches:
        adj[b.start].append((b.end, b.length))
        adj[b.end].append((b.start, b.length))

    def eccentricity(src: int) -> float:
        dist, stack = {src: 0.0}, [src]
        while stack:
            u = stack.pop()
            for v, w in adj[u]:
                if v not in dist:
                    dist[v] = dist[u] + w
                    stack.append(v)
        return max(dist.values())

    ecc = {k: eccentricity(k) for k in keys}
    junctions = [k for k in keys if len(adj[k]) >= 2] or keys
    e_min = min(ecc[k] for k in junctions)
    return max(junctions, key=lambda k: radius[k] * np.exp(-2.0 * (ecc[k] - e_min) / max(e_min, 1.0)))


def build_joint_tree(branches: list[Branch], root: int, radius: np.ndarray, size: float,
                     bone_length: float = 0.14, max_joints: int = 96) -> JointTree:
    """Place joints along the pruned branches, walking outwards from ``root``.

    End branches get a base joint where they leave the junction's inscribed ball (a shoulder or
    hip), then bones of about ``bone_length``·``size`` (at least two on a long limb, so it has an
    elbow or knee); inner branches are split by length alone.
    """
    by_key: dict[int, list[int]] = {}
    for i, b in enumerate(branches):
        by_key.setdefault(b.start, []).append(i)
        by_key.setdefault(b.end, []).append(i)
    keys_deg = {k: len(v) for k, v in by_key.items()}
    root_pos = None
    for b in branches:
        if b.start == root:
            root_pos = b.points[0]
        elif b.end == root:
            root_pos = b.points[-1]
    if root_pos is None:  # a single point
        raise ValueError("empty skeleton")
    positions, parents, radii, chain, is_end = [root_pos], [-1], [float(radius[root])], [-1], [False]
    stack = [(root, 0, -1)]
    visited_branches: set[int] = set()
    while stack:
        key, joint, from_branch = stack.pop(0)
        for bi in by_key.get(key, []):
            if bi in visited_branches:
                continue
            visited_branches.add(bi)
            b = branches[bi]
            pts, rad = (b.points, b.radius) if b.start == key else (b.points[::-1], b.radius[::-1])
            other = b.end if b.start == key else b.start
            terminal = keys_deg.get(other, 1) == 1
            if terminal:
                pts, rad = _cut_at_blob(pts, rad)
            pts = _smooth_path(pts)
            L = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
            fr: list[float] = []
            if terminal:
                base = _limb_base_fraction(pts, rad, min_length=0.15 * size)
                rest = L * (1 - base)
                n = int(np.clip(round(rest / (bone_length * size)), 1, 4))
                if rest > 1.2 * bone_length * size:
                    n = max(n, 2)
                if base > 0.05 and base * L > 0.3 * rad[0]:
                    fr.append(base)
                fr += list(base + (1 - base) * np.arange(1, n + 1) / n)
            else:
                n = int(np.clip(round(L / (bone_length * size)), 1, 4))
                fr = list(np.arange(1, n + 1) / n)
            fr = split_at_bends(pts, rad, fr, size, keep_last=terminal)
            P, R = _resample_path(pts, rad, np.array(fr))
            parent = joint
            for k in range(len(fr)):
                positions.append(P[k])
                parents.append(parent)
                radii.append(float(R[k]))
                chain.append(bi)
                is_end.append(bool(terminal and k == len(fr) - 1))
                parent = len(positions) - 1
            if not terminal:
                stack.append((other, parent, bi))
    tree = JointTree(np.array(positions), np.array(parents, np.int64), np.array(radii),
                     np.array(chain, np.int64), np.array(is_end, bool), branches)
    return _limit_joints(tree, max_joints)


def _cut_at_blob(pts: np.ndarray, rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End a limb at the centre of its end blob (a head, a mitten hand, a round foot).

    The blob is the widest point of the limb's outer half; it counts when a constriction (a wrist,
    a neck) comes before it and what lies beyond it is short (inside the blob) or much thinner
    than it (crown spikes, fingers, hair strands).
    """
    n = len(pts)
    if n < 6:
        return pts, rad
    m = n // 2 + int(np.argmax(rad[n // 2:]))
    if m >= n - 2:
        return pts, rad
    neck = rad[: m].min() if m > 0 else rad[m]
    beyond_len = float(np.linalg.norm(np.diff(pts[m:], axis=0), axis=1).sum())
    thin_beyond = np.median(rad[m + 1:]) < 0.5 * rad[m] and beyond_len < 3.0 * rad[m]
    # Radii of a few cells are too coarse to tell a blob from noise.
    if rad[m] >= 3.0 and rad[m] > 1.3 * neck and (beyond_len < 1.2 * rad[m] or thin_beyond):
        return pts[: m + 1], rad[: m + 1]
    return pts, rad


def _exit_fraction(pts: np.ndarray, r0: float) -> float:
    """Arc-length fraction where a path leaves the ball of radius ``r0`` around its first point."""
    d = np.linalg.norm(pts - pts[0], axis=1)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    out = np.nonzero(d >= 0.9 * r0)[0]
    if len(out) == 0 or arc[-1] <= 0:
        return 0.0
    return float(min(arc[out[0]] / arc[-1], 0.6))


def _limb_base_fraction(pts: np.ndarray, rad: np.ndarray, min_length: float) -> float:
    """Arc-length fraction of an end branch's base joint (a shoulder, a hip, a tail's root).

    Normally where the branch leaves its junction's inscribed ball. A round body is wider than
    that ball, though (a child's belly, an egg-shaped bird): when the limb's outer part has an
    even thickness and the skeleton at the ball's edge is still much thicker than that, the base
    moves out to where the thickness comes down to the limb's, i.e. where the limb leaves the
    body; otherwise an arm pivots at the belly's centre and drags the belly along. Tapering
    branches (tails, tentacles) have no even outer part and keep the ball's edge; so do branches
    shorter than ``min_length`` (fingers, ears: no body to leave).
    """
    base = _exit_fraction(pts, rad[0])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] < max(min_length, 1e-9):
        return base
    frac = arc / arc[-1]
    outer = rad[(frac >= 0.7) & (frac <= 0.95)]
    if len(outer) < 3:
        return base
    limb_radius = float(np.median(outer))
    spread = np.percentile(outer, 90) - np.percentile(outer, 10)
    even = spread < 0.5 * limb_radius
    at_base = rad[min(int(np.searchsorted(frac, base)), len(rad) - 1)]
    if not even or at_base <= 1.6 * limb_radius:
        return base
    outside = np.nonzero((frac >= base) & (rad <= 1.3 * limb_radius))[0]
    return float(min(frac[outside[0]], 0.75)) if len(outside) else base


def _limit_joints(tree: JointTree, max_joints: int) -> JointTree:
    """Drop the joints farthest from the root (keeping every end) until ``max_joints`` remain."""
    J = len(tree.parents)
    if J <= max_joints:
        return tree
    keep = np.zeros(J, bool)
    keep[0] = True
    depth = np.zeros(J, np.int64)
    for j in range(1, J):
        depth[j] = depth[tree.parents[j]] + 1
    order = np.argsort(depth, kind="stable")
    keep[order[:max_joints]] = True
    new_index = -np.ones(J, np.int64)
    new_index[keep] = np.arange(keep.sum())
    parents = []
    for kept in np.nonzero(keep)[0]:
        p = tree.parents[kept]
        while p >= 0 and not keep[p]:
            p = tree.parents[p]
        parents.append(new_index[p] if p >= 0 else -1)
    k = keep
    return JointTree(tree.positions[k], np.array(parents, np.int64), tree.radius[k], tree.chain[k],
                     tree.is_end[k], tree.branches)
