"""`retarget`: a BVH clip + a rig → a `MotionInit`, the same container the text path makes, so
the optimize stage runs the same physics clean-up (planted feet, ground, range of motion) on it.

How the rig is driven (in the rig's axes, after `source.resample`):

* **Root**: the source root's rotation relative to its rest pose; its path scaled by the ratio of
  leg lengths (hip to ankle), starting where the rig stands, lifted so that the lowest vertex of
  the clip touches y = 0.
* **Limbs** (legs, arms, wings, fins; matched by kind, side and front/hind): each rig bone points
  where the source limb points at the same fraction of its length, so differences of rest pose
  (T-pose, A-pose, the drawing's pose) and of bone count do not matter. The end joint (foot,
  hand) bends against the bone before it as the source's does.
* **Torso, neck, head and tail**: bent as the source bends them relative to its rest pose, so a
  drawing's own posture (a tilted head, a tail drawn upright) is kept.
* Joints with no counterpart (ears, hair, an extra limb) follow their parent rigidly.

Bones are aimed with the smallest rotation from where the parent carries them, so twist comes
from the parent. Shapes: T frames, J rig joints, S source joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.bvh import BvhClip
from pipeline.kinematics import forward_kinematics, pose_numpy
from pipeline.motion.body import Body, Limb, analyse_body
from pipeline.motion.mocap.source import SourceLimb, SourceSkeleton, analyse_source, resample
from pipeline.motion.nurbs import clamped_uniform_knots, fit_nurbs, seam_rows
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion
from pipeline.types import Rig

PLANTED_HEIGHT = 0.06    # a foot within this × leg length of its lowest height ...
PLANTED_SPEED = 0.5      # ... moving slower than this × leg length per second is planted
LOOP_TOLERANCE = 0.1     # rad: a clip whose last pose is this close to its first one loops


@dataclass
class Segment:
    """Rig joints (a parent-to-child chain) driven by source joints (a chain too); ``absolute``:
    copy the source's bone directions (limbs), else its bending relative to rest (torso, tail)."""

    target: list[int]
    source: list[int]
    absolute: bool
    name: str


def retarget(clip: BvhClip, rig: Rig, options: AnimateOptions, morphology: str | None = None,
             source_name: str = "motion.bvh") -> MotionInit:
    """The clip's motion on ``rig`` at ``options.frames`` frames of ``options.fps`` (the clip is
    held at its last frame if shorter). Raises ``motion_unmappable`` when no limb of the rig
    finds a counterpart in the clip."""
    src = analyse_source(clip)
    morph = morphology or options.morphology or rig.morphology
    body = analyse_body(rig, morph)
    T, fps = options.frames, options.fps
    segments, notes = match_segments(src, body, rig)
    if not any(s.absolute for s in segments):
        raise InputError("motion_unmappable", "no leg, arm or tail of the rig has a counterpart in "
                         "the BVH skeleton", field="motion")
    delta, pos = resample(src, T, fps)
    scale = _scale(src, body, rig)
    W = aim_rig(rig, body, src, segments, delta, pos)
    local = local_rotations(W, rig.skeleton.parents)
    rot = continuous_axis_angle(local)                                       # (T, J, 3)
    planted = contacts(src, body, segments, pos, fps)
    root = root_path(rig, src, pos, rot, scale, body.contact_joints, planted)
    cyclic = _loops(local, root, body)
    nurbs = fit_motion(rot, root, cyclic)
    action = classify(root, planted, body, T, fps)
    up = "XYZ"[int(np.argmax(np.abs(src.pose_basis[1])))]
    notes = [f"motion capture {source_name}: {clip.num_frames} frames at {clip.fps:.0f} fps, "
             f"{'+' if src.pose_basis[1].max() > 0 else '-'}{up} up, scaled ×{scale:.3g}"] + notes
    spec = ActionSpec(action, confidence=1.0, evidence=[f"motion capture {source_name}"])
    mapped = ", ".join(s.name for s in segments)
    return MotionInit(spec, nurbs, ContactSchedule(body.contact_joints, planted), cyclic, notes, T,
                      int(fps), morph, action, program=None,
                      spans=[{"start": 0, "end": T - 1, "verb": action, "layers": []}],
                      interpretation=f"motion capture {source_name} retargeted ({mapped})")


# ----------------------------------------------------------------------------- matching


