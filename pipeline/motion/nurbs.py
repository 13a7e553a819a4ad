"""Cubic NURBS curves in torch (the paper's eq. for R_j(s)) and their least-squares fit.

    C(s) = Σ_k B_{k,d}(s) w_k c_k / Σ_k B_{k,d}(s) w_k

B_{k,d} are the B-spline basis functions of degree d on a clamped knot vector, evaluated with the
Cox–de Boor recursion. Evaluation is differentiable with respect to control points and weights
(the basis depends only on the knots and the sample times, which are never optimized).
Shapes: N control points, D dimensions, T samples; ``...`` is any batch (joints, usually).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from pipeline.errors import ShapeError


def clamped_uniform_knots(num_ctrl: int, degree: int = 3) -> np.ndarray:
    """(N + degree + 1,) float64 clamped knot vector on [0, 1] with uniform interior spacing."""
    if num_ctrl <= degree:
        raise ShapeError(f"a degree-{degree} curve needs more than {degree} control points, got {num_ctrl}")
    interior = np.linspace(0.0, 1.0, num_ctrl - degree + 1)
    return np.concatenate([np.zeros(degree), interior, np.ones(degree)])


def sample_times(frames: int) -> np.ndarray:
    """(T,) normalised frame times s_t = t / (T − 1)."""
    if frames < 2:
        raise ShapeError(f"need at least 2 frames, got {frames}")
    return np.arange(frames, dtype=np.float64) / (frames - 1)


def bspline_basis(knots: torch.Tensor, s: torch.Tensor, degree: int = 3) -> torch.Tensor:
    """Cox–de Boor basis matrix.

    knots: (N + degree + 1,) non-decreasing; s: (T,) in [knots[0], knots[-1]].
    Returns (T, N) with rows summing to 1 (partition of unity).
    """
    n_ctrl = knots.shape[0] - degree - 1
    if n_ctrl <= degree:
        raise ShapeError(f"knots: {knots.shape[0]} knots leave {n_ctrl} control points for degree {degree}")
    u = knots.to(s.dtype)
    s = s.clamp(u[0], u[-1])
    # Degree 0: indicator of [u_i, u_{i+1}); the end point s = u_last belongs to the last
    # non-empty span, otherwise the clamped curve would evaluate to 0/0 at s = 1.
    left, right = u[:-1], u[1:]
    B = ((s[:, None] >= left) & (s[:, None] < right)).to(s.dtype)             # (T, n_knots-1)
    last_span = int(torch.nonzero(right > left).max())
    at_end = s >= u[-1]
    B[at_end] = 0.0
    B[at_end, last_span] = 1.0
    for p in range(1, degree + 1):
        n = B.shape[1] - 1
        d1 = u[p:p + n] - u[:n]                      # u_{i+p} − u_i
        d2 = u[p + 1:p + 1 + n] - u[1:1 + n]         # u_{i+p+1} − u_{i+1}
        a = torch.where(d1 > 0, (s[:, None] - u[:n]) / torch.where(d1 > 0, d1, 1.0), 0.0)
        b = torch.where(d2 > 0, (u[p + 1:p + 1 + n] - s[:, None]) / torch.where(d2 > 0, d2, 1.0), 0.0)
        B = a * B[:, :n] + b * B[:, 1:n + 1]
    return B                                          # (T, N)


def evaluate_nurbs(ctrl: torch.Tensor, weights: torch.Tensor, knots, s, degree: int = 3) -> torch.Tensor:
    """Rational B-spline curves.

    ctrl: (..., N, D) control points; weights: (..., N) > 0; knots: (N + degree + 1,);
    s: (T,) sample parameters in [0, 1]. Returns (..., T, D), differentiable w.r.t. ctrl and weights.
    """
    knots = torch.as_tensor(knots, dtype=ctrl.dtype, device=ctrl.device)
    s = torch.as_tensor(s, dtype=ctrl.dtype, device=ctrl.device)
    N = ctrl.shape[-2]
    if knots.shape != (N + degree + 1,):
        raise ShapeError(f"knots: expected ({N + degree + 1},) for {N} control points, got {tuple(knots.shape)}")
    if weights.shape != ctrl.shape[:-1]:
        raise ShapeError(f"weights: expected {tuple(ctrl.shape[:-1])}, got {tuple(weights.shape)}")
    if s.ndim != 1:
        raise ShapeError(f"s: expected (T,), got {tuple(s.shape)}")
    B = bspline_basis(knots, s, degree)                                 # (T, N)
    Bw = B * weights[..., None, :]                                      # (..., T, N)
    numer = Bw @ ctrl                                                   # (..., T, D)
    denom = Bw.sum(-1, keepdim=True)                                    # (..., T, 1)
    return numer / denom


def rational_basis(weights: np.ndarray, knots: np.ndarray, s: np.ndarray, degree: int = 3) -> np.ndarray:
    """(M, N) weights → (M, T, N) float64 rational basis R_k(s) = B_k w_k / Σ B w (rows sum to 1)."""
    B = bspline_basis(torch.as_tensor(knots, dtype=torch.float64),
                      torch.as_tensor(s, dtype=torch.float64), degree).numpy()
    Bw = B[None] * np.asarray(weights, dtype=np.float64)[:, None, :]
    return Bw / Bw.sum(-1, keepdims=True)


def normal_equations(R: np.ndarray, sw: np.ndarray, values: np.ndarray, degree: int = 3
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares normal equations H = Σ_t w_t R_t R_tᵀ, g = Σ_t w_t R_t v_tᵀ.

    R: (M, T, N) basis, nonzero on at most ``degree`` + 1 consecutive columns per row (a
    sample lies in one knot span); sw: (M, T); values: (M, T, D) → H (M, N, N), g (M, N, D).
    Only those columns are visited: O(M·T·(degree+1)²) instead of O(M·T·N²), which matters
    because N grows with T (control points per cycle, cycles per clip).
    """
    M, T, N = R.shape
    k = degree + 1
    first = np.minimum(np.argmax(R[0] > 0, axis=1), N - k)             # (T,) span start
    cols = first[:, None] + np.arange(k)                                # (T, k)
    Rl = np.take_along_axis(R, np.broadcast_to(cols, (M, T, k)), axis=2) * sw[..., None]  # (M, T, k)
    Rr = np.take_along_axis(R, np.broadcast_to(cols, (M, T, k)), axis=2)
    H = np.zeros((M, N * N))
    flat = (cols[:, :, None] * N + cols[:, None, :]).reshape(-1)        # (T·k·k,)
    # numpy's stubs reject a tuple index in ufunc.at, which numpy itself accepts.
    np.add.at(H, (slice(None), flat), (Rl[..., :, None] * Rr[..., None, :]).reshape(M, -1))  # type: ignore[arg-type]
    g = np.zeros((M, N, values.shape[2]))
    np.add.at(g, (slice(None), cols.reshape(-1)),  # type: ignore[arg-type]
              (Rl[..., None] * values[:, :, None, :]).reshape(M, T * k, -1))
    return H.reshape(M, N, N), g


