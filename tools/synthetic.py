"""Procedural test characters: stick skeletons wrapped in tube meshes, one per morphology.

Used by tests and benchmarks that need a rig without running the drawing-to-rig stage. The
character faces +Z, its left is +X, feet stand on y = 0, height ≈ ``height`` metres.
"""

from __future__ import annotations

import numpy as np

from pipeline.types import Mesh, Rig, Skeleton

# (name, parent, position (x, y, z) in units of height, label, side, tube radius)
_Joint = tuple[str, str | None, tuple[float, float, float], str, str, float]
# (name, position of the left one (+x), label, tube radius): a limb's joints, each the child of
# the one before
_Chain = list[tuple[str, tuple[float, float, float], str, float]]


def _both_sides(*limbs: tuple[str, _Chain]) -> list[_Joint]:
    """The (anchor, chain) limbs on the left, then mirrored in x on the right, names prefixed by
    the side."""
    joints: list[_Joint] = []
    for side, s in (("left", 1), ("right", -1)):
        for anchor, chain in limbs:
            parent = anchor
            for name, (x, y, z), label, radius in chain:
                joints.append((f"{side}_{name}", parent, (s * x, y, z), label, side, radius))
                parent = f"{side}_{name}"
    return joints


def _biped() -> list[_Joint]:
    J: list[_Joint] = [
        ("pelvis", None, (0, 0.50, 0), "root", "center", 0.07),
        ("spine", "pelvis", (0, 0.62, 0), "spine", "center", 0.08),
        ("chest", "spine", (0, 0.74, 0), "spine", "center", 0.09),
        ("neck", "chest", (0, 0.84, 0), "neck", "center", 0.04),
        ("head", "neck", (0, 0.92, 0), "head", "center", 0.08),
    ]
    return J + _both_sides(
        ("chest", [("shoulder", (0.16, 0.80, 0), "arm_upper", 0.035),
                   ("elbow", (0.30, 0.66, 0), "arm_lower", 0.03),
                   ("hand", (0.40, 0.54, 0), "hand", 0.03)]),
        ("pelvis", [("hip", (0.09, 0.47, 0), "leg_upper", 0.05),
                    ("knee", (0.10, 0.26, 0.01), "leg_lower", 0.04),
                    ("foot", (0.10, 0.04, 0.0), "foot", 0.04)]))


def _biped_arms_out() -> list[_Joint]:
    """The biped with its arms held out level, as children often draw people."""
    J = _biped()
    level = {"left_elbow": (0.30, 0.80, 0), "left_hand": (0.44, 0.80, 0),
             "right_elbow": (-0.30, 0.80, 0), "right_hand": (-0.44, 0.80, 0)}
    return [(n, p, level.get(n, xyz), label, side, r) for n, p, xyz, label, side, r in J]


def _quadruped() -> list[_Joint]:
    J: list[_Joint] = [
        ("pelvis", None, (0, 0.55, -0.35), "root", "center", 0.10),
        ("spine", "pelvis", (0, 0.58, 0.0), "spine", "center", 0.12),
        ("chest", "spine", (0, 0.60, 0.30), "spine", "center", 0.12),
        ("neck", "chest", (0, 0.78, 0.45), "neck", "center", 0.06),
        ("head", "neck", (0, 0.88, 0.58), "head", "center", 0.09),
        ("tail_1", "pelvis", (0, 0.62, -0.55), "tail", "center", 0.04),
        ("tail_2", "tail_1", (0, 0.66, -0.75), "tail", "center", 0.03),
        ("tail_3", "tail_2", (0, 0.68, -0.92), "tail", "center", 0.02),
    ]
    for end, anchor, z in (("front", "chest", 0.30), ("hind", "pelvis", -0.35)):
        J += _both_sides((anchor, [(f"{end}_upper", (0.12, 0.50, z), "leg_upper", 0.05),
                                   (f"{end}_lower", (0.12, 0.27, z + 0.02), "leg_lower", 0.04),
                                   (f"{end}_foot", (0.12, 0.04, z + 0.02), "foot", 0.04)]))
    return J


