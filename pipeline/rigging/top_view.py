"""Many-legged creatures drawn from above: lay the drawing flat and stand it on its legs.

A spider or an insect is usually drawn seen from above, its legs radiating round the body, some
pointing up the page. Lifted onto the upright X–Y plane like a front view, it would hang in the
air with half its legs in the sky. Such a drawing is recognised from its labelled skeleton (six
or more legs, several of them ending above the root) and its rig is laid on the ground plane,
head (the top of the page) towards +Z and the drawn face up. The legs, which then lie flat on
the floor, are bent into a standing pose: the first segment rises from the body, the rest comes
down to the floor, and the posed mesh becomes the rest pose the motion library animates.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.kinematics import pose_numpy
from pipeline.rigging.assemble import joint_names
from pipeline.types import Mesh, Rig, Skeleton

_LEG = ("leg_upper", "leg_lower", "foot")
MIN_LEGS = 6              # fewer legs radiating (a lizard, a person with raised arms) stay upright
TIPS_ABOVE = 2            # legs ending above the root, i.e. pointing up the page
TIP_MARGIN = 0.1          # ... by this fraction of the size
FEMUR_RISE = np.radians(30)   # the first leg segment climbs this much from the body
MAX_DROP = np.radians(75)     # the rest of the leg comes down at most this steeply
# Body clearance as a fraction of the median leg length (a spider's belly hangs low).
MIN_CLEARANCE, MAX_CLEARANCE = 0.12, 0.3

# Drawing plane → ground plane: (x, y, z) ↦ (−x, z, y). The page's up becomes forward (+Z), the
# drawn face (+Z, towards whoever drew it) looks up (+Y). Seen from above, the page's right is
# the creature's right, which faces +Z on the −X side; det = +1, so it is a rotation.
LAY_FLAT = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


def leg_chains(labels: list[str], parents: np.ndarray) -> list[list[int]]:
    """Joint chains of the legs, from the joint leaving the body to the tip."""
    children: list[list[int]] = [[] for _ in labels]
    for j in range(1, len(labels)):
        children[int(parents[j])].append(j)
    out = []
    for j in range(1, len(labels)):
        if labels[j] not in _LEG or labels[int(parents[j])] in _LEG:
            continue
        chain = [j]
        while nxt := [c for c in children[chain[-1]] if labels[c] in _LEG]:
            chain.append(nxt[0])
        out.append(chain)
    return out


def is_top_view(skeleton: Skeleton) -> bool:
    """Is this drawing (skeleton still on the X–Y plane, Y up the page) seen from above?"""
    legs = leg_chains(skeleton.labels, skeleton.parents)
    if len(legs) < MIN_LEGS:
        return False
    P = skeleton.rest_positions.astype(np.float64)
    size = max(float(np.ptp(P, axis=0).max()), 1e-9)
    above = sum(P[c[-1], 1] > P[0, 1] + TIP_MARGIN * size for c in legs)
    return above >= TIPS_ABOVE


def lay_flat(rig: Rig) -> Rig:
    """The rig of a top-view drawing turned onto the ground plane (see `LAY_FLAT`).

    Sides were read as for a front view; seen from above, a limb's side is simply the side of
    the body it lies on (+X is the left of a creature facing +Z), so they are read again and the
    joints renamed. Z is centred on the root so the creature starts at the origin; heights are
    left to `stand_on_legs`.
    """
    sk = rig.skeleton
    shift = np.array([0.0, 0.0, -float(sk.rest_positions[0] @ LAY_FLAT[2])])
    verts = rig.mesh.vertices.astype(np.float64) @ LAY_FLAT.T + shift
    joints = sk.rest_positions.astype(np.float64) @ LAY_FLAT.T + shift
    sides = [side if side == "center" else ("left" if joints[j, 0] >= joints[0, 0] else "right")
             for j, side in enumerate(sk.sides)]
    m = rig.mesh
    skel = Skeleton(joint_names(list(sk.labels), sides), sk.parents.copy(), joints, list(sk.labels), sides)
    return Rig(Mesh(verts, m.faces, m.uv, m.texture, m.colors), skel, rig.skin_indices,
               rig.skin_weights, None, rig.morphology, rig.morphology_confidence)


def standing_rotations(rest: np.ndarray, legs: list[list[int]]) -> np.ndarray:
    """(J, 3) joints of a creature lying flat (legs on y = const), leg chains → (J, 3) local
    axis-angle rotations that stand it on its legs.

    Each leg's first segment (hip → knee) rises by `FEMUR_RISE` about the horizontal axis across
    the leg; the rest turns down by β so that every tip reaches the same floor, a clearance h
    below the hips: knee height h + L1·sin(rise) = L2·sin β. h is the largest clearance every
    leg can reach at `MAX_DROP`, kept within [MIN, MAX]_CLEARANCE of the median leg length.
    """
    rot = np.zeros_like(rest, dtype=np.float64)
    legs = [c for c in legs if len(c) >= 3]
    axes: list[np.ndarray] = []
    upper: list[float] = []
    lower: list[float] = []
    for c in legs:
        d = rest[c[-1]] - rest[c[0]]
        d[1] = 0.0
        a = np.cross(d, [0.0, 1.0, 0.0])            # rotating about it by +θ raises the leg
        a = a / max(np.linalg.norm(a), 1e-12)
        axes.append(a)
        # Only the parts of the segments across the axis rise or fall when turned about it.
        for seg, out in ((rest[c[1]] - rest[c[0]], upper), (rest[c[-1]] - rest[c[1]], lower)):
            out.append(float(np.linalg.norm(seg - (seg @ a) * a)))
    if not legs:
        return rot
    L1, L2 = np.array(upper), np.array(lower)
    median = float(np.median(L1 + L2))
    reach = L2 * np.sin(MAX_DROP) - L1 * np.sin(FEMUR_RISE)
    h = float(np.clip(reach.min(), MIN_CLEARANCE * median, MAX_CLEARANCE * median))
    for c, a, l1, l2 in zip(legs, axes, L1, L2):
        drop = float(np.arcsin(np.clip((h + l1 * np.sin(FEMUR_RISE)) / max(l2, 1e-9), 0.0, 1.0)))
        drop = min(drop, MAX_DROP)
        rot[c[0]] = a * FEMUR_RISE
        rot[c[1]] = -a * (FEMUR_RISE + drop)
    return rot


def stand_on_legs(rig: Rig) -> Rig:
    """A rig lying flat (`lay_flat`) posed standing on its legs, the pose baked in as its rest,
    lowest point on y = 0. Skin weights are unchanged (they were computed on the flat drawing,
    where every leg is clear of the body)."""
    sk = rig.skeleton
    rest = sk.rest_positions.astype(np.float64)
    rot = standing_rotations(rest, leg_chains(sk.labels, sk.parents))
    J = sk.num_joints
    verts, G = pose_numpy(rig, rot[None], np.zeros((1, 3)), np.zeros((1, J, 3)), dtype=torch.float64)
    verts, joints = verts[0], G[0, :, :3, 3]
    lift = np.array([0.0, -float(verts[:, 1].min()), 0.0])
    m = rig.mesh
    skel = Skeleton(list(sk.names), sk.parents.copy(), joints + lift, list(sk.labels), list(sk.sides))
    return Rig(Mesh(verts + lift, m.faces, m.uv, m.texture, m.colors), skel, rig.skin_indices,
               rig.skin_weights, None, rig.morphology, rig.morphology_confidence)
