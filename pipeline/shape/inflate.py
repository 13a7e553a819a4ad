"""Inflate a silhouette into a closed, textured triangle mesh (Teddy / Monster Mash style).

The outline (and the outline of every hole) is resampled evenly and meshed with a constrained,
quality Delaunay triangulation (`triangle`). A height field solves −Δf = 1 with f = 0 on the
outline; h = thickness·√(2f) gives tubes a circular cross-section, so depth grows with the local
width. The front sheet (z = +h) and its mirror (z = −h) share the outline vertices, which makes the
result watertight. Both sheets map to the drawing's pixels, so the texture is the drawing itself.

Everything here works in the drawing's pixel coordinates (u = column, v = row, depth in pixels);
`pipeline.rigging` converts to metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import triangle

from pipeline.errors import InputError


@dataclass
class InflatedMesh:
    """A closed mesh in pixel units.

    vertices: (V, 3) float64 (u, v, depth) with depth > 0 on the front (towards the viewer);
    faces: (F, 3) int64, counter-clockwise seen from outside in a right-handed frame with
    x = u, y = −v, z = depth; uv: (V, 2) float32 texture coordinates in [0, 1] (top-left origin);
    half_depth: (V,) float64 h at each vertex's (u, v) (so the mid-plane is depth 0);
    front: (V,) bool vertices of the front sheet (rim vertices count as front).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    half_depth: np.ndarray
    front: np.ndarray


