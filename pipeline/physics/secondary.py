"""Spring–mass secondary motion (the paper's "Secondary Motion Effects").

Dynamic vertices (tails, ears, hair, wing tips, antennae...) are chosen from the skinning weights
and the skeleton's labels and topology; anchors (spine, skull, limbs) stay on linear blend
skinning. Each dynamic vertex i follows its LBS target q̂_i through

    F_i = −k_pos (q_i − q̂_i)                                position spring
          + Σ_j k_struct · clamp(‖q_j − q_i‖ − l⁰_ij, ±0.3 l⁰_ij) · (q_j − q_i)/‖q_j − q_i‖
          − d (vel_i − vel̂_i)                               damping
          + (0, −g m, 0)                                     gravity

integrated with semi-implicit Euler substeps, the velocity clamped to v_max and the distance to the
target clamped to d_max, and blended q_out = q̂ + w (q − q̂) with w ∈ [0, 1] rising from the anchor
to the tip. Damping acts on the velocity relative to the target's, so a character travelling at
constant speed does not trail its tail by d·v/k (the paper's vel is read in the body's frame).
Everything is torch and differentiable w.r.t. the targets, hence w.r.t. the skeletal parameters.
Shapes: T frames, V vertices, S simulated vertices (dynamic + pinned neighbours), D dynamic
vertices, E springs.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.config import AnimateOptions, SecondaryOptions
from pipeline.errors import SimulationDivergedError, check_shape
from pipeline.io.rig_memo import per_rig
from pipeline.kinematics import RigTensors
from pipeline.progress import Progress, null_progress
from pipeline.types import MotionParams, Rig, SecondaryMotion

# Labels whose whole chain is soft, and labels that are soft only near their tip.
SOFT_LABELS = ("tail", "ear", "hair")
TIP_LABELS = ("wing", "fin", "other")
# Stiffness multiplier per region label: hair floats, wing tips are stiff feathers.
REGION_STIFFNESS = {"tail": 1.0, "ear": 0.8, "hair": 0.6, "wing": 1.6, "fin": 1.2, "other": 1.0}
# An "other" chain (antenna, cord, crown lobe) is soft only when the body around it is thinner
# than this share of its length: a lobe of a blob that sprang on its own would shear the blob.
OTHER_MAX_GIRTH = 0.35
# A vertex is dynamic when at least this share of its skinning weight is on dynamic joints.
DYNAMIC_SHARE = 0.5
MAX_STRETCH = 0.3


@contextmanager
def torch_threads(n: int):
    """Run a block with ``n`` intra-op threads, restoring the previous count afterwards.

    The simulator and the optimizer issue thousands of small tensor ops; splitting each over
    threads costs more in hand-offs than it gains (4-6x slower measured on a busy 2-core box).
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@dataclass
class DynamicRegions:
    """The soft part of a rig.

    vertex_ids: (D,) int64 dynamic mesh vertices; region: (D,) int64 index into `region_names`;
    blend: (D,) float32 w_i ∈ [0, 1]; stiffness: (D,) float32 multiplier of k_pos;
    pinned_ids: (P,) int64 anchor vertices adjacent to dynamic ones (they follow LBS exactly);
    edges: (E, 2) int64 springs, indices into the simulated set [vertex_ids, pinned_ids];
    region_names: one name per region (its first joint).
    """

    vertex_ids: np.ndarray
    region: np.ndarray
    blend: np.ndarray
    stiffness: np.ndarray
    pinned_ids: np.ndarray
    edges: np.ndarray
    region_names: list[str]

    @property
    def num_dynamic(self) -> int:
        return len(self.vertex_ids)

    def mask(self, name: str, num_vertices: int) -> np.ndarray:
        """(V,) bool mask of one named region."""
        m = np.zeros(num_vertices, dtype=bool)
        m[self.vertex_ids[self.region == self.region_names.index(name)]] = True
        return m


def _subtree_height(parents: np.ndarray) -> np.ndarray:
    """(J,) number of bones from each joint down to its deepest descendant (0 at leaves)."""
    h = np.zeros(len(parents), dtype=np.int64)
    for j in range(len(parents) - 1, 0, -1):
        h[parents[j]] = max(h[parents[j]], h[j] + 1)
    return h


