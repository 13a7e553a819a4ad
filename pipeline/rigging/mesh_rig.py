"""Auto-rig for an uploaded 3D mesh without a skin: a voxel curve skeleton, then bone heat.

The mesh is voxelised (solid), thinned to a one-voxel curve skeleton whose radius is the distance
to the surface, and fed to the same graph, pruning, root and labelling code as drawings.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import ndimage
from skimage.morphology import skeletonize

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.progress import Progress, null_progress
from pipeline.rigging.assemble import labelled_skeleton, skin_rig
from pipeline.rigging.curve_skeleton import (Branch, build_joint_tree, choose_root, prune_spurs, skeleton_tree,
                                             split_at_thickest)
from pipeline.types import Mesh, Rig

_VOXELS_LONG_SIDE = 96


def normalise_mesh(mesh: Mesh, height: float) -> Mesh:
    """Scale to ``height`` metres, feet on y = 0, centred on the y axis."""
    V = mesh.vertices.astype(np.float64)
    lo, hi = V.min(0), V.max(0)
    k = height / max(hi[1] - lo[1], 1e-9)
    out = (V - [(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2]) * k
    return Mesh(out, mesh.faces, mesh.uv, mesh.texture, mesh.colors)


def solid_voxels(mesh: Mesh, long_side: int = _VOXELS_LONG_SIDE) -> tuple[np.ndarray, np.ndarray, float]:
    """Solid occupancy of a mesh: ((X, Y, Z) bool grid, origin (3,), pitch).

    Surface voxels are filled by flood-filling the outside, so small gaps in the surface are
    tolerated as long as they are below one voxel.
    """
    V = mesh.vertices.astype(np.float64)
    lo, hi = V.min(0), V.max(0)
    pitch = float((hi - lo).max()) / (long_side - 4)
    import trimesh  # noqa: PLC0415 (0.4 s of imports only mesh uploads need)

    tm = trimesh.Trimesh(V, mesh.faces, process=False)
    # Sample the surface densely enough that every crossed voxel gets a sample.
    n = int(min(2_000_000, max(20_000, tm.area / (0.25 * pitch) ** 2)))
    pts = np.vstack([tm.sample(n, seed=0) if hasattr(tm, "sample") else V, V])
    origin = lo - 2 * pitch
    idx = np.floor((pts - origin) / pitch).astype(np.int64)
    shape = tuple(int(x) for x in np.ceil((hi - origin) / pitch).astype(int) + 3)
    grid = np.zeros(shape, bool)
    idx = np.clip(idx, 0, np.array(shape) - 1)
    grid[tuple(idx.T)] = True
    grid = ndimage.binary_closing(grid, iterations=1) | grid
    outside = ~grid
    lab, _ = ndimage.label(outside)
    exterior = lab == lab[0, 0, 0]
    return ~exterior, origin, pitch


def voxel_inside_fn(grid: np.ndarray, origin: np.ndarray, pitch: float):
    """Visibility oracle for skinning: is a world point inside the (slightly dilated) solid?"""
    solid = ndimage.binary_dilation(grid, iterations=1)

    def inside(points: np.ndarray) -> np.ndarray:
        idx = np.floor((points - origin) / pitch).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < solid.shape), axis=1)
        out = np.zeros(len(points), bool)
        out[ok] = solid[tuple(idx[ok].T)]
        return out

    return inside


def extend_tips(branches: list[Branch], dist: np.ndarray, step: float = 0.5) -> list[Branch]:
    """Continue every end branch straight on through the solid to its tip.

    3D thinning sometimes stops a thin limb short (at a knee); marching along the branch's last
    direction while inside the solid, then backing off by the local radius, recovers the limb.
    """
    deg: dict[int, int] = {}
    for b in branches:
        deg[b.start] = deg.get(b.start, 0) + 1
        deg[b.end] = deg.get(b.end, 0) + 1
    shape = np.array(dist.shape)
    for b in branches:
        if deg[b.end] != 1 or len(b.points) < 4:
            continue
        tail = b.points[-min(8, len(b.points)):]
        d = tail[-1] - tail[0]
        if np.linalg.norm(d) < 1e-9:
            continue
        d = d / np.linalg.norm(d)
        pts, rad, x = [], [], b.points[-1].astype(np.float64)
        for _ in range(int(2 * shape.max() / step)):
            x = x + step * d
            idx = np.round(x).astype(int)
            if np.any(idx < 0) or np.any(idx >= shape) or dist[tuple(idx)] <= 0:
                break
            pts.append(x.copy())
            rad.append(float(dist[tuple(idx)]))
        # Only a branch that stopped well short of its tip (more than a few radii) is extended.
        if not pts or len(pts) * step < 3.0 * max(b.radius[-1], 1.0):
            continue
        keep = max(0, len(pts) - int(round(rad[-1] / step)))  # stop one radius short of the tip
        if keep:
            b.points = np.vstack([b.points, np.array(pts[:keep])])
            b.radius = np.concatenate([b.radius, np.array(rad[:keep])])
            b.idx = None
    return branches


def rig_mesh(mesh: Mesh, options: AnimateOptions, progress: Progress = null_progress,
             normalise: bool = True) -> tuple[Rig, dict[str, float]]:
    """Unskinned mesh → (skinned `Rig`, timings). Raises ``invalid_mesh`` if it has no volume."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if normalise:
        mesh = normalise_mesh(mesh, options.rig.character_height)
    grid, origin, pitch = solid_voxels(mesh)
    if grid.sum() < 8:
        raise InputError("invalid_mesh", "the mesh encloses no volume to rig", field="file")
    dist = ndimage.distance_transform_edt(grid)
    skel = skeletonize(grid)
    coords, radius, nbrs = skeleton_tree(skel, dist)
    if len(coords) < 2:
        raise InputError("invalid_mesh", "no curve skeleton found in the mesh", field="file")
    alive, branches = prune_spurs(nbrs, coords, radius)
    timings["skeleton"] = time.perf_counter() - t0
    progress(0.4, "skeleton")
    size = float(np.ptp(coords, axis=0).max() + 1)
    if not branches:
        raise InputError("invalid_mesh", "the mesh is too small or flat to rig", field="file")
    branches = extend_tips(branches, dist)
    branches = split_at_thickest(branches, radius)
    root = choose_root(branches, radius, coords)
    tree = build_joint_tree(branches, root, radius, size, max_joints=options.rig.max_joints)
    positions = origin + (tree.positions + 0.5) * pitch
    t1 = time.perf_counter()
    skeleton, morph, conf = labelled_skeleton(positions, tree.parents, tree.radius * pitch,
                                              options.morphology)
    timings["labels"] = time.perf_counter() - t1
    progress(0.6, "labels")
    t2 = time.perf_counter()
    rig = skin_rig(mesh, skeleton, morph, conf, voxel_inside_fn(grid, origin, pitch))
    timings["skinning"] = time.perf_counter() - t2
    progress(1.0, "rigged")
    return rig, timings