def _flying() -> list[_Joint]:
    J: list[_Joint] = [
        ("body", None, (0, 0.45, 0), "root", "center", 0.12),
        ("chest", "body", (0, 0.55, 0.12), "spine", "center", 0.11),
        ("neck", "chest", (0, 0.72, 0.20), "neck", "center", 0.05),
        ("head", "neck", (0, 0.85, 0.24), "head", "center", 0.07),
        ("tail", "body", (0, 0.45, -0.30), "tail", "center", 0.04),
    ]
    return J + _both_sides(
        ("chest", [("wing_1", (0.15, 0.60, 0.05), "wing", 0.04),
                   ("wing_2", (0.45, 0.62, 0.0), "wing", 0.03),
                   ("wing_3", (0.75, 0.60, -0.05), "wing", 0.02)]),
        ("body", [("leg", (0.06, 0.32, 0), "leg_upper", 0.03),
                  ("knee", (0.06, 0.16, 0.02), "leg_lower", 0.02),
                  ("foot", (0.06, 0.02, 0.04), "foot", 0.02)]))


def _aquatic() -> list[_Joint]:
    J: list[_Joint] = [
        ("body", None, (0, 0.50, 0.0), "root", "center", 0.16),
        ("head", "body", (0, 0.50, 0.35), "head", "center", 0.12),
        ("tail_1", "body", (0, 0.50, -0.30), "tail", "center", 0.10),
        ("tail_2", "tail_1", (0, 0.50, -0.55), "tail", "center", 0.06),
        ("tail_fin", "tail_2", (0, 0.50, -0.75), "fin", "center", 0.05),
        ("dorsal_fin", "body", (0, 0.75, -0.05), "fin", "center", 0.03),
    ]
    return J + _both_sides(("body", [("fin", (0.25, 0.42, 0.10), "fin", 0.03)]))


def _non_living() -> list[_Joint]:
    return [
        ("base", None, (0, 0.05, 0), "root", "center", 0.12),
        ("stem_1", "base", (0, 0.30, 0), "spine", "center", 0.03),
        ("stem_2", "stem_1", (0, 0.55, 0.05), "spine", "center", 0.03),
        ("stem_3", "stem_2", (0, 0.78, 0.12), "spine", "center", 0.03),
        ("shade", "stem_3", (0, 0.92, 0.22), "head", "center", 0.10),
    ]


def _many_limbed() -> list[_Joint]:
    J = _biped()
    for k, y in enumerate((0.70, 0.62), start=2):
        J += _both_sides(("chest" if k == 2 else "spine",
                          [(f"shoulder_{k}", (0.14, y, 0), "arm_upper", 0.03),
                           (f"elbow_{k}", (0.28, y - 0.08, 0.05), "arm_lower", 0.025),
                           (f"hand_{k}", (0.38, y - 0.14, 0.08), "hand", 0.025)]))
    return J


def _bunny() -> list[_Joint]:
    """A quadruped with two long ears standing up from the head (a rabbit, a donkey)."""
    return _quadruped() + _both_sides(("head", [("ear_1", (0.05, 1.02, 0.56), "ear", 0.025),
                                                ("ear_2", (0.07, 1.16, 0.54), "ear", 0.02)]))


LAYOUTS = {
    "biped": _biped, "biped-arms-out": _biped_arms_out, "quadruped": _quadruped, "flying": _flying, "aquatic": _aquatic,
    "non-living": _non_living, "many-limbed": _many_limbed, "bunny": _bunny,
}
# layouts that are a variant of a body class
MORPHOLOGY_OF = {"bunny": "quadruped", "many-limbed": "biped", "biped-arms-out": "biped"}


