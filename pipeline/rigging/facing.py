"""Which way a drawn character faces, and turning profile drawings to face +Z.

A drawing is lifted onto the X–Y plane looking at the viewer (+Z). That is right for a front view
(a child's drawing of a person) but a dog, a fish or a bird drawn from the side has its head→tail
axis along X, so "forward" motions would move it sideways. A profile is recognised from the
labelled skeleton (the head lies well to one side of the root, usually with the tail on the other)
and the whole rig is turned about +Y by ±90° so the head points +Z. The drawing's front face then
looks along −X (head was at +X) or +X (head was at −X); `drawing_normal` recovers that normal
from the rest mesh alone (the inflated mesh is thin along it), so nothing extra has to be stored.
"""

from __future__ import annotations

import numpy as np

from pipeline.rigging.labels import chains
from pipeline.types import Mesh, Rig, Skeleton

# The head of a front view sits above the root (|dx| ≤ 0.08 of the size on the examples); a
# profile's head is a quarter of the body or more to one side.
_HEAD_OFFSET_PROFILE = 0.2
_HEAD_OFFSET_WITH_TAIL = 0.15


def profile_heading(skeleton: Skeleton, morphology: str) -> int:
    """+1 if the drawing is a profile with the head towards +X, −1 towards −X, 0 for a front view.

    Non-living things have no facing and are left as drawn. Uses labels ('head', 'tail') and
    (J, 3) rest positions with the drawing on the X–Y plane.
    """
    if morphology == "non-living" or "head" not in skeleton.labels:
        return 0
    P = skeleton.rest_positions.astype(np.float64)
    size = max(float(np.ptp(P, axis=0).max()), 1e-9)
    head = P[skeleton.labels.index("head")]
    dx = (head[0] - P[0, 0]) / size
    tails = [j for j, lab in enumerate(skeleton.labels) if lab == "tail"]
    tail_dx = float((P[tails, 0] - P[0, 0]).mean() / size) if tails else 0.0
    tail_opposite = tail_dx * dx < 0 and abs(tail_dx) >= _HEAD_OFFSET_WITH_TAIL
    if abs(dx) >= _HEAD_OFFSET_PROFILE or (abs(dx) >= _HEAD_OFFSET_WITH_TAIL and tail_opposite):
        return 1 if dx > 0 else -1
    return 0


_PAIRED = {"leg": ("leg_upper", "leg_lower", "foot"), "arm": ("arm_upper", "arm_lower", "hand"),
           "wing": ("wing",), "fin": ("fin",), "ear": ("ear",), "hair": ("hair",)}


def profile_sides(skeleton: Skeleton, heading: int) -> list[str]:
    """Sides for a profile drawing (still on the X–Y plane, head towards ``heading``·X).

    A profile shows a limb and, when drawn, its far twin in the same plane, so limbs of one kind
    taken in order along the body pair up: the first of each pair is left, the second right.
    Front and hind leg pairs therefore alternate and a quadruped gait gets its diagonal. An
    unpaired limb is on the near side, the one facing the viewer: the character's right when the
    head points +X (the viewer then looks from −X once the rig is turned), its left otherwise.
    """
    near = "right" if heading > 0 else "left"
    P = skeleton.rest_positions
    sides = ["center"] * skeleton.num_joints
    groups: dict[str, list[list[int]]] = {}
    for c in chains(skeleton.parents):
        kinds = {k for k, labs in _PAIRED.items() if skeleton.labels[c.joints[-1]] in labs}
        # A fish's tail ends in a fin, but the tail is one, on the centre line.
        if kinds and c.terminal and not any(skeleton.labels[j] == "tail" for j in c.joints):
            groups.setdefault(kinds.pop(), []).append(list(c.joints))
    for limbs in groups.values():
        limbs.sort(key=lambda js: heading * P[js[-1], 0])
        paired = len(limbs) - len(limbs) % 2
        for k, js in enumerate(limbs):
            side = near if k >= paired else ("left" if k % 2 == 0 else "right")
            for j in js:
                sides[j] = side
    return sides


def turn_about_y(heading: int) -> np.ndarray:
    """(3, 3) rotation about +Y taking ``heading``·X to +Z (identity for heading 0)."""
    if heading == 0:
        return np.eye(3)
    s = float(np.sign(heading))
    # R_y(−s·90°): (x, y, z) ↦ (−s·z, y, s·x).
    return np.array([[0.0, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, 0.0]])


def face_forward(rig: Rig, heading: int) -> Rig:
    """The rig turned about +Y so a profile's head (towards ``heading``·X) points +Z.

    Mesh vertices and joint rest positions rotate; skin weights are unchanged and the inverse
    binds are rebuilt from the new rest positions by `Rig`.
    """
    if heading == 0:
        return rig
    R = turn_about_y(heading)
    m = rig.mesh
    mesh = Mesh(m.vertices.astype(np.float64) @ R.T, m.faces, m.uv, m.texture, m.colors)
    sk = rig.skeleton
    skel = Skeleton(list(sk.names), sk.parents.copy(), sk.rest_positions.astype(np.float64) @ R.T,
                    list(sk.labels), list(sk.sides))
    return Rig(mesh, skel, rig.skin_indices, rig.skin_weights, None, rig.morphology,
               rig.morphology_confidence)


def drawing_normal(rig: Rig) -> np.ndarray:
    """(3,) unit normal of the drawing's front face, pointing towards whoever looks at it.

    The inflated mesh is thin along the normal, so the normal is the thinner of the horizontal
    axes X and Z. Its sign comes from the texture: the drawing's columns (u) run to the viewer's
    right, so the normal is (the in-plane axis along which u grows) × (+Y). Front views give +Z;
    a profile turned by `face_forward` gives −X (head was at +X) or +X.
    Meshes without UVs are taken to be seen along their thin axis from its positive side.
    """
    V = np.asarray(rig.mesh.vertices, np.float64)
    extent = np.ptp(V, axis=0)
    thin, wide = (0, 2) if extent[0] < extent[2] else (2, 0)
    along = np.zeros(3)
    along[wide] = 1.0
    uv = rig.mesh.uv
    if uv is not None and len(uv) == len(V) and np.ptp(uv[:, 0]) > 0:
        corr = np.corrcoef(uv[:, 0].astype(np.float64), V[:, wide])[0, 1]
        if np.isfinite(corr) and corr < 0:
            along = -along
    else:
        n = np.zeros(3)
        n[thin] = 1.0
        return n
    n = np.cross(along, [0.0, 1.0, 0.0])
    return n / np.linalg.norm(n)
