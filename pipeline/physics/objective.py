"""The optimiser's physics-inspired terms evaluated together, in a few batched tensor operations.

The same quantities as the functions of `pipeline.physics.losses`, combined the way
`pipeline.optimize` weighs them, but computed for one fixed problem with its constants prepared
once: the optimisation loop evaluates them a hundred times on small tensors, where the cost is the
number of operations (forward and backward), not their size.

Every quadratic term of the dense motion (prior, offset, smooth, cyclic) is a weighted sum of
squares of the same few linear maps of one feature matrix X_t = [r_t | root_t | δ_t] (stored
frames last): the motion itself, its first and second finite differences and the two seam
columns. They are stacked into one residual matrix, and every term is one row of a single
matrix-vector product with weights that carry the means, the λ inside a term and the
character-height scaling.

Shapes: T frames, J joints, D = 6J + 3 feature columns, V ground vertices, F feet, K terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from pipeline.config import LossWeights
from pipeline.kinematics import RigTensors, blend_heights, forward_kinematics, skinning_matrix
from pipeline.physics.losses import safe_norm

# Extra stiffness of the horizontal root path against acceleration: fixing skating by making the
# root stop and start trades one artefact for another (jitter of every joint).
TRAVEL_SMOOTHING = 4.0
# The ε of `losses.contact_loss`.
CONTACT_EPS = 1e-6
# Residual row groups of the quadratic block, in stacking order.
_GROUPS = ("pose", "vel", "acc", "seam")
QUADRATIC_TERMS = ("smooth", "cyclic", "offset", "prior")


@dataclass(frozen=True)
class MotionProblem:
    """What the terms need of one optimisation (fixed while it runs).

    rig: the rig restricted to the ground-candidate vertices; phi_init: (T, 3J + 3) the initial
    motion [r | root]; limits: (J,) rom limits; pairs: symmetric (left, right) joints; feet: foot
    joints; contact_h: (T, F) planned contacts or None (then detected from the foot heights);
    foot_rest_y: (F,) rest heights of the feet; grounded: (T,) bool frames whose lowest vertex must
    touch the ground; height: character height (length terms are in heights).
    """

    rig: RigTensors
    phi_init: torch.Tensor
    limits: torch.Tensor
    pairs: list[tuple[int, int]]
    feet: list[int]
    contact_h: torch.Tensor | None
    foot_rest_y: torch.Tensor
    grounded: torch.Tensor
    cyclic: bool
    height: float
    fps: float
    contact_threshold: float


def term_names(pb: MotionProblem, active: set[str]) -> tuple[str, ...]:
    """The terms evaluated, in output order: the active ones the problem has data for."""
    present = {
        "sym": bool(pb.pairs), "cyclic": pb.cyclic, "floor": bool(pb.grounded.any()), "contact": bool(pb.feet),
    }
    order = QUADRATIC_TERMS + ("rom", "sym", "ground", "floor", "contact")
    return tuple(k for k in order if k in active and present.get(k, True))


def _column_masks(J: int) -> dict[str, torch.Tensor]:
    """(D,) 0/1 masks of the feature columns [r (3J) | root (3) | δ (3J)]."""
    def mask(rot: bool, root: tuple[int, ...], offsets: bool) -> torch.Tensor:
        m = torch.zeros(6 * J + 3, dtype=torch.float64)
        m[:3 * J] = float(rot)
        for c in root:
            m[3 * J + c] = 1.0
        m[3 * J + 3:] = float(offsets)
        return m
    return {"rot": mask(True, (), False), "root": mask(False, (0, 1, 2), False), "root_y": mask(False, (1,), False),
            "travel": mask(False, (0, 2), False), "offsets": mask(False, (), True)}


def _quadratic_weights(names: tuple[str, ...], J: int, T: int, h: float, w: LossWeights) -> torch.Tensor:
    """(K_q, D·R) weights of the squared residuals (D, R), R = 3T − 1 (pose, vel, acc, seam).

    Lengths enter as metres in X, so their columns carry 1/h² (a term of lengths in heights).
    Smoothness: rotations and root height take velocity and acceleration penalties; the horizontal
    root path only the acceleration one (steady travel is not jitter) and √J-fold, because a root
    that stops and starts shakes every joint at once.
    """
    m = _column_masks(J)
    pose_cols = m["rot"] + m["root_y"] / h**2                      # Φ of smooth and cyclic
    travel = (TRAVEL_SMOOTHING * math.sqrt(J) / h) ** 2 * m["travel"]
    per_group = {                                                  # term → group → (D,) weights
        "smooth": {"vel": w.vel / (T - 1) * pose_cols, "acc": w.acc / (T - 2) * (pose_cols + travel)},
        "cyclic": {"seam": pose_cols},
        "offset": {"pose": m["offsets"] / (h**2 * T), "vel": w.offset_temporal * m["offsets"] / (h**2 * (T - 1))},
        "prior": {"pose": (m["rot"] + m["root"] / h**2) / T},
    }
    rows = {"pose": T, "vel": T - 1, "acc": T - 2, "seam": 2}
    quad = [k for k in names if k in QUADRATIC_TERMS]
    W = torch.zeros(len(quad), 6 * J + 3, sum(rows.values()), dtype=torch.float64)
    for i, k in enumerate(quad):
        start = 0
        for g in _GROUPS:
            if g in per_group[k]:
                W[i, :, start:start + rows[g]] = per_group[k][g][:, None]
            start += rows[g]
    return W.reshape(len(quad), W.shape[1] * W.shape[2])


def _seam_columns(T: int) -> torch.Tensor:
    """(T, 2): X_0 − X_{T−1} and the seam velocity mismatch (X_1 − X_0) − (X_{T−1} − X_{T−2})."""
    C = torch.zeros(T, 2, dtype=torch.float64)
    C[0, 0], C[T - 1, 0] = 1.0, -1.0
    C[1, 1], C[0, 1], C[T - 1, 1], C[T - 2, 1] = 1.0, -1.0, -1.0, 1.0
    return C


class PhysicsObjective:
    """Callable (rot (T, J, 3), root (T, 3), offsets (T, J, 3)) → (K,) unweighted terms, in the
    order of ``names``; term for term what `pipeline.optimize` defines with `pipeline.physics.losses`."""

    def __init__(self, pb: MotionProblem, weights: LossWeights, active: set[str]):
        self.pb = pb
        self.names = term_names(pb, active)
        T, J = pb.phi_init.shape[0], len(pb.rig.parents)
        h, dtype = pb.height, pb.phi_init.dtype
        self._quad_weights = _quadratic_weights(self.names, J, T, h, weights).to(dtype)
        self._target = torch.cat([pb.phi_init, pb.phi_init.new_zeros(T, 3 * J)], 1).T.contiguous()  # (D, T)
        self._seam = _seam_columns(T).to(dtype)
        sym = torch.zeros(J, max(len(pb.pairs), 1), dtype=dtype)                 # (J, |C|) left − right
        for c, (left, right) in enumerate(pb.pairs):
            sym[left, c] += 1.0
            sym[right, c] -= 1.0
        self._sym = sym
        rig = pb.rig                                                             # heights in heights:
        self._ground_skin = skinning_matrix(rig.vertices, rig.weights / h, rig.inverse_bind)
        g = pb.grounded.to(dtype)
        self._floor_weights = g / g.sum().clamp_min(1.0)                          # (T,)
        self._feet = torch.tensor(pb.feet, dtype=torch.int64)
        self._contact_weights = None if pb.contact_h is None else self._contact_row_weights(pb.contact_h)

    def _contact_row_weights(self, h: torch.Tensor) -> torch.Tensor:
        """(T − 1, F, 1) weights of the squared foot displacements: h_t (fps/H)² / (Σ h + ε), so
        that velocities are in heights per second and the weight does not depend on the frame rate."""
        hh = h[1:].to(self.pb.phi_init.dtype)
        scale = (self.pb.fps / self.pb.height) ** 2 / (hh.sum() + CONTACT_EPS)
        return (hh * scale)[..., None]

    def __call__(self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        T, J = rot.shape[:2]
        terms: list[torch.Tensor] = [rot.new_zeros(0)]
        if self._quad_weights.shape[0]:     # frames last (views when the motion is stored so)
            terms.append(self._quadratic(rot.permute(1, 2, 0).reshape(3 * J, T), root.T,
                                         offsets.permute(1, 2, 0).reshape(3 * J, T)))
        if "rom" in self.names or "sym" in self.names:
            norms = safe_norm(rot)                                               # (T, J)
        if "rom" in self.names:
            excess = torch.relu(norms - self.pb.limits)
            terms.append((excess * excess).mean()[None])
        if "sym" in self.names:
            diff = norms @ self._sym
            terms.append((diff * diff).mean()[None])
        if {"ground", "floor", "contact"} & set(self.names):
            terms.extend(self._pose_terms(rot, root, offsets))
        return torch.cat(terms)

    def _quadratic(self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        """(K_q,) smooth, cyclic, offset, prior (those active) from rot (3J, T), root (3, T), δ (3J, T)."""
        X = torch.cat([rot, root, offsets])                                      # (D, T)
        vel = X[:, 1:] - X[:, :-1]
        acc = vel[:, 1:] - vel[:, :-1]
        E = torch.cat([X - self._target, vel, acc, X @ self._seam], 1)          # (D, 3T − 1)
        return self._quad_weights @ (E * E).reshape(-1)

    def _pose_terms(self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor) -> list[torch.Tensor]:
        """ground, floor, contact (those active), each (1,), from one FK and a heights-only skinning."""
        pb = self.pb
        G = forward_kinematics(rot, root, offsets, pb.rig.rest_offsets, pb.rig.parents)   # (T, J, 4, 4)
        out = []
        if "ground" in self.names or "floor" in self.names:
            y = blend_heights(self._ground_skin, G)                              # (T, V) in heights
            if "ground" in self.names:
                below = y.clamp(max=0.0)
                out.append((below * below).mean()[None])
            if "floor" in self.names:
                lowest = y.min(dim=1).values                                     # (T,)
                out.append(((lowest * lowest) @ self._floor_weights)[None])
        if "contact" in self.names:
            feet = G[:, self._feet]                                              # (T, F, 4, 4)
            weights = self._contact_weights
            if weights is None:
                weights = self._contact_row_weights(self._detected_contacts(feet))
            xz = feet[:, :, 0:3:2, 3]                                            # (T, F, 2)
            step = xz[1:] - xz[:-1]
            out.append((step * step * weights).sum()[None])
        return out

    def _detected_contacts(self, feet: torch.Tensor) -> torch.Tensor:
        """(T, F) 1 where a foot (T, F, 4, 4) is within τ (in heights) of its rest height (no gradient)."""
        with torch.no_grad():
            y = feet[:, :, 1, 3] / self.pb.height - self.pb.foot_rest_y / self.pb.height
        return (y < self.pb.contact_threshold).to(y.dtype)