def match_segments(src: SourceSkeleton, body: Body, rig: Rig) -> tuple[list[Segment], list[str]]:
    """Which source chain drives which rig chain, and notes on what found no counterpart."""
    segments: list[Segment] = []
    notes: list[str] = []
    head = _rig_head_path(body, rig)
    if head and src.head_path:
        segments.append(Segment(head, src.head_path, False, "torso"))
    quadruped_rig = any(l.front for l in body.legs)
    for limb in body.limbs:
        match = _source_limb(src, limb, quadruped_rig)
        side = "" if limb.side == "center" else f"{limb.side} "
        name = f"{side}{'front ' if limb.front else ''}{limb.kind}"
        if match is None:
            notes.append(f"the motion has no {name}: it follows the body")
            continue
        if limb.kind == "tail":
            # the tail hangs from the pelvis through spine joints the torso path does not drive
            tgt = _path(rig, limb.joints[-1])
            tgt = tgt[_branch_index(tgt, head):]
            srcp = src.path_to(match.joints[-1])
            srcp = srcp[_branch_index(srcp, src.head_path):]
            segments.append(Segment(tgt, srcp, False, "tail"))
        else:
            segments.append(Segment(list(limb.joints), list(match.joints), True, name))
    return segments, notes


def _rig_head_path(body: Body, rig: Rig) -> list[int]:
    ends = body.head or body.neck or body.spine
    return _path(rig, ends[0]) if ends else []


def _path(rig: Rig, joint: int) -> list[int]:
    path = [joint]
    while rig.skeleton.parents[path[-1]] >= 0:
        path.append(int(rig.skeleton.parents[path[-1]]))
    return path[::-1]


def _branch_index(path: list[int], other: list[int]) -> int:
    """Index in ``path`` of its last joint shared with ``other`` (where it branches off)."""
    k = 0
    while k + 1 < len(path) and k + 1 < len(other) and path[k + 1] == other[k + 1]:
        k += 1
    return k


def _source_limb(src: SourceSkeleton, limb: Limb, quadruped_rig: bool) -> SourceLimb | None:
    """The source limb for a rig limb: same kind and side; front legs of a four-legged rig from
    the source's front legs (its arms for a biped source), a biped's legs from hind legs."""
    def pick(kind: str, front: bool | None) -> SourceLimb | None:
        cands = [l for l in src.limbs if l.kind == kind and (front is None or l.front == front)]
        same = [l for l in cands if l.side == limb.side] or (cands if limb.side == "center" else [])
        return same[0] if same else None

    if limb.kind == "leg":
        if quadruped_rig:
            if src.quadruped:
                return pick("leg", limb.front)
            return pick("arm", None) if limb.front else pick("leg", None)
        return pick("leg", False if src.quadruped else None)
    if limb.kind == "arm" and src.quadruped:
        return pick("arm", None) or pick("leg", True)
    if limb.kind == "tail":
        return pick("tail", None) or next(iter(src.limbs_of("tail")), None)
    return pick(limb.kind, None)


def _scale(src: SourceSkeleton, body: Body, rig: Rig) -> float:
    """Rig lengths per source length: by leg length when both have legs, else by height."""
    if body.legs and src.leg_length > 0:
        return float(np.mean([l.length for l in body.legs]) / src.leg_length)
    height = float(np.ptp(src.rest[:, 1]))
    return body.height / height if height > 0 else 1.0


# ----------------------------------------------------------------------------- aiming


def _chain_params(points: np.ndarray) -> np.ndarray:
    """(n, 3) chain joints → (n,) arc length fractions in [0, 1]."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=-1)
    total = seg.sum()
    if total <= 1e-12:
        return np.linspace(0.0, 1.0, len(points))
    return np.concatenate([[0.0], np.cumsum(seg) / total])


def _point_at(points: np.ndarray, params: np.ndarray, u: float) -> np.ndarray:
    """Chain positions (T, n, 3) with fractions (n,) → (T, 3) point at fraction ``u``."""
    k = int(np.clip(np.searchsorted(params, u, side="right") - 1, 0, len(params) - 2))
    span = params[k + 1] - params[k]
    a = 0.0 if span <= 1e-12 else (u - params[k]) / span
    return (1 - a) * points[:, k] + a * points[:, k + 1]


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T, 3), (T, 3) unit vectors → (T, 3, 3) the smallest rotations taking a onto b."""
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    opposite = c < -1 + 1e-9
    R = np.eye(3) + K + (K @ K) / np.where(opposite, 1.0, 1 + c)[..., None, None]
    if opposite.any():   # half a turn about any axis perpendicular to a
        p = np.cross(a[opposite], [1.0, 0.0, 0.0])
        small = np.linalg.norm(p, axis=-1) < 1e-6
        p[small] = np.cross(a[opposite][small], [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p, axis=-1, keepdims=True)
        R[opposite] = 2 * p[:, :, None] * p[:, None, :] - np.eye(3)
    return R


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12), n[..., 0] > 1e-9