def dynamic_joints(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """Which joints drive secondary motion and how far along their chain they sit.

    Returns (region (J,) int64, −1 for anchors, else the index of the chain's first soft joint;
    level (J,) float32 in (0, 1], 1 at the chain's tip).
    """
    sk = rig.skeleton
    labels, parents = sk.labels, sk.parents
    height = _subtree_height(parents)
    soft = np.array([l in SOFT_LABELS or (l in TIP_LABELS and height[j] <= 1 and j > 0)
                     for j, l in enumerate(labels)])
    soft[0] = False
    soft &= ~_blob_lobes(rig)
    region = np.full(sk.num_joints, -1, dtype=np.int64)
    depth = np.zeros(sk.num_joints, dtype=np.int64)
    for j in range(1, sk.num_joints):
        if not soft[j]:
            continue
        p = parents[j]
        region[j] = region[p] if soft[p] else j
        depth[j] = depth[p] + 1 if soft[p] else 1
    level = np.zeros(sk.num_joints, dtype=np.float32)
    for r in np.unique(region[region >= 0]):
        members = region == r
        level[members] = depth[members] / depth[members].max()
    return region, level


def _blob_lobes(rig: Rig) -> np.ndarray:
    """(J,) bool: "other" joints whose chain is fat for its length (`OTHER_MAX_GIRTH`).

    A chain runs from the first "other" joint below a differently labelled parent to its
    deepest tip; its length counts the bone from that parent too.
    """
    sk = rig.skeleton
    labels, parents, rest = sk.labels, sk.parents, sk.rest_positions.astype(np.float64)
    J = sk.num_joints
    bone = np.zeros(J)
    bone[1:] = np.linalg.norm(rest[1:] - rest[parents[1:]], axis=1)
    start = np.arange(J)
    for j in range(1, J):                       # topological order: parents come first
        if labels[j] == "other" and labels[parents[j]] == "other":
            start[j] = start[parents[j]]
    reach = bone.copy()                         # longest path from a chain start to each joint
    for j in range(1, J):
        if start[j] != j:
            reach[j] = reach[parents[j]] + bone[j]
    length = np.zeros(J)
    for j in range(J):
        if labels[j] == "other":
            length[start[j]] = max(length[start[j]], reach[j])
    girth = rig.joint_girth()
    other = np.array([l == "other" for l in labels])
    return other & (girth > OTHER_MAX_GIRTH * np.maximum(length[start], 1e-9))


def _mesh_edges(faces: np.ndarray) -> np.ndarray:
    """(F, 3) triangles → (E, 2) unique undirected edges, smaller index first."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)


@per_rig
def find_dynamic_regions(rig: Rig) -> DynamicRegions:
    """Classify the rig's vertices into anchors and soft regions (no manual annotation)."""
    W = rig.dense_weights()                                        # (V, J)
    joint_region, level = dynamic_joints(rig)
    soft_share = W[:, joint_region >= 0].sum(1)
    dyn = np.nonzero(soft_share >= DYNAMIC_SHARE)[0]
    empty = DynamicRegions(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32),
                           np.zeros(0, np.float32), np.zeros(0, np.int64), np.zeros((0, 2), np.int64), [])
    if len(dyn) == 0:
        return empty
    Wd = W[dyn] * (joint_region >= 0)[None]
    main_joint = Wd.argmax(1)
    roots = joint_region[main_joint]
    names_idx = sorted(set(int(r) for r in roots))
    region = np.array([names_idx.index(int(r)) for r in roots], dtype=np.int64)
    # skin-weighted chain level, normalised per region, smoothed: 0 at the anchor, 1 at the tip
    raw = (W[dyn] * level[None]).sum(1)
    blend = np.zeros(len(dyn), dtype=np.float32)
    for r in range(len(names_idx)):
        m = region == r
        x = np.clip(raw[m] / max(raw[m].max(), 1e-6), 0, 1)
        blend[m] = x * x * (3 - 2 * x)
    labels = rig.skeleton.labels
    stiffness = np.array([REGION_STIFFNESS.get(labels[names_idx[r]], 1.0) for r in region], np.float32)
    edges = _mesh_edges(rig.mesh.faces)
    is_dyn = np.zeros(len(W), dtype=bool)
    is_dyn[dyn] = True
    touching = edges[is_dyn[edges].any(1)]
    pinned = np.setdiff1d(np.unique(touching), dyn)
    local = np.full(len(W), -1, dtype=np.int64)
    local[dyn] = np.arange(len(dyn))
    local[pinned] = len(dyn) + np.arange(len(pinned))
    return DynamicRegions(dyn.astype(np.int64), region, blend, stiffness, pinned.astype(np.int64),
                          local[touching], [rig.skeleton.names[j] for j in names_idx])


@dataclass
class SpringParams:
    """Scalar parameters of one simulation (SI units; lengths already scaled to the character)."""

    k_pos: float
    k_struct: float
    damping: float
    gravity: float
    mass: float
    v_max: float
    d_max: float
    dt: float
    substeps: int

    @classmethod
    def from_options(cls, opts: SecondaryOptions, fps: float, height: float) -> "SpringParams":
        return cls(opts.k_pos, opts.k_struct, opts.damping, opts.gravity, opts.mass, opts.v_max,
                   opts.d_max * height, 1.0 / (fps * opts.substeps), opts.substeps)


