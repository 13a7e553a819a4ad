"""Physics-inspired regularisation terms (the paper's section "Physics-Inspired Motion
Regularization" and L_offset of "Secondary Motion Effects").

Every term is a pure function of tensors returning a scalar tensor, differentiable in its motion
arguments. Shapes: T frames, J joints, V vertices, F feet, D parameters per frame. Coordinates are
glTF's: +Y is up, so the paper's vertical z' is our y and its horizontal "xy" is our (x, z).

These are the terms as the paper writes them, one function each. The optimiser evaluates them
together, batched into a few operations (`pipeline.physics.objective`), and
`tests/pipeline/physics/test_objective.py` holds the two equal to 1e-10 in float64: a change to a
term here must be made there too, and that test says when it was not.
"""

from __future__ import annotations

import torch

from pipeline.errors import ShapeError, check_shape

# Below this squared norm the rotation magnitude uses a floor so that d‖r‖/dr is finite at r = 0.
_NORM_EPS_SQ = 1e-12


def safe_norm(x: torch.Tensor) -> torch.Tensor:
    """(..., 3) → (...) Euclidean norm with a finite gradient at the origin."""
    return (x * x).sum(-1).clamp_min(_NORM_EPS_SQ).sqrt()


def motion_features(rot: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """Φ_t: joint rotations and root translation side by side.

    rot: (T, J, 3) axis-angle; root: (T, 3). Returns (T, 3J + 3).
    """
    T = rot.shape[0]
    check_shape("root", root.shape, (T, 3))
    return torch.cat([rot.reshape(T, -1), root], dim=1)


def smooth_loss(phi: torch.Tensor, w_vel: float = 1.0, w_acc: float = 1.0) -> torch.Tensor:
    """L_smooth = λ_vel · mean_t ‖ΔΦ_t‖² + λ_acc · mean_t ‖Δ²Φ_t‖².

    phi: (T, D) with T ≥ 3. ΔΦ_t = Φ_t − Φ_{t−1} (T−1 terms), Δ²Φ_t = ΔΦ_t − ΔΦ_{t−1} (T−2 terms).
    """
    if phi.ndim != 2 or phi.shape[0] < 3:
        raise ShapeError(f"phi: expected (T ≥ 3, D), got {tuple(phi.shape)}")
    vel = phi[1:] - phi[:-1]
    acc = vel[1:] - vel[:-1]
    return w_vel * (vel * vel).sum(1).mean() + w_acc * (acc * acc).sum(1).mean()


def rom_loss(rot: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """L_rom = 1/(TJ) Σ_t Σ_j max(0, ‖R_{t,j}‖ − θ_limit,j)².

    rot: (T, J, 3) axis-angle; limits: (J,) radians (from `Skeleton.rom_limits`).
    """
    T, J = rot.shape[:2]
    check_shape("rot", rot.shape, (T, J, 3))
    check_shape("limits", limits.shape, (J,))
    excess = torch.relu(safe_norm(rot) - limits[None])
    return (excess * excess).mean()


def sym_loss(rot: torch.Tensor, pairs: list[tuple[int, int]]) -> torch.Tensor:
    """L_sym = 1/(T|C|) Σ_t Σ_(l,r) (‖R_{t,l}‖ − ‖R_{t,r}‖)²; zero when there are no pairs.

    rot: (T, J, 3); pairs: (left, right) joint indices (`Skeleton.symmetric_pairs`).
    """
    if not pairs:
        return rot.new_zeros(())
    left = torch.tensor([p[0] for p in pairs], device=rot.device)
    right = torch.tensor([p[1] for p in pairs], device=rot.device)
    diff = safe_norm(rot[:, left]) - safe_norm(rot[:, right])     # (T, |C|)
    return (diff * diff).mean()


def cyclic_loss(phi: torch.Tensor) -> torch.Tensor:
    """L_cyclic = ‖Φ_1 − Φ_T‖² + ‖ΔΦ_1 − ΔΦ_T‖² (1-based frames, as in the paper).

    phi: (T, D) with T ≥ 2; the first velocity is Φ_2 − Φ_1, the last Φ_T − Φ_{T−1}, so a clip
    whose last frame repeats the first and whose seam velocities agree loops seamlessly. Callers
    leave root travel out of ``phi`` (a walk does not return to its start).
    """
    if phi.ndim != 2 or phi.shape[0] < 2:
        raise ShapeError(f"phi: expected (T ≥ 2, D), got {tuple(phi.shape)}")
    pose = phi[0] - phi[-1]
    vel = (phi[1] - phi[0]) - (phi[-1] - phi[-2])
    return (pose * pose).sum() + (vel * vel).sum()


def ground_loss(verts: torch.Tensor, ground: float = 0.0) -> torch.Tensor:
    """L_ground = 1/(TV) Σ_t Σ_i max(0, ground − y_{t,i})².

    verts: (T, V, 3) skinned vertices (or a fixed subset of them).
    """
    check_shape("verts", verts.shape, (None, None, 3))
    depth = torch.relu(ground - verts[..., 1])
    return (depth * depth).mean()


def contact_indicator(foot_pos: torch.Tensor, tau: float) -> torch.Tensor:
    """h_{f,t} = 1[y_{f,t} < τ] as float, without gradient.

    foot_pos: (T, F, 3). Returns (T, F).
    """
    return (foot_pos[..., 1].detach() < tau).to(foot_pos.dtype)


def contact_loss(foot_pos: torch.Tensor, h: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """L_contact = Σ_t h_{f,t} ‖vel^{xz}_{f,t}‖² / (Σ_t h_{f,t} + ε), pooled over all feet.

    foot_pos: (T, F, 3) foot joint positions; h: (T, F) contact indicator in [0, 1] (from
    `contact_indicator` or a planned contact schedule). vel_{f,t} = p_{f,t} − p_{f,t−1}, so only
    frames t ≥ 2 (1-based) carry a velocity.
    """
    T, F = foot_pos.shape[:2]
    check_shape("foot_pos", foot_pos.shape, (T, F, 3))
    check_shape("h", h.shape, (T, F))
    vel = foot_pos[1:] - foot_pos[:-1]                            # (T−1, F, 3)
    speed_sq = vel[..., 0] ** 2 + vel[..., 2] ** 2                # horizontal plane is x–z
    hh = h[1:].to(foot_pos.dtype)
    return (hh * speed_sq).sum() / (hh.sum() + eps)


def offset_loss(offsets: torch.Tensor, w_temporal: float = 1.0) -> torch.Tensor:
    """L_offset = 1/T Σ_t ‖δ_t‖² + λ_δ · 1/(T−1) Σ_t ‖δ_t − δ_{t−1}‖².

    offsets: (T, J, 3) local offsets δ; ‖δ_t‖ is the norm over all joints of frame t.
    """
    T = offsets.shape[0]
    check_shape("offsets", offsets.shape, (T, None, 3))
    flat = offsets.reshape(T, -1)
    mag = (flat * flat).sum(1).mean()
    if T < 2:
        return mag
    d = flat[1:] - flat[:-1]
    return mag + w_temporal * (d * d).sum(1).mean()


def prior_loss(phi: torch.Tensor, phi_init: torch.Tensor) -> torch.Tensor:
    """Mean squared distance to the initial motion: 1/T Σ_t ‖Φ_t − Φ⁰_t‖².

    phi, phi_init: (T, D). Keeps physics-only refinement from flattening the procedural motion.
    """
    check_shape("phi_init", phi_init.shape, tuple(phi.shape))
    d = phi - phi_init.detach()
    return (d * d).sum(1).mean()


def floor_loss(verts: torch.Tensor, grounded: torch.Tensor, ground: float = 0.0) -> torch.Tensor:
    """Lowest vertex on the ground in grounded frames: Σ_t g_t (min_i y_{t,i} − ground)² / Σ_t g_t.

    verts: (T, V, 3); grounded: (T,) bool or {0, 1}. Frames that are not grounded (the flight phase
    of a jump) are free; `ground_loss` keeps them above the floor. Zero when no frame is grounded.
    """
    T = verts.shape[0]
    check_shape("grounded", grounded.shape, (T,))
    g = grounded.to(verts.dtype)
    lowest = verts[..., 1].min(dim=1).values - ground               # (T,)
    return (g * lowest * lowest).sum() / g.sum().clamp_min(1.0)