def aim_rig(rig: Rig, body: Body, src: SourceSkeleton, segments: list[Segment], delta: np.ndarray,
            pos: np.ndarray) -> np.ndarray:
    """World rotations (T, J, 3, 3) of the rig's joints (see module doc). delta: (T, S, 3, 3)
    source rotations from rest; pos: (T, S, 3) source positions."""
    sk = rig.skeleton
    T, J = delta.shape[0], sk.num_joints
    rest = sk.rest_positions.astype(np.float64)
    offsets = sk.rest_offsets.astype(np.float64)
    aims: dict[int, tuple[int, np.ndarray]] = {}      # joint → (child, desired direction (T, 3))
    leaf_of: dict[int, tuple[int, int]] = {}          # joint → source (joint, joint before it)
    for seg in segments:
        t_par = _chain_params(rest[seg.target])
        s_par = _chain_params(src.rest[seg.source])
        s_pts = pos[:, seg.source]                                          # (T, n, 3)
        s_rest = src.rest[seg.source][None]
        for k in range(len(seg.target) - 1):
            j, c = seg.target[k], seg.target[k + 1]
            if j == 0:
                continue   # the root turns with the source's root
            d_now = _point_at(s_pts, s_par, t_par[k + 1]) - _point_at(s_pts, s_par, t_par[k])
            if seg.absolute:
                aims[j] = (c, d_now)
            else:
                d_rest = (_point_at(s_rest, s_par, t_par[k + 1]) - _point_at(s_rest, s_par, t_par[k]))
                e0, _ = _unit(np.broadcast_to(d_rest, d_now.shape))
                e1, ok = _unit(d_now)
                bend = min_rotation(e0, np.where(ok[:, None], e1, e0))
                aims[j] = (c, np.einsum("tij,j->ti", bend, offsets[c]))
        leaf_of[seg.target[-1]] = (seg.source[-1], seg.source[-2] if len(seg.source) > 1 else -1)
    W = np.empty((T, J, 3, 3))
    W[:, 0] = delta[:, 0]
    for j in range(1, J):
        p = int(sk.parents[j])
        if j in aims:
            c, want = aims[j]
            have, _ = _unit(np.einsum("tij,j->ti", W[:, p], offsets[c]))
            want, ok = _unit(want)
            turn = min_rotation(have, np.where(ok[:, None], want, have))
            W[:, j] = turn @ W[:, p]
        elif j in leaf_of:    # the source's bend at its end joint (ankle, wrist, head)
            end, before = leaf_of[j]
            if before < 0:
                W[:, j] = delta[:, end]
            else:
                W[:, j] = W[:, p] @ np.swapaxes(delta[:, before], -1, -2) @ delta[:, end]
        else:
            W[:, j] = W[:, p]
    return W