def fit_nurbs(values: np.ndarray, weights: np.ndarray, knots: np.ndarray,
              constraints: Sequence[tuple[np.ndarray, np.ndarray | float]] | None = None,
              smoothing: float = 1e-6, degree: int = 3, sample_weights: np.ndarray | None = None
              ) -> np.ndarray:
    """Least-squares control points of M rational curves sampled at the frames.

    values: (M, T, D) dense trajectories at s_t = t/(T−1); weights: (M, N) rational weights;
    knots: (N + degree + 1,); constraints: list of (a (T,), r (M, D) or broadcastable to it): exact linear conditions
    Σ_t a_t C(s_t) = r on the evaluated frames (e.g. loop seams), solved through the KKT system.
    ``smoothing`` is a small penalty on second differences of the control points that keeps the
    system well conditioned when a span holds few samples. ``sample_weights`` (M, T) ≥ 0 weight
    the squared error per frame (e.g. accuracy where a foot is planted). Returns (M, N, D) float64.
    """
    values = np.asarray(values, dtype=np.float64)
    M, T, D = values.shape
    N = weights.shape[1]
    R = rational_basis(weights, knots, sample_times(T), degree)         # (M, T, N)
    D2 = np.diff(np.eye(N), 2, axis=0)                                  # (N-2, N)
    sw = np.ones((M, T)) if sample_weights is None else np.asarray(sample_weights, np.float64)
    H, g = normal_equations(R, sw, values, degree)
    H += smoothing * sw.sum(1)[:, None, None] * (D2.T @ D2)[None]
    constraints = constraints or []
    C = len(constraints)
    if C == 0:
        return np.linalg.solve(H, g)
    A = np.stack([np.einsum("t,mtn->mn", np.asarray(a, np.float64), R) for a, _ in constraints], 1)  # (M, C, N)
    r = np.stack([np.broadcast_to(np.asarray(rr, np.float64), (M, D)) for _, rr in constraints], 1)  # (M, C, D)
    K = np.zeros((M, N + C, N + C))
    K[:, :N, :N] = H
    K[:, :N, N:] = A.transpose(0, 2, 1)
    K[:, N:, :N] = A
    rhs = np.concatenate([g, r], 1)
    return np.linalg.solve(K, rhs)[:, :N]


def seam_rows(frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame-weight rows (T,) of the two loop conditions: Φ_{T−1} − Φ_0 and the velocity mismatch
    (Φ_1 − Φ_0) − (Φ_{T−1} − Φ_{T−2})."""
    pose = np.zeros(frames); pose[-1], pose[0] = 1.0, -1.0
    vel = np.zeros(frames); vel[1] += 1; vel[0] -= 1; vel[-1] -= 1; vel[-2] += 1
    return pose, vel
