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
    B = screen.shape[0]
    pix, face, inv = rasterize_compact(screen, faces, height, width, cull_backfaces=cull_backfaces,
                                       near=near, max_fragments=max_fragments)
    face_buf = torch.full((B * height * width,), -1, dtype=torch.int64, device=screen.device)
    inv_buf = torch.zeros(B * height * width, dtype=torch.float32, device=screen.device)
    face_buf[pix] = face
    inv_buf[pix] = inv
    return Raster(face_buf.view(B, height, width), inv_buf.view(B, height, width))


def rasterize_compact(screen: torch.Tensor, faces: torch.Tensor, height: int, width: int, *,
                      cull_backfaces: bool = False, near: float = 1e-4,
                      max_fragments: int = 1 << 22) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`rasterize` for covered pixels only: (flat pixel index b·H·W + y·W + x (N,) increasing,
    face (N,), 1/w (N,) float32). Avoids full-image passes when most pixels are background."""
    with torch.no_grad():
        zbuf = _zbuffer(screen.detach(), faces, height, width, cull_backfaces, near, max_fragments)
        pix = torch.nonzero(zbuf >= 0).squeeze(1)
        key = zbuf[pix]
        inv = (key >> 32).to(torch.int32).view(torch.float32)
        return pix, key & 0xFFFFFFFF, inv


def _zbuffer(screen, faces, H, W, cull, near, max_fragments) -> torch.Tensor:
    """(B·H·W,) int64 packed nearest-fragment keys, −1 where nothing was drawn."""
    dev = screen.device
    B = screen.shape[0]
    tri = screen[:, faces]                                             # (B, F, 3, 3)
    x, y, w = tri[..., 0], tri[..., 1], tri[..., 2]
    area2 = signed_area2(tri)
    ok = (w > near).all(-1) & (area2.abs() > 1e-10)
    if cull:
        ok &= area2 < 0
    ymin, ymax = y.amin(-1), y.amax(-1)
    ok &= (x.amax(-1) >= 0) & (x.amin(-1) <= W) & (ymax >= 0) & (ymin <= H)
    row0 = torch.ceil(ymin - 0.5).clamp(0, H)
    row1 = (torch.floor(ymax - 0.5) + 1).clamp(0, H)
    ok &= row1 > row0
    b_idx, f_idx = torch.nonzero(ok, as_tuple=True)
    zbuf = torch.full((B * H * W,), -1, dtype=torch.int64, device=dev)
    if b_idx.numel():
        _scan(zbuf, tri[b_idx, f_idx], area2[b_idx, f_idx], faces[f_idx], b_idx, f_idx,
              row0[b_idx, f_idx].long(), (row1 - row0)[b_idx, f_idx].long(), H, W, max_fragments)
    return zbuf


def _scan(zbuf, tri, area2, vid, b_idx, f_idx, row0, nrows, H, W, max_fragments):
    """Rows → exact spans → fragments → z-test, for the N triangles that touch the screen."""
    dev = zbuf.device
    N = tri.shape[0]
    R = int(nrows.sum())
    lo_a, lo_b, hi_a, hi_b = _edge_bounds(tri, area2, vid, W)
    inv_a, inv_b, inv_c = _plane(tri[..., 0], tri[..., 1], 1.0 / tri[..., 2], area2)
    row_tri = torch.repeat_interleave(torch.arange(N, device=dev), nrows, output_size=R)
    start = torch.cumsum(nrows, 0) - nrows
    row_y = row0[row_tri] + (torch.arange(R, device=dev) - start[row_tri])
    yc = (row_y.to(tri.dtype) + 0.5)[:, None]
    x_lo = (lo_a[row_tri] + lo_b[row_tri] * yc).amax(-1).clamp(min=0)
    x_hi = (hi_a[row_tri] + hi_b[row_tri] * yc).amin(-1).clamp(max=float(W))
    col0 = torch.ceil(x_lo - 0.5).long()
    count = (torch.ceil(x_hi - 0.5).long() - col0).clamp(min=0)
    # 1/w is affine in screen space: 1/w = a·x + b·y + c per triangle.
    row_a = inv_a[row_tri]
    row_c = inv_b[row_tri] * yc[:, 0] + inv_c[row_tri]
    row_pix = (b_idx[row_tri] * H + row_y) * W
    row_face = f_idx[row_tri]
    # Chunk rows so that each chunk expands to at most max_fragments fragments.
    ends = torch.cumsum(count, 0)
    total = int(ends[-1]) if R else 0
    cuts = torch.searchsorted(ends, torch.arange(max_fragments, total + max_fragments, max_fragments,
                                                 device=dev), right=True).tolist()
    lo = 0
    for hi in cuts:
        hi = max(min(hi, R), lo + 1)
        if lo >= R:
            break
        _fragments(zbuf, col0[lo:hi], count[lo:hi], row_a[lo:hi], row_c[lo:hi], row_pix[lo:hi],
                   row_face[lo:hi])
        lo = hi


def _edge_bounds(tri, area2, vid, W):
    """Each edge as a bound x ≥ a + b·y (lower) or x < a + b·y (upper). All (N, 3).

    The crossing of an edge with a row is computed from its endpoints in vertex-index order, so
    two triangles sharing an edge get bit-identical crossings: one uses it as a lower bound, the
    other as an upper bound, and no pixel falls into a crack between them. Horizontal edges lie
    at the top or bottom of their triangle's row range and bound nothing.
    """
    ia, ib = list(EDGE_A), list(EDGE_B)
    pa, pb = tri[:, ia, :2], tri[:, ib, :2]
    swap = (vid[:, ia] > vid[:, ib])[..., None]
    p0, p1 = torch.where(swap, pb, pa), torch.where(swap, pa, pb)
    dy = p1[..., 1] - p0[..., 1]
    flat = dy == 0
    b = (p1[..., 0] - p0[..., 0]) / torch.where(flat, torch.ones_like(dy), dy)
    a = p0[..., 0] - p0[..., 1] * b
    # Inside ⇔ s·E ≥ 0 with E(x) = (x − xa)(yb − ya) − (y − ya)(xb − xa) on the a→b edge and
    # s = −sign(area2) (E at the opposite corner is −area2); E's slope in x is s·(yb − ya).
    slope = -torch.sign(area2)[:, None] * (pb[..., 1] - pa[..., 1])
    inf = torch.full_like(a, float("inf"))
    zero = torch.zeros_like(b)
    lower, upper = (slope > 0) & ~flat, (slope < 0) & ~flat
    return (torch.where(lower, a, -inf), torch.where(lower, b, zero),
            torch.where(upper, a, inf), torch.where(upper, b, zero))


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
    frag_row = torch.repeat_interleave(torch.arange(len(count), device=dev), count, output_size=n)
    # x = col0 + (index within the row) = fragment index − (row start − col0)
    shift = (torch.cumsum(count, 0) - count) - col0
    xcol = torch.arange(n, device=dev) - shift[frag_row]
    inv = (row_a[frag_row] * (xcol.to(row_a.dtype) + 0.5) + row_c[frag_row]).float().clamp(min=1e-30)
    key = (inv.view(torch.int32).long() << 32) | row_face[frag_row]
    zbuf.scatter_reduce_(0, row_pix[frag_row] + xcol, key, reduce="amax")