def _clamp_norm(x: torch.Tensor, limit: float) -> torch.Tensor:
    """(..., 3) vectors scaled down to at most `limit` long (differentiable, finite at 0)."""
    n = (x * x).sum(-1, keepdim=True).clamp_min(1e-20).sqrt()
    return x * torch.clamp(limit / n, max=1.0)


@dataclass
class _Springs:
    """The parts of the force law that stay fixed over a simulation, built once: a substep then
    costs about 40 small tensor operations instead of about 65 (the stage's time is theirs).

    k_pos: (S, 1); first, second: (E,) int64 ends of each spring; rest_len, max_stretch: (E,);
    gravity: (3,) the weight m·g as a force.
    """

    k_pos: torch.Tensor
    first: torch.Tensor
    second: torch.Tensor
    rest_len: torch.Tensor
    max_stretch: torch.Tensor
    gravity: torch.Tensor
    k_struct: float
    damping: float

    @classmethod
    def build(cls, edges: torch.Tensor, rest_len: torch.Tensor, k_pos: torch.Tensor, p: SpringParams,
              like: torch.Tensor) -> "_Springs":
        gravity = torch.tensor([0.0, -p.gravity * p.mass, 0.0], dtype=like.dtype, device=like.device)
        return cls(k_pos[:, None], edges[:, 0].contiguous(), edges[:, 1].contiguous(), rest_len,
                   MAX_STRETCH * rest_len, gravity, p.k_struct, p.damping)

    def forces(self, q: torch.Tensor, target: torch.Tensor, vel_rel: torch.Tensor) -> torch.Tensor:
        """Total force on every simulated vertex: q, target, vel_rel (S, 3) → (S, 3)."""
        f = self.gravity - self.k_pos * (q - target) - self.damping * vel_rel
        if len(self.first):
            d = q.index_select(0, self.second) - q.index_select(0, self.first)    # (E, 3), from i to j
            length = (d * d).sum(-1).clamp_min(1e-20).sqrt()
            stretch = torch.clamp(length - self.rest_len, -self.max_stretch, self.max_stretch)
            fe = d * (self.k_struct * stretch / length)[:, None]                  # pulls i towards j when stretched
            f = f.index_add(0, self.first, fe).index_add(0, self.second, fe, alpha=-1)
        return f


def spring_forces(q: torch.Tensor, target: torch.Tensor, vel_rel: torch.Tensor, edges: torch.Tensor,
                  rest_len: torch.Tensor, k_pos: torch.Tensor, p: SpringParams) -> torch.Tensor:
    """Total force on every simulated vertex.

    q, target, vel_rel: (S, 3); edges: (E, 2) int64; rest_len: (E,); k_pos: (S,) per-vertex
    stiffness. Returns (S, 3).
    """
    return _Springs.build(edges, rest_len, k_pos, p, q).forces(q, target, vel_rel)