def _tube(a: np.ndarray, b: np.ndarray, r: float, rings: int, segs: int
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed tube from a to b with rounded caps. Returns (verts (N,3), faces (M,3), s (N,))."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    d = axis / max(length, 1e-9)
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(d, helper); u /= np.linalg.norm(u)
    w = np.cross(d, u)
    ang = np.linspace(0, 2 * np.pi, segs, endpoint=False)
    circle = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w   # (segs, 3)
    s = np.linspace(0, 1, rings)
    verts = [a + d * (si * length) + r * circle for si in s]
    verts = np.concatenate(verts)
    tips = np.stack([a - d * r, b + d * r])
    verts = np.concatenate([verts, tips])
    params = np.concatenate([np.repeat(s, segs), [0.0, 1.0]])
    faces = []
    for i in range(rings - 1):
        for k in range(segs):
            p0, p1 = i * segs + k, i * segs + (k + 1) % segs
            q0, q1 = p0 + segs, p1 + segs
            faces += [(p0, p1, q1), (p0, q1, q0)]
    n = rings * segs
    for k in range(segs):  # caps
        faces.append((n, (k + 1) % segs, k))
        faces.append((n + 1, (rings - 1) * segs + k, (rings - 1) * segs + (k + 1) % segs))
    return verts, np.array(faces, dtype=np.int64), params


def make_rig(kind: str = "biped", height: float = 1.0, rings: int = 6, segs: int = 10) -> Rig:
    """A rigged tube character of one of `LAYOUTS`, standing on y = 0.

    Each bone's tube is skinned to the bone's parent joint, blended with the grand-parent near
    the bone's start so joints bend smoothly. ``rings``/``segs`` set the vertex density.
    """
    layout = LAYOUTS[kind]()
    names = [j[0] for j in layout]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([-1 if j[1] is None else index[j[1]] for j in layout])
    pos = np.array([j[2] for j in layout], dtype=np.float64) * height
    verts, faces, idx, wts, colors = [], [], [], [], []
    palette = np.array([[0.85, 0.45, 0.35], [0.35, 0.55, 0.85], [0.45, 0.75, 0.40], [0.90, 0.75, 0.30]])
    offset = 0
    for c in range(1, len(layout)):
        p = parents[c]
        r = layout[c][5] * height
        v, f, s = _tube(pos[p], pos[c], r, rings, segs)
        gp = parents[p] if parents[p] >= 0 else p
        w_p = np.clip(0.5 + s * 1.5, 0.0, 1.0)             # fully on the bone past a third of it
        verts.append(v); faces.append(f + offset)
        idx.append(np.stack([np.full(len(v), p), np.full(len(v), gp), np.zeros(len(v), int),
                             np.zeros(len(v), int)], 1))
        wts.append(np.stack([w_p, 1 - w_p, np.zeros(len(v)), np.zeros(len(v))], 1))
        colors.append(np.tile(palette[c % len(palette)], (len(v), 1)))
        offset += len(v)
    V = np.concatenate(verts)
    lift = -V[:, 1].min()
    V[:, 1] += lift
    pos[:, 1] += lift
    mesh = Mesh(V, np.concatenate(faces), colors=np.concatenate(colors))
    skel = Skeleton(names, parents, pos, labels=[j[3] for j in layout], sides=[j[4] for j in layout])
    classes = ("biped", "quadruped", "flying", "aquatic", "non-living")
    morph = MORPHOLOGY_OF.get(kind, kind if kind in classes else "biped")
    return Rig(mesh, skel, np.concatenate(idx), np.concatenate(wts), morphology=morph,
               morphology_confidence=1.0)


def random_rig(num_joints: int, num_vertices: int, seed: int = 0) -> Rig:
    """A random tree skeleton with random top-4 weights on a random point cloud mesh (for
    kinematics tests and benchmarks: no geometric meaning)."""
    rng = np.random.default_rng(seed)
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, num_joints)])
    pos = np.zeros((num_joints, 3))
    for j in range(1, num_joints):
        pos[j] = pos[parents[j]] + rng.normal(0, 0.2, 3)
    V = rng.normal(0, 0.5, (num_vertices, 3))
    F = rng.integers(0, num_vertices, (max(num_vertices // 2, 1), 3))
    idx = np.stack([rng.choice(num_joints, 4, replace=False) for _ in range(num_vertices)]) \
        if num_joints >= 4 else rng.integers(0, num_joints, (num_vertices, 4))
    w = rng.random((num_vertices, 4)) + 0.05
    return Rig(Mesh(V, F), Skeleton([f"j{j}" for j in range(num_joints)], parents, pos), idx, w)
