"""A motion capture skeleton understood: each joint's label and side, its limbs, its paths from
the pelvis to the head and to the tail, its up and forward axes, and its motion resampled to the
job's frame rate in the rig's frame (+Y up, facing +Z, left +X).

Labels come from the bone names (`names.bone_role`); a file whose names say nothing falls back
on the rig's geometric labelling. The axes come from the body, not from a convention: up points
from the feet to the pelvis, left from the right side's joints to the left side's, forward is
left × up; each is snapped to the nearest signed file axis (files are axis-aligned). Rest
directions are measured in the rest pose's axes and motion in the posed axes, so a file whose
root channels carry a constant tilt (a Z-up export of a Y-up skeleton) still comes out upright.

Shapes: F file frames, T job frames, S source joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import InputError
from pipeline.io.bvh import BvhClip
from pipeline.motion.mocap.names import bone_role

_FAMILIES = {"leg": ("leg_upper", "leg_lower", "foot"), "arm": ("arm_upper", "arm_lower", "hand"),
             "wing": ("wing",), "fin": ("fin",), "tail": ("tail",)}
_FAMILY_OF = {label: kind for kind, labels in _FAMILIES.items() for label in labels}


@dataclass
class SourceLimb:
    """kind: leg | arm | wing | fin | tail; side; joints: from the limb's first moving joint
    (the hip, not a pelvis bone before it) to its end joint (ankle, wrist); front: a front leg."""

    kind: str
    side: str
    joints: list[int]
    front: bool = False

    @property
    def end(self) -> int:
        return self.joints[-1]


@dataclass
class SourceSkeleton:
    """The file's skeleton in the rig's conventions.

    labels/sides: per joint; limbs; head_path: joints from the root to the head (or the last
    spine joint); rest_basis/pose_basis: (3, 3) rows = the file's left, up and forward axes in the
    rest pose and in the motion; rest: (S, 3) rest positions in the rig's axes (file units);
    quadruped: four legs (or arms that reach the ground); leg_length: mean hip-to-ankle length.
    """

    clip: BvhClip
    labels: list[str]
    sides: list[str]
    limbs: list[SourceLimb]
    head_path: list[int]
    rest_basis: np.ndarray
    pose_basis: np.ndarray
    rest: np.ndarray
    quadruped: bool
    leg_length: float
    notes: list[str] = field(default_factory=list)

    def limbs_of(self, kind: str) -> list[SourceLimb]:
        return [l for l in self.limbs if l.kind == kind]

    def path_to(self, joint: int) -> list[int]:
        """Joints from the root to ``joint``, both included."""
        path = [joint]
        while self.clip.parents[path[-1]] >= 0:
            path.append(int(self.clip.parents[path[-1]]))
        return path[::-1]


def analyse_source(clip: BvhClip) -> SourceSkeleton:
    """Labels, limbs, axes and scale of a BVH skeleton; ``motion_unmappable`` when it has no
    limbs and no spine to drive a rig with."""
    labels, sides, ends = _labels(clip)
    parents = clip.parents
    rest_file = clip.rest_positions()
    limbs = _limbs(labels, sides, parents)
    if not limbs:
        raise InputError("motion_unmappable", "the BVH skeleton has no legs, arms or tail that its "
                         "joint names or shape identify; nothing can drive the rig", field="motion")
    _, world = clip.world_transforms()
    rest_basis = _basis(rest_file[None], limbs, sides, rest_file)
    pose_basis = _basis(world, limbs, sides, rest_file)
    rest = rest_file @ rest_basis.T
    legs = [l for l in limbs if l.kind == "leg"]
    leg_length = float(np.mean([_chain_length(rest, parents, l.joints) for l in legs])) if legs else 0.0
    quadruped = _mark_front_legs(limbs, ends, rest, labels)
    head = [j for j, lab in enumerate(labels) if lab == "head"] or \
        [j for j, lab in enumerate(labels) if lab in ("neck", "spine")]
    skeleton = SourceSkeleton(clip, labels, sides, limbs, [], rest_basis, pose_basis, rest,
                              quadruped, leg_length)
    if head:
        skeleton.head_path = skeleton.path_to(head[0])
    return skeleton


def _labels(clip: BvhClip) -> tuple[list[str], list[str], list[str | None]]:
    roles = [bone_role(n) for n in clip.names]
    labels = [r.label or "other" for r in roles]
    named = sum(r.label is not None for r in roles)
    if named < max(4, clip.num_joints // 3):
        from pipeline.rigging.labels import label_skeleton  # noqa: PLC0415
        from pipeline.types import Skeleton  # noqa: PLC0415

        # Names say nothing: label the rest pose by its shape, as an uploaded rig would be.
        geo = label_skeleton(Skeleton([f"j{j}" for j in range(clip.num_joints)], clip.parents,
                                      clip.rest_positions()))
        return list(geo.labels), list(geo.sides), [None] * clip.num_joints
    labels[0] = "root"
    sides = [r.side or "center" for r in roles]
    for j in range(1, clip.num_joints):      # an end site or unsided child inherits its side
        if roles[j].side is None:
            sides[j] = sides[int(clip.parents[j])] if labels[j] not in ("spine", "neck", "head",
                                                                        "tail") else "center"
    return labels, sides, [r.end for r in roles]


def _limbs(labels: list[str], sides: list[str], parents: np.ndarray) -> list[SourceLimb]:
    """Chains of one family, started where a joint of the family hangs from one of another."""
    J = len(labels)
    children: list[list[int]] = [[] for _ in range(J)]
    for j in range(1, J):
        children[int(parents[j])].append(j)
    out = []
    for j in range(1, J):
        kind = _FAMILY_OF.get(labels[j])
        if kind is None or _FAMILY_OF.get(labels[int(parents[j])]) == kind:
            continue
        family = _FAMILIES[kind]
        chain = [j]
        while True:
            nxt = [c for c in children[chain[-1]] if labels[c] in family]
            if not nxt:
                break
            chain.append(nxt[0])
        out.append(SourceLimb(kind, sides[j], _trim(chain, labels, family)))
    return out


def _trim(chain: list[int], labels: list[str], family: tuple[str, ...]) -> list[int]:
    """From the last joint with the family's first label (a hip after a pelvis bone, the arm
    after a clavicle) to the first joint with its last label (the ankle, not the toes)."""
    if len(family) == 1:
        return chain
    ends = [k for k, j in enumerate(chain) if labels[j] == family[-1]]
    stop = ends[0] if ends else len(chain) - 1
    uppers = [k for k, j in enumerate(chain[:stop]) if labels[j] == family[0]]
    start = uppers[-1] if uppers else 0
    return chain[start:stop + 1]


def _chain_length(pos: np.ndarray, parents: np.ndarray, chain: list[int]) -> float:
    return float(sum(np.linalg.norm(pos[c] - pos[int(parents[c])]) for c in chain[1:]))


_AXES = np.concatenate([np.eye(3), -np.eye(3)])


def _snap(v: np.ndarray, exclude: np.ndarray | None = None) -> np.ndarray:
    """The signed coordinate axis nearest to ``v`` (not parallel to ``exclude``)."""
    scores = _AXES @ v
    if exclude is not None:
        scores[np.abs(_AXES @ exclude) > 0.5] = -np.inf
    return _AXES[int(np.argmax(scores))]


def _basis(world: np.ndarray, limbs: list[SourceLimb], sides: list[str],
           rest_file: np.ndarray) -> np.ndarray:
    """(3, 3) rows: the file's left, up and forward axes, from joint positions (F, S, 3) averaged
    over frames: up from the feet to the pelvis (or along the spine), left across the sides."""
    feet = [l.end for l in limbs if l.kind == "leg"]
    centre = world[:, 0]
    if feet:
        up_raw = (centre - world[:, feet].mean(1)).mean(0)
    else:
        up_raw = np.array([0.0, 1.0, 0.0])   # no legs: assume the common Y-up
    up = _snap(up_raw)
    left_joints = [j for j, s in enumerate(sides) if s == "left"]
    right_joints = [j for j, s in enumerate(sides) if s == "right"]
    if left_joints and right_joints:
        left_raw = (world[:, left_joints].mean(1) - world[:, right_joints].mean(1)).mean(0)
        left_raw = left_raw - up * (left_raw @ up)
        left = _snap(left_raw, exclude=up) if np.linalg.norm(left_raw) > 1e-9 else _default_left(up)
    else:
        left = _default_left(up)
    forward = np.cross(left, up)
    return np.stack([left, up, forward])


def _default_left(up: np.ndarray) -> np.ndarray:
    return np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.5 else np.array([0.0, 0.0, 1.0])


def _mark_front_legs(limbs: list[SourceLimb], ends: list[str | None], rest: np.ndarray,
                     labels: list[str]) -> bool:
    """Set ``front`` on the legs nearer the head; True when the body walks on four limbs (four
    legs, or two legs and two arms whose hands reach the ground, which then count as legs)."""
    legs = [l for l in limbs if l.kind == "leg"]
    arms = [l for l in limbs if l.kind == "arm"]
    root_height = rest[0, 1] - rest[:, 1].min()
    if len(legs) == 2 and len(arms) >= 2 and root_height > 0 and \
            all(rest[a.end, 1] - rest[:, 1].min() < 0.3 * root_height for a in arms):
        for arm in arms:
            arm.kind, arm.front = "leg", True
        return True
    if len(legs) < 4:
        return False
    named = [any(ends[j] for j in l.joints) for l in legs]
    if all(named):
        for l in legs:
            l.front = any(ends[j] == "front" for j in l.joints)
    else:
        z = np.array([rest[l.joints[0], 2] for l in legs])
        mid = 0.5 * (z.max() + z.min())
        for l, zz in zip(legs, z):
            l.front = bool(zz > mid)
    return True


# ----------------------------------------------------------------------------- motion


def resample(src: SourceSkeleton, frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The file's motion at the job's frames t_k = k / fps (k < frames), held at its last frame
    past its end: world rotation deltas from the rest pose (T, S, 3, 3) and world positions
    (T, S, 3), both in the rig's axes (file units). Rotations are blended between neighbouring
    file frames by normalised quaternion interpolation, positions linearly."""
    from scipy.spatial.transform import Rotation  # noqa: PLC0415

    R, P = src.clip.world_transforms()                                   # (F, S, 3, 3), (F, S, 3)
    F, S = P.shape[:2]
    B, B0 = src.pose_basis, src.rest_basis
    delta = B[None, None] @ R @ B0.T[None, None]                         # rest (rig axes) → posed
    pos = P @ B.T
    x = np.clip(np.arange(frames) / fps / src.clip.frame_time, 0.0, F - 1)
    i0 = np.floor(x).astype(int)
    i1 = np.minimum(i0 + 1, F - 1)
    a = (x - i0)[:, None]
    q = Rotation.from_matrix(delta.reshape(-1, 3, 3)).as_quat().reshape(F, S, 4)
    q0, q1 = q[i0], q[i1]
    q1 = np.where((q0 * q1).sum(-1, keepdims=True) < 0, -q1, q1)
    qt = (1 - a[..., None]) * q0 + a[..., None] * q1
    rot = Rotation.from_quat(qt.reshape(-1, 4)).as_matrix().reshape(frames, S, 3, 3)
    return rot, (1 - a[..., None]) * pos[i0] + a[..., None] * pos[i1]