def simulate(targets: torch.Tensor, pinned: torch.Tensor, edges: torch.Tensor, rest_len: torch.Tensor,
             stiffness: torch.Tensor, p: SpringParams, warmup: bool = False) -> torch.Tensor:
    """Run the spring–mass system over the frames of a motion.

    targets: (T, S, 3) LBS positions q̂ of the simulated vertices at each frame; pinned: (S,) bool
    (these follow q̂ exactly); edges: (E, 2) int64; rest_len: (E,); stiffness: (S,) k_pos
    multipliers. Targets are interpolated linearly inside a frame's substeps. With ``warmup`` the
    clip is run once first and its end state (relative to the target) starts the real run, so a
    looping clip has no start-up transient. Returns simulated positions q (T, S, 3) (not blended).
    """
    T, S = targets.shape[:2]
    check_shape("targets", targets.shape, (T, S, 3))
    check_shape("pinned", pinned.shape, (S,))
    frame_dt = p.dt * p.substeps
    tvel = torch.zeros_like(targets)                               # target velocity per frame
    if T > 1:
        tvel[1:] = (targets[1:] - targets[:-1]) / frame_dt
        tvel[0] = tvel[1]
    springs = _Springs.build(edges, rest_len, p.k_pos * stiffness, p, targets)
    pin = pinned[:, None]
    step = 1.0 / p.mass * p.dt

    def run(q: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        out = [q]
        for t in range(1, T):
            before, after, target_vel = targets[t - 1], targets[t], tvel[t]
            for s in range(1, p.substeps + 1):
                tgt = torch.lerp(before, after, s / p.substeps)
                f = springs.forces(q, tgt, v - target_vel)
                v = _clamp_norm(torch.add(v, f, alpha=step), p.v_max)
                q_new = tgt + _clamp_norm(torch.add(q, v, alpha=p.dt) - tgt, p.d_max)
                q = torch.where(pin, tgt, q_new)
                v = torch.where(pin, target_vel, v)
            out.append(q)
        return q, v, out

    q0, v0 = targets[0], tvel[0]
    if warmup and T > 1:
        q_end, v_end, _ = run(q0, v0)
        q0 = targets[0] + (q_end - targets[-1])
        v0 = tvel[0] + (v_end - tvel[-1])
    _, _, frames = run(q0, v0)
    q = torch.stack(frames)
    if not torch.isfinite(q).all():
        raise SimulationDivergedError("spring–mass simulation produced NaN or inf")
    return q


def _is_looping(motion: MotionParams, tol: float = 1e-3) -> bool:
    """Frame 0 and frame T−1 have the same joint rotations and root height (a cyclic clip)."""
    if motion.num_frames < 3:
        return False
    return bool(np.abs(motion.rot[0] - motion.rot[-1]).max() < tol
                and abs(motion.root[0, 1] - motion.root[-1, 1]) < tol)


def secondary_residuals(rt: RigTensors, regions: DynamicRegions, rot: torch.Tensor, root: torch.Tensor,
                        offsets: torch.Tensor, p: SpringParams, warmup: bool = False) -> torch.Tensor:
    """Differentiable residuals q_out − q̂ of the dynamic vertices.

    rot: (T, J, 3); root: (T, 3); offsets: (T, J, 3). Returns (T, D, 3). Gradients reach the
    skeletal parameters through the LBS targets.
    """
    sim_ids = torch.from_numpy(np.concatenate([regions.vertex_ids, regions.pinned_ids])).to(rt.vertices.device)
    D = regions.num_dynamic
    sub = RigTensors(rt.vertices[sim_ids], rt.faces[:0], rt.weights[sim_ids], rt.rest_offsets,
                     rt.inverse_bind, rt.parents)
    targets, _ = sub.pose(rot, root, offsets)                      # (T, S, 3)
    S = len(sim_ids)
    dtype, dev = targets.dtype, targets.device
    pinned = torch.zeros(S, dtype=torch.bool, device=dev)
    pinned[D:] = True
    edges = torch.from_numpy(regions.edges).to(dev)
    rest = sub.vertices
    rest_len = (rest[edges[:, 1]] - rest[edges[:, 0]]).norm(dim=-1) if len(edges) else rest.new_zeros(0)
    stiffness = torch.ones(S, dtype=dtype, device=dev)
    stiffness[:D] = torch.from_numpy(regions.stiffness).to(dev, dtype)
    q = simulate(targets, pinned, edges, rest_len, stiffness, p, warmup=warmup)
    blend = torch.from_numpy(regions.blend).to(dev, dtype)
    res = blend[None, :, None] * (q[:, :D] - targets[:, :D])
    return _above_ground(res, targets[:, :D])


def _above_ground(res: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """The ground (y = 0) stops soft parts: a residual may lift a vertex but never push it below
    the floor, nor further below than its skinned target already is.

    res, targets: (T, D, 3). Returns (T, D, 3) with r_y ≥ −max(target_y, 0).
    """
    floor = -torch.relu(targets[..., 1])
    return torch.cat([res[..., :1], torch.maximum(res[..., 1:2], floor[..., None]), res[..., 2:]], -1)


def simulate_secondary(rig: Rig, motion: MotionParams, options: AnimateOptions,
                       progress: Progress = null_progress) -> SecondaryMotion:
    """The secondary stage: spring–mass residuals for the rig's soft regions.

    Returns `SecondaryMotion.empty(T)` when the rig has no dynamic region or the
    ``no_secondary`` ablation is on. A looping clip gets a warm-up pass so its seam stays seamless.
    """
    T = motion.num_frames
    if options.no_secondary:
        return SecondaryMotion.empty(T)
    progress(0.0, "finding soft regions")
    regions = find_dynamic_regions(rig)
    if regions.num_dynamic == 0:
        progress(1.0, "no soft regions")
        return SecondaryMotion.empty(T)
    rt = RigTensors.from_rig(rig)
    p = SpringParams.from_options(options.secondary, options.fps, max(rig.mesh.height, 1e-3))
    progress(0.1, f"simulating {regions.num_dynamic} soft vertices")
    with torch.no_grad(), torch_threads(1):
        res = secondary_residuals(rt, regions, torch.from_numpy(motion.rot), torch.from_numpy(motion.root),
                                  torch.from_numpy(motion.offsets), p, warmup=_is_looping(motion))
    progress(1.0, "secondary motion done")
    return SecondaryMotion(regions.vertex_ids, res.numpy())
