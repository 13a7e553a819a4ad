"""Differentiable deferred shading on top of `raster.rasterize`.

Visibility comes from the z-buffer (no gradient); barycentrics are then recomputed from the
projected vertices (as nvdiffrast does), so colours are differentiable w.r.t. vertex positions.
Attributes: UV → texture via `grid_sample`, vertex colours, or a clay base colour; normals →
Lambert + ambient. Silhouettes get a soft, differentiable coverage: pixels in a one-pixel band
around the silhouette take alpha = sigmoid(signed distance / σ) to the nearest silhouette edge, so
gradients also flow where the outline moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as Fn
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.render.camera import Cameras, project
from pipeline.render.raster import EDGE_A, EDGE_B, rasterize, rasterize_compact, signed_area2
from pipeline.types import Mesh

CLAY = (0.80, 0.72, 0.64)

# The 8 neighbour offsets (dy, dx) of a pixel.
NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


@dataclass
class Material:
    """Surface colour source, in priority order: texture (with uv), vertex colours, base colour.

    uv: (V, 2) glTF convention (origin top-left); texture: (3, Ht, Wt) float in [0, 1];
    colors: (V, 3) float in [0, 1]; base_color: RGB used when neither is given.
    """

    uv: torch.Tensor | None = None
    texture: torch.Tensor | None = None
    colors: torch.Tensor | None = None
    base_color: tuple[float, float, float] = CLAY

    @classmethod
    def from_mesh(cls, mesh: Mesh, device: str | torch.device = "cpu",
                  dtype: torch.dtype = torch.float32) -> "Material":
        uv = tex = col = None
        if mesh.uv is not None and mesh.texture is not None:
            uv = torch.tensor(mesh.uv, device=device, dtype=dtype)      # copies: a kept rig's are read-only
            tex = torch.from_numpy(np.ascontiguousarray(mesh.texture[..., :3].transpose(2, 0, 1)))
            tex = tex.to(device, dtype) / 255.0
        elif mesh.colors is not None:
            col = torch.tensor(mesh.colors[:, :3], device=device, dtype=dtype)
        return cls(uv, tex, col)

    def to(self, device: str | torch.device, dtype: torch.dtype = torch.float32) -> "Material":
        def move(t: torch.Tensor | None) -> torch.Tensor | None:
            return None if t is None else t.to(device, dtype)

        return Material(move(self.uv), move(self.texture), move(self.colors), self.base_color)


@dataclass(frozen=True)
class Lighting:
    """Lambert + ambient. ``direction`` points towards the light in camera space (+Z towards the
    viewer), so every view is lit alike; ``sky`` blends in a hemisphere term on the world normal."""

    ambient: float = 0.35
    diffuse: float = 0.70
    direction: tuple[float, float, float] = (-0.45, 0.6, 0.66)
    sky: float = 0.0


@dataclass
class Layers:
    """Shaded layers before compositing. rgb: (T, K, H, W, 3) premultiplied by alpha;
    alpha: (T, K, H, W) coverage; face: (T, K, H·s, W·s) int64 visible face per sample
    (−1 background), or None when not kept."""

    rgb: torch.Tensor
    alpha: torch.Tensor
    face: torch.Tensor | None


def gather_rows(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """table[index] for a (M, C) table and any index shape, via index_select (much faster
    than advanced indexing on CPU). Returns index.shape + (C,)."""
    return table.index_select(0, index.reshape(-1)).view(*index.shape, table.shape[1])


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals, differentiable. vertices: (T, V, 3); faces: (F, 3)."""
    tri = vertices[:, faces]                                           # (T, F, 3, 3)
    fn = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    n = torch.zeros_like(vertices)
    for k in range(3):
        n = n.index_add(1, faces[:, k], fn)
    return Fn.normalize(n, dim=-1, eps=1e-12)


