"""Small analytic test meshes: textured cube, UV sphere, unit quad."""

from __future__ import annotations

import numpy as np

from pipeline.types import Mesh


def checker(n: int = 8, cell: int = 8, seed: int = 0) -> np.ndarray:
    """(n·cell, n·cell, 3) uint8 checkerboard with a random colour per cell."""
    rng = np.random.default_rng(seed)
    colors = rng.integers(40, 230, (n, n, 3))
    return np.kron(colors, np.ones((cell, cell, 1))).astype(np.uint8)


def smooth_texture(size: int = 32, seed: int = 0) -> np.ndarray:
    """(size, size, 3) uint8 smooth colour field (low-frequency sinusoids)."""
    y, x = np.mgrid[0:size, 0:size] / size
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * np.pi, 3)
    chans = [0.5 + 0.4 * np.sin(2 * np.pi * (x * (k + 1) + y * (2 - k)) + ph[k]) for k in range(3)]
    return (np.stack(chans, -1) * 255).astype(np.uint8)


def quad(side: float = 1.0) -> Mesh:
    """A square in the z = 0 plane facing +Z, centred at the origin."""
    h = side / 2
    v = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], np.float32)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
    return Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), uv=uv, texture=checker(4, 4))


def cube(side: float = 1.0, texture: np.ndarray | None = None) -> Mesh:
    """A cube centred at the origin, 24 vertices (4 per face), each face showing the whole texture."""
    h = side / 2
    faces_axes = [  # (normal axis, sign): build each face's 4 corners counter-clockwise from outside
        (np.array([1, 0, 0]), np.array([0, 1, 0])), (np.array([-1, 0, 0]), np.array([0, 1, 0])),
        (np.array([0, 1, 0]), np.array([0, 0, 1])), (np.array([0, -1, 0]), np.array([0, 0, 1])),
        (np.array([0, 0, 1]), np.array([0, 1, 0])), (np.array([0, 0, -1]), np.array([0, 1, 0])),
    ]
    verts, uvs, tris = [], [], []
    for n, up in faces_axes:
        right = np.cross(up, n)
        c = n * h
        quad_pts = [c - right * h - up * h, c + right * h - up * h, c + right * h + up * h, c - right * h + up * h]
        base = len(verts)
        verts += quad_pts
        uvs += [[0, 1], [1, 1], [1, 0], [0, 0]]
        tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return Mesh(np.array(verts, np.float32), np.array(tris), uv=np.array(uvs, np.float32),
                texture=checker() if texture is None else texture)


def uv_sphere(radius: float = 1.0, rings: int = 32, segs: int = 64,
              texture: np.ndarray | None = None) -> Mesh:
    """A closed UV sphere, outward counter-clockwise faces, seam duplicated for the texture."""
    verts, uvs = [], []
    for i in range(rings + 1):
        th = np.pi * i / rings
        for k in range(segs + 1):
            ph = 2 * np.pi * k / segs
            verts.append([radius * np.sin(th) * np.sin(ph), radius * np.cos(th), radius * np.sin(th) * np.cos(ph)])
            uvs.append([k / segs, i / rings])
    tris = []
    for i in range(rings):
        for k in range(segs):
            a, b = i * (segs + 1) + k, (i + 1) * (segs + 1) + k
            if i > 0:
                tris.append([a, b, a + 1])
            if i < rings - 1:
                tris.append([a + 1, b, b + 1])
    return Mesh(np.array(verts, np.float32), np.array(tris), uv=np.array(uvs, np.float32),
                texture=smooth_texture() if texture is None else texture)
