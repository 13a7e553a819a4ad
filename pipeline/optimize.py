"""The optimisation loop: Algorithm 1 of the paper ("Diffusion-Guided Skeleton-based Text-to-3D
Animation"), steps 3–7.

Parameters are the NURBS control points of the joint rotations and of the root path (their rational
weights and knots stay fixed) plus dense per-joint local offsets δ (initialised to zero). Each
iteration evaluates the curves, runs FK + LBS, optionally renders a clip for the diffusion guidance
(MoSDS), adds the physics-inspired terms with their iteration-dependent weights λ(u), and takes one
AdamW step. Without guidance a prior term keeps the motion near the procedural initial motion, so
the physics terms clean artefacts (skating, penetration, jitter) instead of flattening the motion.
After the loop the root height is corrected exactly so that the lowest vertex touches the ground in
grounded frames and never goes below it.

Shapes: T frames, J joints, N control points, V vertices, F feet.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import torch

from pipeline.adamw import AdamW
from pipeline.config import AnimateOptions
from pipeline.errors import SimulationDivergedError
from pipeline.guidance.base import Guidance
from pipeline.io.rig_memo import per_rig
from pipeline.kinematics import RigTensors
from pipeline.motion.nurbs import evaluate_nurbs, sample_times
from pipeline.motion.types import MotionInit
from pipeline.physics import losses as L
from pipeline.physics.objective import MotionProblem, PhysicsObjective
from pipeline.physics.secondary import torch_threads
from pipeline.progress import Progress, null_progress
from pipeline.types import MotionParams, Rig

if TYPE_CHECKING:  # the renderer is imported only where the guided path renders
    from pipeline.render import Cameras, Material

# Bodies that stand on the ground: their lowest vertex must touch it in grounded frames.
GROUNDED_MORPHOLOGIES = ("biped", "quadruped", "non-living")
# Terms the `no_physics` ablation switches off (the paper's "w/o physics-based regularization").
PHYSICS_TERMS = ("smooth", "rom", "sym", "cyclic", "ground", "contact", "floor")
# L_ground / L_floor on big meshes use at most this many vertices (chosen once, deterministically).
GROUND_VERTEX_BUDGET = 1024
# The floor term shares the ground term's weight (both are the paper's L_env ground part).
FLOOR_WEIGHT_KEY = "ground"
LR_WARMUP = 10
SNAP_CLEARANCE = 1e-6
# Learning-rate multiplier of physics-only refinement (guidance `none`).
REFINE_LR_SCALE = 0.2
LR_FLOOR = 0.1
# Early stopping is only considered after this fraction of the iterations.
MIN_ITERATION_FRACTION = 0.6


@dataclass
class OptimizeResult:
    """motion: the refined dense motion; history: per-iteration loss terms (weighted) and stats."""

    motion: MotionParams
    history: dict[str, list[float]]
    iterations: int
    seconds: float
    notes: list[str] = field(default_factory=list)


def ramp(schedule: dict[str, tuple[float, float]], name: str, u: float) -> float:
    """λ(u) multiplier of one term: linear from ``start`` to ``end`` as u goes 0 → 1 (1 if unset)."""
    start, end = schedule.get(name, (1.0, 1.0))
    return float(start + (end - start) * min(max(u, 0.0), 1.0))


def lr_factor(iteration: int, iterations: int, warmup: int = LR_WARMUP) -> float:
    """Multiplier of the paper's learning rates: a short linear warm-up (Adam's first steps are
    full-size whatever the gradient, which would shake an already good initial motion), then a
    cosine decay to `LR_FLOOR` so the last iterations settle instead of dithering."""
    warm = min(1.0, (iteration + 1) / warmup)
    u = iteration / max(iterations - 1, 1)
    return warm * (LR_FLOOR + (1 - LR_FLOOR) * 0.5 * (1 + math.cos(math.pi * u)))


@per_rig
def ground_vertex_subset(rig: Rig, budget: int = GROUND_VERTEX_BUDGET) -> np.ndarray:
    """Vertex ids that can become the lowest point of the mesh, at most ``budget`` of them.

    Every vertex whose dominant joint moves it rigidly can only be the lowest if it lies on the
    convex hull of its joint's vertex cluster, so hull vertices are kept first; above the budget
    an evenly spaced subset (plus the lowest rest vertices) is kept. Deterministic.
    """
    V = len(rig.mesh.vertices)
    if V <= budget:
        return np.arange(V, dtype=np.int64)
    from scipy.spatial import ConvexHull, QhullError  # noqa: PLC0415

    verts = rig.mesh.vertices.astype(np.float64)
    main = rig.skin_indices[np.arange(V), rig.skin_weights.argmax(1)]
    keep: list[np.ndarray] = []
    for j in np.unique(main):
        ids = np.nonzero(main == j)[0]
        if len(ids) < 8:
            keep.append(ids)
            continue
        try:
            keep.append(ids[ConvexHull(verts[ids]).vertices])
        except QhullError:  # flat or degenerate cluster: all of it
            keep.append(ids)
    cand = np.unique(np.concatenate(keep))
    lowest = np.argsort(verts[:, 1], kind="stable")[: budget // 8]
    if len(cand) > budget - len(lowest):
        cand = cand[np.linspace(0, len(cand) - 1, budget - len(lowest)).round().astype(np.int64)]
    return np.unique(np.concatenate([cand, lowest])).astype(np.int64)


def stands_on_ground(rig: Rig, options: AnimateOptions) -> bool:
    """Whether the body's lowest vertex must touch the floor (not for flying or aquatic bodies);
    the ``morphology`` option overrides the rig's classification."""
    return (options.morphology or rig.morphology) in GROUNDED_MORPHOLOGIES