class VertexNormalSums:
    """Area-weighted vertex normals of many frames of one mesh, unnormalised and without
    gradients (the preview's vertex shader normalises them): each face's normal (twice its area)
    is summed into its corners by one sparse (V, F) incidence product, the frames side by side.
    About a fifth of `vertex_normals`' time. faces: (F, 3) int64; ``num_vertices``: V."""

    def __init__(self, faces: torch.Tensor, num_vertices: int):
        faces = faces.detach().cpu().long()
        F = faces.shape[0]
        self.num_vertices = int(num_vertices)
        self.corners = [faces[:, k].contiguous() for k in range(3)]
        corners_of_faces = (faces.reshape(-1).numpy(), np.repeat(np.arange(F), 3))     # (vertex, face)
        self.incidence = csr_matrix((np.ones(3 * F, np.float32), corners_of_faces), shape=(self.num_vertices, F))

    def __call__(self, vertices: torch.Tensor) -> torch.Tensor:
        """vertices: (T, V, 3) → (T, V, 3) float32 sums (a strided view, vertex-major in memory)."""
        T, V = vertices.shape[0], self.num_vertices
        x = vertices.detach().float().cpu().permute(1, 0, 2).contiguous()         # (V, T, 3)
        a, b, c = (x.index_select(0, corner) for corner in self.corners)          # (F, T, 3) each
        face_normals = torch.linalg.cross(b - a, c - a, dim=-1).reshape(len(self.corners[0]), T * 3)
        sums = self.incidence @ face_normals.numpy()                              # (V, T·3)
        return torch.from_numpy(np.ascontiguousarray(sums, np.float32)).view(V, T, 3).permute(1, 0, 2)


def weld(positions: torch.Tensor, faces: torch.Tensor, tolerance: float = 1e-6) -> torch.Tensor:
    """Faces re-indexed so vertices at the same position share one index (UV seams and poles
    duplicate vertices; topology should not see them). Vertices closer than ``tolerance`` × the
    bounding-box diagonal are merged (pairs from a k-d tree, so no grid cell boundary can split
    two coincident vertices). positions: (V, 3) → (F, 3) on the faces' device."""
    pts = positions.detach().cpu().double().numpy()
    radius = tolerance * max(float(np.linalg.norm(pts.max(0) - pts.min(0))), 1e-12)
    pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
    V = len(pts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(V, V))
    _, label = connected_components(graph, directed=False)
    return torch.from_numpy(label.astype(np.int64)).to(faces.device)[faces]


def face_adjacency(faces: torch.Tensor, positions: torch.Tensor | None = None) -> torch.Tensor:
    """(F, 3) index of the face across edge k (EDGE_A[k]–EDGE_B[k]); −1 on open or non-manifold
    edges (those are always treated as silhouette edges). With ``positions`` (V, 3), coincident
    vertices are welded first."""
    F = faces.shape[0]
    if positions is not None:
        faces = weld(positions, faces)
    a = faces[:, list(EDGE_A)].reshape(-1)
    b = faces[:, list(EDGE_B)].reshape(-1)
    n = int(faces.max()) + 1
    key = torch.minimum(a, b) * n + torch.maximum(a, b)
    order = torch.argsort(key, stable=True)
    skey = key[order]
    _, inverse, counts = torch.unique_consecutive(skey, return_inverse=True, return_counts=True)
    first = torch.cumsum(counts, 0) - counts                            # sorted position of each group
    pos = torch.arange(len(skey), device=faces.device)
    pair = torch.where(pos == first[inverse], pos + 1, pos - 1).clamp(0, len(skey) - 1)
    other = torch.full_like(key, -1)
    ok = counts[inverse] == 2
    other[order[ok]] = order[pair[ok]] // 3
    return other.view(F, 3)


def _edge_terms(p: torch.Tensor, tri: torch.Tensor):
    """Edge functions of pixel points against triangles.

    p: (N, 2) pixel points; tri: (N, 3, 2|3) screen corners. Returns (E (N, 3) with E[:, k] the
    edge function of edge k, area2 (N,), edge lengths (N, 3)); barycentric b_k = −E_k / area2.
    """
    xy = tri[..., :2]
    pa = xy.roll(-1, dims=1)                                          # corners EDGE_A = (1, 2, 0)
    pb = xy.roll(1, dims=1)                                           # corners EDGE_B = (2, 0, 1)
    e = pb - pa
    E = (p[:, None, 0] - pa[..., 0]) * e[..., 1] - (p[:, None, 1] - pa[..., 1]) * e[..., 0]
    return E, signed_area2(tri), e.norm(dim=-1).clamp(min=1e-12)