def local_rotations(W: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """World rotations (T, J, 3, 3) → local (relative to the parent) rotations (T, J, 3, 3)."""
    local = W.copy()
    par = np.asarray(parents)[1:]
    local[:, 1:] = np.swapaxes(W[:, par], -1, -2) @ W[:, 1:]
    return local


def continuous_axis_angle(R: np.ndarray) -> np.ndarray:
    """Rotations (T, J, 3, 3) → axis-angle (T, J, 3) continuous over time: quaternion signs
    chosen frame to frame, then the logarithm (angles may pass π instead of jumping)."""
    from scipy.spatial.transform import Rotation  # noqa: PLC0415

    T, J = R.shape[:2]
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(T, J, 4)     # x, y, z, w
    q[0] = np.where(q[0, :, 3:] < 0, -q[0], q[0])
    for t in range(1, T):
        q[t] = np.where((q[t] * q[t - 1]).sum(-1, keepdims=True) < 0, -q[t], q[t])
    xyz, w = q[..., :3], q[..., 3]
    s = np.linalg.norm(xyz, axis=-1)
    theta = 2 * np.arctan2(s, w)
    factor = np.where(s < 1e-9, 2.0 / np.where(np.abs(w) < 1e-12, 1.0, w), theta / np.maximum(s, 1e-12))
    return xyz * factor[..., None]


# ----------------------------------------------------------------------------- root, contacts


def root_path(rig: Rig, src: SourceSkeleton, pos: np.ndarray, rot: np.ndarray, scale: float,
              feet: list[int], planted: np.ndarray) -> np.ndarray:
    """(T, 3) root translation (added to the rig's rest root position).

    Over the ground, a step moves the root against the rig's own planted feet (those planted at
    both ends of the step), so they stay put whatever the rig's proportions; a step with no
    planted foot takes the source root's step × ``scale``. Up and down, the source root's height
    × ``scale``; then the whole clip is lifted or lowered so that its lowest vertex touches y = 0.
    """
    T = rot.shape[0]
    source_step = np.diff(pos[:, 0], axis=0) * scale                       # (T−1, 3)
    body = joint_positions(rig, rot, np.zeros((T, 3)))                       # root at rest
    root = np.zeros((T, 3))
    for t in range(1, T):
        both = planted[t] & planted[t - 1]
        if both.any():
            cols = [feet[k] for k in np.nonzero(both)[0]]
            step = -(body[t, cols] - body[t - 1, cols]).mean(0)
        else:
            step = source_step[t - 1]
        root[t, [0, 2]] = root[t - 1, [0, 2]] + step[[0, 2]]
    root[:, 1] = (pos[:, 0, 1] - src.rest[0, 1]) * scale
    verts, _ = pose_numpy(rig, rot, root, np.zeros(rot.shape))
    root[:, 1] -= float(verts[:, :, 1].min())
    return root


def joint_positions(rig: Rig, rot: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(T, J, 3) joint world positions of a motion (forward kinematics, no offsets)."""
    sk = rig.skeleton
    with torch.no_grad():
        G = forward_kinematics(torch.as_tensor(rot), torch.as_tensor(root),
                               torch.zeros(rot.shape, dtype=torch.float64),
                               torch.as_tensor(sk.rest_offsets, dtype=torch.float64), sk.parents)
    return G[..., :3, 3].numpy()


def contacts(src: SourceSkeleton, body: Body, segments: list[Segment], pos: np.ndarray,
             fps: float) -> np.ndarray:
    """(T, n_feet) bool planted flags of the rig's feet, read from the source: a foot is planted
    while the lowest point of its source foot (the ankle and everything below it: toes, end
    site) is near that point's lowest height and moves slowly over the ground. pos: (T, S, 3)."""
    T = pos.shape[0]
    feet = body.contact_joints
    planted = np.zeros((T, len(feet)), bool)
    L = max(src.leg_length, 1e-9)
    source_end = {seg.target[-1]: seg.source[-1] for seg in segments if seg.absolute}
    parents = src.clip.parents
    for col, foot in enumerate(feet):
        end = source_end.get(foot)
        if end is None:
            continue
        below = [j for j in range(src.clip.num_joints) if _descends(parents, j, end)]
        y = pos[:, below, 1]                                            # (T, n)
        lowest = np.argmin(y, axis=1)
        point = pos[np.arange(T), np.asarray(below)[lowest]]             # (T, 3)
        low = point[:, 1] - y.min() < PLANTED_HEIGHT * L
        xz = pos[:, below][:, :, [0, 2]]
        speed = np.linalg.norm(np.gradient(xz, axis=0), axis=-1).min(1) * fps
        planted[:, col] = low & (speed < PLANTED_SPEED * L)
    return planted


def _descends(parents: np.ndarray, j: int, ancestor: int) -> bool:
    while j >= 0:
        if j == ancestor:
            return True
        j = int(parents[j])
    return False


def _loops(local: np.ndarray, root: np.ndarray, body: Body) -> bool:
    """Whether the clip's last pose matches its first (rotations and root height)."""
    if len(local) < 3:
        return False
    rel = np.swapaxes(local[0], -1, -2) @ local[-1]                        # (J, 3, 3)
    angle = np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    return bool(angle.max() < LOOP_TOLERANCE and
                abs(root[-1, 1] - root[0, 1]) < 0.05 * max(body.leg_length, 1e-6))


def fit_motion(rot: np.ndarray, root: np.ndarray, cyclic: bool) -> NurbsMotion:
    """Cubic NURBS (unit weights) through the dense motion: one control point per frame (at least
    12), so the optimiser starts from the capture's detail; fewer would round off the root's
    stop-and-go over planted feet and make them slide."""
    T, J = rot.shape[:2]
    N = int(min(T, max(12, T)))
    knots = clamped_uniform_knots(N)
    cons = [(row, 0.0) for row in seam_rows(T)] if cyclic else []
    ctrl = fit_nurbs(rot.transpose(1, 0, 2), np.ones((J, N)), knots, cons)      # (J, N, 3)
    root_ctrl = fit_nurbs(root[None], np.ones((1, N)), knots)[0]                 # (N, 3)
    return NurbsMotion.from_arrays(ctrl, np.ones((J, N)), root_ctrl, np.ones(N), knots)


def classify(root: np.ndarray, planted: np.ndarray, body: Body, frames: int, fps: float) -> str:
    """A verb for the report: run / walk by the root's ground speed in leg lengths per second,
    jump when every foot leaves the ground for a while, else idle."""
    L = max(body.leg_length, 1e-6)
    seconds = max((frames - 1) / fps, 1e-6)
    speed = float(np.linalg.norm(root[-1, [0, 2]] - root[0, [0, 2]])) / seconds / L
    airborne = planted.shape[1] > 0 and int((~planted.any(1)).sum()) >= max(3, frames // 10)
    if airborne and np.ptp(root[:, 1]) > 0.15 * L:
        return "jump"
    if speed > 2.0:
        return "run"
    if speed > 0.25:
        return "walk"
    return "idle"