def _resample_rows(a: np.ndarray, frames: int) -> np.ndarray:
    """Nearest-frame resampling of a (T0, ...) schedule to (frames, ...)."""
    if len(a) == frames or len(a) == 0:
        return a
    idx = np.round(np.linspace(0, len(a) - 1, frames)).astype(np.int64)
    return a[idx]


@dataclass
class _Problem:
    """Everything fixed during one optimisation (built once from the rig and the init)."""

    rt_ground: RigTensors            # rig restricted to the ground-candidate vertices
    rt_full: RigTensors
    rot_basis: torch.Tensor          # (J, N, T) rational basis per joint, frames last (see `_dense_motion`)
    root_basis: torch.Tensor         # (N, T)
    rot_ctrl0: torch.Tensor          # (J, N, 3)
    root_ctrl0: torch.Tensor         # (N, 3)
    phi_init: torch.Tensor           # (T, 3J + 3) the initial motion, dense
    limits: torch.Tensor             # (J,)
    pairs: list[tuple[int, int]]
    feet: list[int]
    contact_h: torch.Tensor | None   # (T, F) planned contacts (both ends of a step planted)
    foot_rest_y: torch.Tensor        # (F,)
    grounded: torch.Tensor           # (T,) bool frames whose lowest vertex must touch y = 0
    cyclic: bool
    height: float