def _resample_closed(poly: np.ndarray, spacing: float) -> np.ndarray:
    """(N, 2) closed polyline → (M, 2) points evenly spaced along its arc length (M ≥ 3)."""
    closed = np.vstack([poly, poly[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(3, int(round(arc[-1] / spacing)))
    t = np.linspace(0.0, arc[-1], n, endpoint=False)
    return np.stack([np.interp(t, arc, closed[:, 0]), np.interp(t, arc, closed[:, 1])], axis=1)


def _outline_loops(mask: np.ndarray, spacing: float) -> list[np.ndarray]:
    """Outer outline and hole outlines of a binary mask as resampled (M, 2) (u, v) loops."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    loops = []
    min_area = (2.0 * spacing) ** 2  # holes smaller than a couple of triangles are filled
    for c in contours:
        pts = c[:, 0, :].astype(np.float64)
        if len(pts) < 3 or abs(cv2.contourArea(c)) < min_area:
            continue
        loop = _resample_closed(pts, spacing)
        if len(loop) >= 3:
            loops.append(loop)
    return loops


def inside_loop(loop: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Even-odd test of points (M, 2) against a closed polygon loop (N, 2) → (M,) bool.

    An edge from a to b toggles the points with min(a_y, b_y) ≤ y < max(a_y, b_y) that lie left
    of it; with the points sorted by y those are one slice per edge, so the work is about M times
    the crossings per row rather than M × N. A point on an edge may go either way (the
    triangulation's centroids never are on one)."""
    a = np.asarray(loop, np.float64)
    b = np.roll(a, -1, axis=0)
    px, py = np.asarray(points, np.float64).T
    order = np.argsort(py, kind="stable")
    ys = py[order]
    lo = np.searchsorted(ys, np.minimum(a[:, 1], b[:, 1]), "left")
    hi = np.searchsorted(ys, np.maximum(a[:, 1], b[:, 1]), "left")
    inside = np.zeros(len(ys), bool)                       # in sorted order
    for k in np.flatnonzero(hi > lo):
        (ax, ay), (bx, by) = a[k], b[k]
        sel = order[lo[k]:hi[k]]
        inside[lo[k]:hi[k]] ^= px[sel] < ax + (py[sel] - ay) * ((bx - ax) / (by - ay))
    out = np.empty(len(ys), bool)
    out[order] = inside
    return out


def _triangulate(loops: list[np.ndarray], max_area: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quality CDT of the region inside an odd number of loops → (points, triangles, on_outline)."""
    pts, segs, start = [], [], 0
    for loop in loops:
        n = len(loop)
        idx = np.arange(n) + start
        segs.append(np.stack([idx, np.roll(idx, -1)], axis=1))
        pts.append(loop)
        start += n
    P, S = np.vstack(pts), np.vstack(segs)
    tri = triangle.triangulate({"vertices": P, "segments": S,
                                "segment_markers": np.ones(len(S), np.int32)},
                               f"pq28a{max_area:.4f}")
    V, F = tri["vertices"], tri["triangles"].astype(np.int64)
    # Keep triangles inside the region (odd crossing count); the CDT never straddles an outline.
    centroid = V[F].mean(axis=1)
    inside = np.zeros(len(F), bool)
    for loop in loops:
        inside ^= inside_loop(loop, centroid)
    F = F[inside]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    on_outline = tri["vertex_markers"].reshape(-1)[used] == 1
    return V[used], remap[F], on_outline


def _split_chords(V: np.ndarray, F: np.ndarray, rim: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split interior edges whose two ends lie on the outline.

    Front and back sheets share outline vertices, so such an edge would be used by four faces
    (non-manifold) and a triangle with three outline vertices would be flat at z = 0 on both
    sheets. Its midpoint is interior and gets depth, which removes both cases.
    """
    outline_edges: set[tuple[int, ...]] = set()
    for _ in range(4):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, counts = np.unique(E, axis=0, return_counts=True)
        if not outline_edges:
            outline_edges = {tuple(e) for e in uniq[counts == 1]}
        chords = [tuple(e) for e in uniq[(counts == 2) & rim[uniq[:, 0]] & rim[uniq[:, 1]]]
                  if tuple(e) not in outline_edges]
        if not chords:
            break
        points, tris, on_rim = list(V), [list(f) for f in F], list(rim)
        for a, b in chords:
            m = len(points)
            points.append((np.asarray(points[a]) + np.asarray(points[b])) / 2)
            on_rim.append(False)
            new_faces = []
            for f in tris:
                if a in f and b in f:
                    i = f.index(a)
                    if f[(i + 1) % 3] == b:  # edge a→b in this face's winding
                        c = f[(i + 2) % 3]
                        new_faces += [[a, m, c], [m, b, c]]
                    else:  # edge b→a
                        c = f[(i + 1) % 3]
                        new_faces += [[a, c, m], [m, c, b]]
                else:
                    new_faces.append(f)
            tris = new_faces
        V, F, rim = np.asarray(points), np.asarray(tris, np.int64), np.asarray(on_rim, bool)
    return V, F, rim


def cotangent_laplacian(V: np.ndarray, F: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """2D or 3D triangle mesh → (L (V, V) positive semi-definite cotangent stiffness, lumped areas (V,))."""
    if V.shape[1] == 2:
        V = np.hstack([V, np.zeros((len(V), 1))])
    L_rows, L_cols, L_vals = [], [], []
    area = np.zeros(len(V))
    tri_area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    for k in range(3):
        i, j, o = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        e1, e2 = V[i] - V[o], V[j] - V[o]
        cot = np.einsum("ij,ij->i", e1, e2) / np.maximum(np.linalg.norm(np.cross(e1, e2), axis=1), 1e-12)
        w = 0.5 * cot
        L_rows += [i, j, i, j]
        L_cols += [j, i, i, j]
        L_vals += [-w, -w, w, w]
        np.add.at(area, F[:, k], tri_area / 3)
    n = len(V)
    L = sp.csr_matrix((np.concatenate(L_vals), (np.concatenate(L_rows), np.concatenate(L_cols))), (n, n))
    return L, area


def height_field(V2: np.ndarray, F: np.ndarray, rim: np.ndarray) -> np.ndarray:
    """(V, 2), (F, 3), (V,) bool → (V,) h ≥ 0 with h = √(2f), −Δf = 1 inside, f = 0 on the rim."""
    L, area = cotangent_laplacian(V2, F)
    inner = np.nonzero(~rim)[0]
    f = np.zeros(len(V2))
    if len(inner):
        A = L[inner][:, inner].tocsc()
        f[inner] = spla.spsolve(A, area[inner])
    return np.sqrt(2.0 * np.clip(f, 0.0, None))


def _without_thin_necks(mask: np.ndarray, spacing: float) -> np.ndarray:
    """(H, W) bool mask opened by a disk about ``spacing`` across, largest piece kept."""
    r = max(1, int(np.ceil(spacing / 2)))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, disk)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=4)
    if n <= 1:
        return mask
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _estimate_spacing(mask: np.ndarray, front_faces: int) -> float:
    """Edge length (pixels) of equilateral triangles tiling the mask with ``front_faces`` faces."""
    return float(np.sqrt(4.0 * mask.sum() / (np.sqrt(3.0) * max(front_faces, 50))))


def inflate(mask: np.ndarray, face_budget: int = 8000, thickness: float = 1.0) -> InflatedMesh:
    """(H, W) bool silhouette → closed `InflatedMesh` with about ``face_budget`` faces."""
    h_img, w_img = mask.shape
    spacing = _estimate_spacing(mask, face_budget // 2)
    for _ in range(3):
        loops = _outline_loops(mask, spacing * 0.8)
        if not loops:
            raise InputError("no_shape_found", "the silhouette has no outline to inflate", field="file")
        try:
            V2, F, rim = _triangulate(loops, max_area=np.sqrt(3) / 4 * spacing ** 2 * 1.15)
        except RuntimeError:
            # A neck thinner than the outline's spacing (a one-pixel bridge) makes the resampled
            # outline cross itself: drop such necks and triangulate what remains.
            mask = _without_thin_necks(mask, spacing)
            loops = _outline_loops(mask, spacing * 0.8)
            if not loops:
                raise InputError("no_shape_found", "the silhouette has no outline to inflate",
                                 field="file") from None
            V2, F, rim = _triangulate(loops, max_area=np.sqrt(3) / 4 * spacing ** 2 * 1.15)
        V2, F, rim = _split_chords(V2, F, rim)
        face_count = 2 * len(F)
        if face_count <= face_budget * 1.1:
            break
        spacing *= np.sqrt(face_count / face_budget) * 1.03
    hf = thickness * height_field(V2, F, rim)

    # Winding: make the front sheet face +z in the right-handed (u, −v, z) frame.
    a, b, c = (np.hstack([V2[F[:, k]] * [1, -1], np.zeros((len(F), 1))]) for k in range(3))
    if np.cross(b - a, c - a)[:, 2].sum() < 0:
        F = F[:, [0, 2, 1]]
    inner = np.nonzero(~rim)[0]
    back_index = np.arange(len(V2))
    back_index[inner] = len(V2) + np.arange(len(inner))
    back_faces = back_index[F][:, [0, 2, 1]]
    verts2 = np.vstack([V2, V2[inner]])
    depth = np.concatenate([hf, -hf[inner]])
    vertices = np.column_stack([verts2, depth])
    faces = np.vstack([F, back_faces])
    uv = np.column_stack([(verts2[:, 0] + 0.5) / w_img, (verts2[:, 1] + 0.5) / h_img]).astype(np.float32)
    front = np.zeros(len(vertices), bool)
    front[: len(V2)] = True
    return InflatedMesh(vertices, faces, np.clip(uv, 0, 1), np.concatenate([hf, hf[inner]]), front)