def _signed_distance(E, area2, length, mask=None):
    """Pixels' signed distance to a triangle (positive inside), min over the (masked) edges.
    Zero-length edges (collapsed poles) bound nothing and are ignored."""
    d = -torch.sign(area2)[:, None] * E / length
    keep = length > 1e-9
    if mask is not None:
        keep = keep & mask
    return torch.where(keep, d, torch.full_like(d, float("inf"))).amin(-1)


def _shifted(face: torch.Tensor) -> torch.Tensor:
    """(B, H, W) → (8, B, H, W) face ids of the 8 neighbours (−1 beyond the border)."""
    H, W = face.shape[1:]
    pad = Fn.pad(face, (1, 1, 1, 1), value=-1)
    return torch.stack([pad[:, 1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy, dx in NEIGHBOURS])


def shade_layers(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, height: int,
                 width: int, material: Material | None = None, lighting: Lighting = Lighting(), *,
                 supersample: int = 1, soft_edges: bool = True, sigma: float = 0.4,
                 cull_backfaces: bool = False, keep_faces: bool = True,
                 max_pixels: int = 1 << 21) -> Layers:
    """Rasterize and shade every frame × view, differentiable w.r.t. ``vertices``.

    vertices: (T, V, 3) world positions; faces: (F, 3); cameras: (1|T, K) views; sigma: softness
    of the silhouette in output pixels. Each output pixel averages ``supersample``² samples,
    accumulated straight into the output (no supersampled colour buffer). Images are processed
    in chunks of ≤ max_pixels samples. Returns `Layers`: premultiplied rgb (T, K, H, W, 3), alpha
    (T, K, H, W), and with ``keep_faces`` the face buffer at sample resolution.
    """
    material = material or Material()
    s = int(supersample)
    T, K = vertices.shape[0], cameras.num_views
    Hs, Ws = height * s, width * s
    M = cameras.for_frames(T)
    screen = project(vertices, M, cameras, Hs, Ws).reshape(T * K, -1, 3)
    normals = vertex_normals(vertices, faces)
    adjacency = face_adjacency(faces, vertices[0]) if soft_edges else None
    light = Fn.normalize(torch.tensor(lighting.direction, dtype=vertices.dtype, device=vertices.device), dim=0)
    per_chunk = max(1, max_pixels // (Hs * Ws))
    rgbs, alphas, face_ids = [], [], []
    for b0 in range(0, T * K, per_chunk):
        b1 = min(T * K, b0 + per_chunk)
        frame = torch.arange(b0, b1, device=vertices.device) // K
        rgb, alpha, face = _shade_chunk(
            screen[b0:b1], faces, normals, frame, M.reshape(T * K, 4, 4)[b0:b1], material, lighting,
            light, adjacency, Hs, Ws, s, soft_edges, sigma * s, cull_backfaces, keep_faces)
        rgbs.append(rgb); alphas.append(alpha); face_ids.append(face)
    shape = (T, K, height, width)
    faces_out = torch.cat(face_ids).view(T, K, Hs, Ws) if keep_faces else None
    return Layers(torch.cat(rgbs).view(*shape, 3), torch.cat(alphas).view(shape), faces_out)


def _shade_chunk(screen, faces, normals, frame, M, material, lighting, light, adjacency, H, W, s,
                 soft_edges, sigma, cull, keep_faces):
    B = screen.shape[0]
    face = None
    with torch.no_grad():
        if soft_edges or keep_faces:
            face = rasterize(screen, faces, H, W, cull_backfaces=cull).face
            flat_face = face.reshape(-1)
            pix = torch.nonzero(flat_face >= 0).squeeze(1)
            pface = flat_face[pix]
        else:
            pix, pface, _ = rasterize_compact(screen, faces, H, W, cull_backfaces=cull)
        if soft_edges:
            nb = _shifted(face).reshape(8, -1)
            outer = torch.nonzero((flat_face < 0) & (nb >= 0).any(0)).squeeze(1)
            inner = (nb[:, pix] < 0).any(0)
    alpha = torch.ones(len(pix), dtype=screen.dtype, device=screen.device)
    if soft_edges:
        alpha = _inner_band(screen, faces, adjacency, pix, pface, inner, H, W, sigma)
        if outer.numel():
            out_face, out_alpha = _outer_band(screen, faces, outer, nb[:, outer], H, W, sigma)
            alpha = torch.cat([alpha, out_alpha])
            pix, pface = torch.cat([pix, outer]), torch.cat([pface, out_face])
    img = pix // (H * W)
    p = _pixel_centres(pix, H, W, screen.dtype)
    # Average the s×s samples of each output pixel by accumulating into it.
    h, w = H // s, W // s
    rem = pix % (H * W)
    out_pix = img * (h * w) + (rem // W // s) * w + (rem % W) // s
    weight = alpha / (s * s)
    if s > 1:
        # Shade once per (output pixel, face) at the centroid of its samples, as MSAA does:
        # coverage stays per sample, shading cost drops by up to s².
        out_pix, img, pface, p, weight = _merge_samples(out_pix, pface, p, weight, h * w, faces.shape[0])
    color = _surface_color(screen, faces, normals, frame, M, material, lighting, light, img, pface, p)
    out_rgb = torch.zeros(B * h * w, 3, dtype=screen.dtype, device=screen.device).index_add(
        0, out_pix, color * weight[:, None])
    out_alpha = torch.zeros(B * h * w, dtype=screen.dtype, device=screen.device).index_add(0, out_pix, weight)
    return out_rgb.view(B, h, w, 3), out_alpha.view(B, h, w), face


def _merge_samples(out_pix, pface, p, weight, pixels_per_image, num_faces):
    """Group samples by (output pixel, face): centroid position and summed weight per group."""
    with torch.no_grad():
        groups, member, count = torch.unique(out_pix * num_faces + pface, return_inverse=True,
                                             return_counts=True)
    n = len(groups)
    centroid = torch.zeros(n, 2, dtype=p.dtype, device=p.device).index_add(0, member, p)
    centroid = centroid / count[:, None].to(p.dtype)
    total = torch.zeros(n, dtype=weight.dtype, device=weight.device).index_add(0, member, weight)
    g_pix = groups // num_faces
    return g_pix, g_pix // pixels_per_image, groups % num_faces, centroid, total


def _pixel_centres(pix, H, W, dtype):
    rem = pix % (H * W)
    return torch.stack([(rem % W).to(dtype) + 0.5, (rem // W).to(dtype) + 0.5], -1)


def _outer_band(screen, faces, outer, cand, H, W, sigma):
    """Background pixels next to the silhouette: alpha = 1 − Π(1 − sigmoid(d_k/σ)) over the
    distinct neighbouring faces k; colour from the nearest of them. cand: (8, M) face ids."""
    img = outer // (H * W)
    p = _pixel_centres(outer, H, W, screen.dtype)
    with torch.no_grad():
        dup = torch.zeros_like(cand, dtype=torch.bool)
        for i in range(1, 8):
            dup[i] = (cand[:i] == cand[i]).any(0)
        valid = (cand >= 0) & ~dup
    safe = cand.clamp(min=0)
    d = torch.stack([_signed_distance(*_edge_terms(p, screen[img[:, None], faces[safe[i]]]))
                     for i in range(8)])                               # (8, M)
    keep = 1 - torch.sigmoid(d / sigma)
    keep = torch.where(valid, keep, torch.ones_like(keep))
    with torch.no_grad():
        best = torch.where(valid, d, torch.full_like(d, -float("inf"))).argmax(0)
    return cand.gather(0, best[None]).squeeze(0), 1 - keep.prod(0)


def _inner_band(screen, faces, adjacency, pix, pface, inner, H, W, sigma):
    """Covered pixels: alpha 1, except next to the background, where alpha = sigmoid(d/σ) with d
    the distance to the face's silhouette edges (open edges, or edges to a face turned the other
    way). Interior edges never soften."""
    alpha = torch.ones(len(pix), dtype=screen.dtype, device=screen.device)
    sel = torch.nonzero(inner).squeeze(1)
    if sel.numel() == 0:
        return alpha
    img = pix[sel] // (H * W)
    f = pface[sel]
    tri = screen[img[:, None], faces[f]]                               # (n, 3, 3)
    E, area2, length = _edge_terms(_pixel_centres(pix[sel], H, W, screen.dtype), tri)
    with torch.no_grad():
        nbr = adjacency[f]                                             # (n, 3)
        nbr_area = signed_area2(screen[img[:, None, None], faces[nbr.clamp(min=0)]])
        silhouette = (nbr < 0) | (torch.sign(nbr_area) != torch.sign(area2)[:, None])
    d = _signed_distance(E, area2, length, silhouette)
    return alpha.index_put((sel,), torch.sigmoid(d / sigma))


def _surface_color(screen, faces, normals, frame, M, material, lighting, light, img, pface, p):
    """Shade N pixel samples of faces ``pface`` in images ``img`` at pixel points p (N, 2).

    Works in structure-of-arrays layout: every per-corner attribute is a contiguous (3, N) block,
    which keeps the per-pixel arithmetic on contiguous vectors. Returns (N, 3)."""
    B, V = screen.shape[:2]
    # One gather for everything per-vertex: screen x, y, w, camera-space normal and the world
    # normal's height component (for the sky term).
    n_frame = normals[frame]
    n_cam_v = torch.einsum("bij,bvj->bvi", M[:, :3, :3], n_frame)
    table = torch.cat([screen, n_cam_v, n_frame[..., 1:2]], -1).reshape(B * V, 7).T.contiguous()
    corners = gather_rows(faces, pface).T                              # (3, N)
    att = table.index_select(1, (corners + img * V).reshape(-1)).view(7, 3, -1)
    x, y, w = att[0], att[1], att[2]                                   # (3, N) each
    xa, ya, xb, yb = x.roll(-1, 0), y.roll(-1, 0), x.roll(1, 0), y.roll(1, 0)
    px, py = p[:, 0], p[:, 1]
    E = (px - xa) * (yb - ya) - (py - ya) * (xb - xa)                  # edge k is opposite corner k
    area2 = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0])
    # Screen barycentrics, clamped onto the triangle (only the soft band's outside pixels are
    # ever outside), then made perspective-correct.
    b = (-E / area2).clamp(min=0)
    c = b / (b.sum(0) * w)
    bary = c / c.sum(0)                                                # (3, N)
    albedo = _albedo(material, corners, bary)                          # (3, N)
    n = (bary * att[3:]).sum(1)                                        # (4, N)
    # Two-sided: back faces (positive screen area) are lit from the side we see.
    inv_len = torch.where(area2 > 0, -1.0, 1.0).to(n.dtype) / n[:3].norm(dim=0).clamp(min=1e-12)
    lambert = ((light @ n[:3]) * inv_len).clamp(min=0)
    up = n[3] * inv_len
    ambient = lighting.ambient * (1 - lighting.sky + lighting.sky * (0.5 + 0.5 * up))
    return (albedo * (ambient + lighting.diffuse * lambert)).T


def _albedo(material, corners, bary):
    """(3, N) base colour: texture lookup, vertex colours, or the constant base colour.
    corners, bary: (3, N)."""
    if material.texture is not None and material.uv is not None:
        uv = (material.uv.T[:, corners] * bary).sum(1)                 # (2, N)
        # glTF REPEAT wrapping, but only for coordinates really outside [0, 1]: an edge pixel
        # at u = 1 + rounding must keep the last texel, not jump to the first.
        outside = (uv < -1e-4) | (uv > 1 + 1e-4)
        uv = torch.where(outside, uv - torch.floor(uv.detach()), uv)
        grid = (uv.T * 2 - 1).view(1, 1, -1, 2)                        # origin top-left, as glTF
        tex = Fn.grid_sample(material.texture[None], grid, mode="bilinear", padding_mode="border",
                             align_corners=False)
        return tex[0, :, 0]
    if material.colors is not None:
        return (material.colors.T[:, corners] * bary).sum(1)
    return torch.tensor(material.base_color, dtype=bary.dtype, device=bary.device)[:, None].expand(3, bary.shape[1])