def _bases(init: MotionInit, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Rational basis matrices: dense = basis @ ctrl, exact because weights and knots are fixed."""
    nurbs = init.nurbs
    J, N = nurbs.num_joints, nurbs.num_ctrl
    s = torch.as_tensor(sample_times(frames), dtype=torch.float32)
    eye = torch.eye(N, dtype=torch.float32)
    with torch.no_grad():
        rot_b = evaluate_nurbs(eye.expand(J, N, N), nurbs.rot_weights.float(), nurbs.knots, s, nurbs.degree)
        root_b = evaluate_nurbs(eye, nurbs.root_weights.float(), nurbs.knots, s, nurbs.degree)
    return rot_b.contiguous(), root_b.contiguous()                       # (J, T, N), (T, N)


def _dense_motion(pb: _Problem, rot_ctrl: torch.Tensor, root_ctrl: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Control points (J, N, 3), (N, 3) → dense rot (T, J, 3), root (T, 3), as views of frames-last
    (J, 3, T) and (3, T) products: with only 3 columns a (T, N) × (N, 3) product per joint is several
    times slower on a CPU than its transpose, and frames-last is the layout FK computes in."""
    rot = torch.bmm(rot_ctrl.transpose(1, 2), pb.rot_basis).permute(2, 0, 1)
    root = (root_ctrl.T @ pb.root_basis).T
    return rot, root


def _lowest_per_frame(rt: RigTensors, rot, root, offsets) -> torch.Tensor:
    """(T,) lowest vertex height of every frame (no gradient)."""
    with torch.no_grad():
        verts, _ = rt.pose(rot, root, offsets)
    return verts[..., 1].min(dim=1).values


def _build_problem(rig: Rig, init: MotionInit, options: AnimateOptions) -> _Problem:
    T = options.frames
    rt_full = RigTensors.from_rig(rig)
    sub = torch.from_numpy(ground_vertex_subset(rig))
    rt_ground = RigTensors(rt_full.vertices[sub], rt_full.faces[:0], rt_full.weights[sub],
                           rt_full.rest_offsets, rt_full.inverse_bind, rt_full.parents)
    rot_b, root_b = _bases(init, T)
    nurbs = init.nurbs
    if options.no_motion_init:   # ablation: every frame at the rest pose
        rot_c0 = torch.zeros_like(nurbs.rot_ctrl, dtype=torch.float32)
        root_c0 = torch.zeros_like(nurbs.root_ctrl, dtype=torch.float32)
    else:
        rot_c0 = nurbs.rot_ctrl.detach().float().clone()
        root_c0 = nurbs.root_ctrl.detach().float().clone()
    rot0 = torch.einsum("jtn,jnd->tjd", rot_b, rot_c0)
    root0 = root_b @ root_c0
    height = max(rig.mesh.height, 1e-3)
    skel = rig.skeleton
    feet = [int(j) for j in init.contacts.foot_joints]
    planted = _resample_rows(np.asarray(init.contacts.planted, dtype=bool), T)
    contact_h = None
    if feet and planted.shape == (T, len(feet)) and planted.any():
        both = planted.copy()
        both[1:] &= planted[:-1]
        contact_h = torch.from_numpy(both.astype(np.float32))
    # grounded frames: a planned contact, or the initial motion is at its lowest level there
    low = _lowest_per_frame(rt_full, rot0, root0, torch.zeros(T, skel.num_joints, 3))
    tau = options.optimize.contact_threshold * height
    grounded = (low - low.min()) < tau
    if feet and planted.shape == (T, len(feet)):
        grounded |= torch.from_numpy(planted.any(1))
    if not stands_on_ground(rig, options):
        grounded = torch.zeros(T, dtype=torch.bool)
    return _Problem(
        rt_ground=rt_ground, rt_full=rt_full, rot_basis=rot_b.transpose(1, 2).contiguous(),
        root_basis=root_b.T.contiguous(),
        rot_ctrl0=rot_c0, root_ctrl0=root_c0, phi_init=L.motion_features(rot0, root0).detach(),
        limits=torch.from_numpy(init.rom_limits(skel)), pairs=skel.symmetric_pairs(), feet=feet,
        contact_h=contact_h, foot_rest_y=torch.from_numpy(skel.rest_positions[feet, 1]) if feet else torch.zeros(0),
        grounded=grounded, cyclic=bool(init.cyclic) and not options.no_motion_init, height=height)


def _term_weights(options: AnimateOptions, guided: bool) -> dict[str, float]:
    """Base λ of every term for this run (ablations and the guidance choice applied)."""
    w = options.optimize.weights
    base = {
        "smooth": w.smooth, "rom": w.rom, "sym": w.sym, "cyclic": w.cyclic, "ground": w.ground,
        "floor": getattr(w, FLOOR_WEIGHT_KEY), "contact": w.contact, "offset": w.offset,
        "prior": 0.0 if guided else w.prior, "mosds": w.mosds if guided else 0.0,
    }
    if options.no_physics:
        for k in PHYSICS_TERMS:
            base[k] = 0.0
    return base


def _objective(pb: _Problem, options: AnimateOptions, base: dict[str, float]) -> PhysicsObjective:
    """The physics terms of this run (those with a non-zero base weight), batched."""
    terms = MotionProblem(
        rig=pb.rt_ground, phi_init=pb.phi_init, limits=pb.limits, pairs=pb.pairs, feet=pb.feet,
        contact_h=pb.contact_h, foot_rest_y=pb.foot_rest_y, grounded=pb.grounded, cyclic=pb.cyclic,
        height=pb.height, fps=float(options.fps), contact_threshold=options.optimize.contact_threshold)
    return PhysicsObjective(terms, options.optimize.weights, {k for k, v in base.items() if v})


def guidance_frame_indices(frames: int, count: int) -> torch.Tensor:
    """(min(count, T),) evenly spaced frame indices for the guidance clip."""
    return torch.linspace(0, frames - 1, min(count, frames)).round().long()


@dataclass
class _ClipRenderer:
    """Renders the guidance clip from one camera framed on the initial motion (kept fixed, so the
    guidance sees the character move rather than the camera)."""

    rig: Rig
    rt: RigTensors
    frame_ids: torch.Tensor        # (N,) frames shown to the guidance
    cameras: Cameras
    material: Material
    size: int
    device: torch.device

    @classmethod
    def build(cls, rig: Rig, pb: _Problem, guidance: Guidance, view: str = "three_quarter") -> "_ClipRenderer":
        from pipeline.render import Material, frame_cameras  # noqa: PLC0415 (only the guided path renders)

        frames = pb.phi_init.shape[0]
        J = rig.skeleton.num_joints
        rot0 = pb.phi_init[:, :3 * J].reshape(frames, J, 3)
        with torch.no_grad():
            verts0, _ = pb.rt_full.pose(rot0, pb.phi_init[:, 3 * J:], torch.zeros(frames, J, 3))
        return cls(rig, pb.rt_full, guidance_frame_indices(frames, guidance.num_frames),
                   frame_cameras(verts0, view), Material.from_mesh(rig.mesh, device=guidance.device),
                   guidance.render_size, guidance.device)

    def __call__(self, rot, root, offsets) -> torch.Tensor:
        """Differentiable frames (N, 3, S, S) RGB in [0, 1]."""
        from pipeline.render import render_frames  # noqa: PLC0415

        idx = self.frame_ids
        verts, _ = self.rt.pose(rot[idx], root[idx], offsets[idx])          # (N, V, 3)
        img = render_frames(verts, self.rt.faces, self.cameras, self.size, material=self.material,
                            device=self.device)
        return img[:, 0]


def _ground_snap(pb: _Problem, rot, root, offsets, stand: bool) -> torch.Tensor:
    """Root heights corrected so that no vertex is below y = 0 and, in grounded frames of a
    standing body, the lowest vertex is exactly on it. Returns the new root (T, 3)."""
    # a hair above the floor so float32 rounding cannot leave the lowest vertex below it
    low = _lowest_per_frame(pb.rt_full, rot, root, offsets) - SNAP_CLEARANCE * pb.height
    lift = torch.relu(-low)
    if stand:
        lift = torch.where(pb.grounded, -low, lift)
    out = root.clone()
    out[:, 1] += lift
    return out


def close_loop(x: torch.Tensor) -> torch.Tensor:
    """Make a cyclic curve loop exactly with the smallest smooth change.

    x: (T, D). Subtracts a linear ramp that removes the pose gap Φ_{T−1} − Φ_0, then a half sine
    (zero at both ends) that removes the seam velocity mismatch (Φ_1 − Φ_0) − (Φ_{T−1} − Φ_{T−2}).
    Both are exact on the discrete frames. Returns (T, D).
    """
    T = x.shape[0]
    if T < 4:
        return x
    s = torch.linspace(0, 1, T, dtype=x.dtype)[:, None]
    y = x - (x[-1] - x[0])[None] * s
    dv = (y[1] - y[0]) - (y[-1] - y[-2])
    return y - dv[None] * torch.sin(math.pi * s) / (2 * math.sin(math.pi / (T - 1)))


class _Plateau:
    """Early stop when an exponential moving average of the loss stops improving."""

    def __init__(self, patience: int, tolerance: float, smoothing: float = 0.8):
        self.patience, self.tolerance, self.smoothing = patience, tolerance, smoothing
        self.ema: float | None = None
        self.best = math.inf
        self.stale = 0

    def update(self, loss: float) -> bool:
        self.ema = loss if self.ema is None else self.smoothing * self.ema + (1 - self.smoothing) * loss
        if math.isinf(self.best) or self.ema < self.best - self.tolerance * abs(self.best):
            self.best, self.stale = self.ema, 0
        else:
            self.stale += 1
        return self.stale >= self.patience


def optimize_motion(rig: Rig, init: MotionInit, options: AnimateOptions, progress: Progress = null_progress,
                    prompt: str = "", guidance: Guidance | None = None) -> OptimizeResult:
    """Refine the initial motion (Algorithm 1). Deterministic for a given ``options.seed``.

    guidance: a backend from `pipeline.guidance.registry.make_guidance`; None builds the one
    ``options.guidance.backend`` names. Returns the dense motion, per-iteration loss curves (weighted
    terms, ``total``), the number of iterations run and the wall time. Physics-only runs use one
    intra-op thread (small ops; see `torch_threads`); guided runs keep the caller's setting.
    """
    if guidance is None:
        from pipeline.guidance.registry import make_guidance  # noqa: PLC0415

        guidance = make_guidance(options.guidance.backend, options.guidance)
    if guidance.needs_frames:
        return _optimize(rig, init, options, progress, prompt, guidance)
    with torch_threads(1):
        return _optimize(rig, init, options, progress, prompt, guidance)


def _optimize(rig: Rig, init: MotionInit, options: AnimateOptions, progress: Progress,
              prompt: str, guidance: Guidance) -> OptimizeResult:
    t_start = time.perf_counter()
    guided = guidance.needs_frames
    opt = options.optimize
    torch.manual_seed(options.seed)  # nothing here draws from the global RNG; a safety net for backends
    gen = torch.Generator(device=guidance.device).manual_seed(options.seed)
    pb = _build_problem(rig, init, options)
    T, J = options.frames, rig.skeleton.num_joints
    rot_ctrl = pb.rot_ctrl0.clone().requires_grad_(True)
    root_ctrl = pb.root_ctrl0.clone().requires_grad_(True)
    # δ is stored frames last, (J, 3, T), like the dense rotations (see `_dense_motion`)
    offsets_jdt = torch.zeros(J, 3, T, requires_grad=True)
    offsets = offsets_jdt.permute(2, 0, 1)                                  # (T, J, 3) view
    # Adam steps ~lr whatever the gradient's size: fine against MoSDS's noisy pull, too coarse for
    # polishing an initial motion that is already near its optimum
    lr_scale = 1.0 if guided else REFINE_LR_SCALE
    adam = AdamW([
        {"params": [rot_ctrl], "lr": opt.lr_rot * lr_scale},
        {"params": [root_ctrl], "lr": opt.lr_root * lr_scale},
        {"params": [offsets_jdt], "lr": opt.lr_offset * lr_scale},
    ], weight_decay=opt.weight_decay)
    base = _term_weights(options, guided)
    history: dict[str, list[float]] = {"total": []}
    plateau = _Plateau(opt.plateau_patience, opt.plateau_tolerance)
    render = _ClipRenderer.build(rig, pb, guidance) if guided and base["mosds"] else None
    physics = _objective(pb, options, base)
    iterations = 0
    peak_lr = [g["lr"] for g in adam.param_groups]
    min_iterations = int(MIN_ITERATION_FRACTION * opt.iterations)
    for it in range(opt.iterations):
        u = it / max(opt.iterations - 1, 1)
        for group, lr in zip(adam.param_groups, peak_lr):
            group["lr"] = lr * lr_factor(it, opt.iterations)
        weights = {k: v * ramp(opt.schedule, k, u) for k, v in base.items()}
        rot, root = _dense_motion(pb, rot_ctrl, root_ctrl)                  # (T, J, 3), (T, 3)
        lam = torch.tensor([weights[k] for k in physics.names])
        values = physics(rot, root, offsets)                                # (K,) unweighted
        total = values @ lam
        names, loss_values = list(physics.names), values.detach()
        if render is not None and weights["mosds"]:
            g = guidance(render(rot, root, offsets), prompt, gen, u)
            total = total + weights["mosds"] * g.loss
            names.append("mosds")
            lam = torch.cat([lam, torch.tensor([weights["mosds"]])])
            loss_values = torch.cat([loss_values, g.loss.detach().reshape(1).to(loss_values)])
            for k, value in g.stats.items():
                history.setdefault(f"mosds_{k}", []).append(value)
        total_value = float(total.detach())
        if not math.isfinite(total_value):
            raise SimulationDivergedError(f"optimisation diverged at iteration {it}")
        adam.zero_grad(set_to_none=True)
        if total.requires_grad:
            total.backward()
            adam.step()
        history["total"].append(total_value)
        # terms whose scheduled weight is zero this iteration take no part, as if not evaluated
        live = [i for i, k in enumerate(names) if weights[k]]
        raw, weighted = loss_values.tolist(), (loss_values * lam).tolist()
        # plateau test on the unscheduled objective: λ(u) ramps would otherwise read as progress or regress
        objective = sum(base[names[i]] * raw[i] for i in live)
        for i in live:
            history.setdefault(names[i], []).append(weighted[i])
        iterations = it + 1
        progress(iterations / max(opt.iterations, 1), f"iteration {iterations}/{opt.iterations}")
        if plateau.update(objective) and iterations >= min_iterations:
            break
    with torch.no_grad():
        rot, root = _dense_motion(pb, rot_ctrl, root_ctrl)
        rot, root, delta = rot.contiguous(), root.contiguous(), offsets.detach().contiguous()
        notes = []
        if pb.cyclic and not options.no_physics:
            rot = close_loop(rot.reshape(T, -1)).reshape(T, J, 3)
            root = root.clone()
            root[:, 1:2] = close_loop(root[:, 1:2])
            notes.append("loop seam closed exactly")
        if not options.no_physics:
            root = _ground_snap(pb, rot, root, delta, stand=stands_on_ground(rig, options))
            notes.append("root height snapped to the ground")
    progress(1.0, f"optimised in {iterations} iterations")
    return OptimizeResult(MotionParams(rot.numpy(), root.numpy(), delta.numpy()), history, iterations,
                          time.perf_counter() - t_start, notes)
