"""Z-buffer rasterization of triangle batches, vectorised with torch ops (no per-pixel Python).

Visibility is discrete and carries no gradient; the differentiable part (barycentrics, shading,
soft silhouettes) is recomputed from the projected vertices afterwards (`pipeline.render.shading`).

How it stays fast and bounded: each triangle is cut into pixel rows, each row's exact covered
span is computed from the three edge lines, and only covered pixels become fragments (no F×H×W
tensor, no bounding-box waste). Fragments are processed in chunks of at most ``max_fragments``;
the nearest fragment per pixel wins through one ``scatter_reduce(amax)`` on a packed int64 key
(float bits of 1/w in the high word, face index in the low word).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

# Edge k of a triangle joins corners EDGE_A[k] → EDGE_B[k]; edge k is opposite corner k.
EDGE_A = (1, 2, 0)
EDGE_B = (2, 0, 1)


@dataclass
class Raster:
    """Result of `rasterize`.

    face: (B, H, W) int64 visible face per pixel, −1 for background;
    inv_depth: (B, H, W) float32 1/w of the visible surface (0 for background).
    """

    face: torch.Tensor
    inv_depth: torch.Tensor

    @property
    def covered(self) -> torch.Tensor:
        """(B, H, W) bool."""
        return self.face >= 0


def signed_area2(tri: torch.Tensor) -> torch.Tensor:
    """Twice the signed screen area. tri: (..., 3, ≥2) pixel coords → (...). With y pointing down,
    a face that is counter-clockwise as seen by the camera (a front face) has negative area."""
    x, y = tri[..., 0], tri[..., 1]
    return (x[..., 1] - x[..., 0]) * (y[..., 2] - y[..., 0]) - (x[..., 2] - x[..., 0]) * (y[..., 1] - y[..., 0])


def rasterize(screen: torch.Tensor, faces: torch.Tensor, height: int, width: int, *,
              cull_backfaces: bool = False, near: float = 1e-4,
              max_fragments: int = 1 << 22) -> Raster:
    """Nearest visible face per pixel centre.

    screen: (B, V, 3) pixel x, pixel y, view depth w (from `camera.project`); faces: (F, 3)
    int64, counter-clockwise = front. Faces with a vertex behind ``near`` are dropped (auto-framed
    cameras never need clipping). Returns `Raster` with (B, H, W) buffers. No gradients.
    """
    with torch.no_grad():
        return _rasterize(screen.detach(), faces, height, width, cull_backfaces, near, max_fragments)


def _rasterize(screen, faces, H, W, cull, near, max_fragments) -> Raster:
    dev = screen.device
    B, F = screen.shape[0], faces.shape[0]
    tri = screen[:, faces]                                             # (B, F, 3, 3)
    x, y, w = tri[..., 0], tri[..., 1], tri[..., 2]
    area2 = signed_area2(tri)
    ok = (w > near).all(-1) & (area2.abs() > 1e-10)
    if cull:
        ok &= area2 < 0
    ok &= (x.amax(-1) >= 0) & (x.amin(-1) <= W) & (y.amax(-1) >= 0) & (y.amin(-1) <= H)
    row0 = torch.ceil(y.amin(-1) - 0.5).clamp(0, H)
    row1 = (torch.floor(y.amax(-1) - 0.5) + 1).clamp(0, H)
    nrows = torch.where(ok, (row1 - row0).clamp(min=0), torch.zeros_like(row0)).long()
    b_idx, f_idx = torch.nonzero(nrows > 0, as_tuple=True)
    zbuf = torch.full((B * H * W,), -1, dtype=torch.int64, device=dev)
    if b_idx.numel():
        _scan(zbuf, screen, faces, b_idx, f_idx, tri[b_idx, f_idx], area2[b_idx, f_idx],
              row0[b_idx, f_idx].long(), nrows[b_idx, f_idx], H, W, max_fragments)
    hit = zbuf >= 0
    face = torch.where(hit, zbuf & 0xFFFFFFFF, torch.full_like(zbuf, -1)).view(B, H, W)
    inv = torch.where(hit, (zbuf >> 32).to(torch.int32), torch.zeros_like(zbuf, dtype=torch.int32))
    return Raster(face, inv.view(torch.float32).view(B, H, W))


def _scan(zbuf, screen, faces, b_idx, f_idx, tri, area2, row0, nrows, H, W, max_fragments):
    """Rows → exact spans → fragments → z-test, for the N triangles that touch the screen."""
    dev = screen.device
    N = tri.shape[0]
    R = int(nrows.sum())
    row_tri = torch.repeat_interleave(torch.arange(N, device=dev), nrows)
    start = torch.cumsum(nrows, 0) - nrows
    row_y = row0[row_tri] + (torch.arange(R, device=dev) - start[row_tri])
    yc = row_y.to(tri.dtype) + 0.5
    x_lo, x_hi = _row_spans(tri, area2, faces[f_idx], row_tri, yc, W)
    col0 = torch.ceil(x_lo - 0.5).long()
    col1 = torch.ceil(x_hi - 0.5).long()
    count = (col1 - col0).clamp(min=0)
    # 1/w is affine in screen space: 1/w = a·x + b·y + c per triangle.
    a, bb, c = _plane(tri[..., 0], tri[..., 1], 1.0 / tri[..., 2], area2)
    row_a = a[row_tri]
    row_c = bb[row_tri] * yc + c[row_tri]
    row_pix = (b_idx[row_tri] * H + row_y) * W
    row_face = f_idx[row_tri]
    # Chunk rows so that each chunk expands to at most max_fragments fragments.
    ends = torch.cumsum(count, 0)
    total = int(ends[-1]) if R else 0
    bounds = torch.searchsorted(ends, torch.arange(max_fragments, total + max_fragments, max_fragments,
                                                   device=dev), right=True).tolist()
    lo = 0
    for hi in bounds:
        hi = max(min(hi, R), lo + 1)
        if lo >= R:
            break
        _fragments(zbuf, col0[lo:hi], count[lo:hi], row_a[lo:hi], row_c[lo:hi], row_pix[lo:hi],
                   row_face[lo:hi])
        lo = hi


def _row_spans(tri, area2, vid, row_tri, yc, W):
    """Covered x-interval [x_lo, x_hi) of each row at height yc. All (R,) tensors.

    Each edge's crossing x is computed from its endpoints in vertex-index order, so two triangles
    sharing an edge compute bit-identical crossings: one uses it as a lower bound, the other as
    an upper bound, and no pixel falls in a crack between them.
    """
    x_lo = torch.zeros_like(yc)
    x_hi = torch.full_like(yc, float(W))
    empty = torch.zeros_like(yc, dtype=torch.bool)
    s = -torch.sign(area2)[row_tri]                   # inside ⇔ s·E ≥ 0 (E(opposite corner) = −area2)
    for k in range(3):
        ia, ib = EDGE_A[k], EDGE_B[k]
        swap = (vid[:, ia] > vid[:, ib])[row_tri]
        pa, pb = tri[row_tri, ia, :2], tri[row_tri, ib, :2]
        p0 = torch.where(swap[:, None], pb, pa)
        p1 = torch.where(swap[:, None], pa, pb)
        dy = p1[:, 1] - p0[:, 1]
        flat = dy == 0
        t = (yc - p0[:, 1]) / torch.where(flat, torch.ones_like(dy), dy)
        xc = p0[:, 0] + t * (p1[:, 0] - p0[:, 0])
        # Inside ⇔ s·E(x) ≥ 0 with E(x) = (x − xa)(yb − ya) − (y − ya)(xb − xa) on the a→b edge,
        # whose slope in x is s·(yb − ya).
        slope = s * (pb[:, 1] - pa[:, 1])
        x_lo = torch.where(slope > 0, torch.maximum(x_lo, xc), x_lo)
        x_hi = torch.where(slope < 0, torch.minimum(x_hi, xc), x_hi)
        side = s * (-(yc - pa[:, 1]) * (pb[:, 0] - pa[:, 0]))
        empty |= flat & (side < 0)
    x_hi = torch.where(empty, x_lo, x_hi)
    return x_lo, x_hi


def _plane(x, y, z, area2):
    """Coefficients of the affine z = a·x + b·y + c through three points. (N, 3) → 3 × (N,)."""
    a = ((z[:, 1] - z[:, 0]) * (y[:, 2] - y[:, 0]) - (z[:, 2] - z[:, 0]) * (y[:, 1] - y[:, 0])) / area2
    b = ((x[:, 1] - x[:, 0]) * (z[:, 2] - z[:, 0]) - (x[:, 2] - x[:, 0]) * (z[:, 1] - z[:, 0])) / area2
    c = z[:, 0] - a * x[:, 0] - b * y[:, 0]
    return a, b, c


def _fragments(zbuf, col0, count, row_a, row_c, row_pix, row_face):
    """Expand rows into fragments and keep the nearest per pixel (largest 1/w)."""
    n = int(count.sum())
    if n == 0:
        return
    dev = zbuf.device
    frag_row = torch.repeat_interleave(torch.arange(len(count), device=dev), count)
    # x = col0 + (index within the row) = fragment index − (row start − col0)
    shift = (torch.cumsum(count, 0) - count) - col0
    xcol = torch.arange(n, device=dev) - shift[frag_row]
    inv = row_a[frag_row] * (xcol.to(row_a.dtype) + 0.5) + row_c[frag_row]
    inv = inv.float().clamp(min=1e-30)
    key = (inv.view(torch.int32).long() << 32) | row_face[frag_row]
    zbuf.scatter_reduce_(0, row_pix[frag_row] + xcol, key, reduce="amax")
