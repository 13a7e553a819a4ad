"""Aiming a limb: the rotations that put a two-bone chain's tip at a target point (analytic
two-bone inverse kinematics in the rest pose), the helper behind clapping, reaching,
scratching, throwing and arm circles, whatever direction the drawing's arms rest in."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.motion.body import Body, Limb
from pipeline.motion.library.contacts import joint_positions  # noqa: F401 (re-exported)


def aim(v_from: np.ndarray, v_to: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) of the smallest rotation turning direction ``v_from`` onto ``v_to``."""
    a = v_from / max(np.linalg.norm(v_from), 1e-12)
    b = v_to / max(np.linalg.norm(v_to), 1e-12)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-9:
        if c > 0:
            return np.zeros(3)
        ortho = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return np.pi * ortho / np.linalg.norm(ortho)
    return axis / s * np.arctan2(s, c)


def elbow_joint(body: Body, limb: Limb) -> int:
    """The joint a limb bends at: its second joint, or in a longer chain (a drawing's arm can
    have several joints per bone) the first joint labelled as the lower bone, else the middle."""
    joints = limb.joints
    if len(joints) <= 3:
        return joints[min(1, len(joints) - 1)]
    lower = [j for j in joints[1:-1] if body.labels[j].endswith("_lower")]
    return lower[0] if lower else joints[len(joints) // 2]


def limb_points(body: Body, limb: Limb) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest positions (shoulder, elbow, tip) of a limb seen as two bones: the shoulder is its
    first joint, the elbow `elbow_joint`, the tip its last joint. A two-joint chain's tip is
    extrapolated by the length of its first bone; a one-joint limb has its elbow halfway."""
    rest = body.rest
    S = rest[limb.joints[0]]
    if len(limb.joints) >= 3:
        return S, rest[elbow_joint(body, limb)], rest[limb.end]
    if len(limb.joints) == 2:
        E = rest[limb.joints[1]]
        return S, E, E + (E - S)
    E = S + 0.5 * (rest[limb.end] - S + np.array([0.0, -1e-3, 0.0]))
    return S, E, 2 * E - S


def limb_reach(body: Body, limb: Limb) -> float:
    S, E, H = limb_points(body, limb)
    return float(np.linalg.norm(E - S) + np.linalg.norm(H - E))


def point_limb(body: Body, limb: Limb, target: np.ndarray, elbow_hint: np.ndarray) -> dict[int, np.ndarray]:
    """Axis-angle rotations {joint: (3,)} of the limb's shoulder and elbow (`limb_points`; in
    their parents' frames, the rest of the body at rest) that put its tip at ``target``
    (clamped to reach), the elbow bending towards ``elbow_hint``."""
    S, E, H = limb_points(body, limb)
    l1, l2 = float(np.linalg.norm(E - S)), float(np.linalg.norm(H - E))
    t = np.asarray(target, float) - S
    dist = float(np.clip(np.linalg.norm(t), abs(l1 - l2) + 1e-4, l1 + l2 - 1e-4))
    t_hat = t / max(np.linalg.norm(t), 1e-12)
    cos_a = np.clip((l1 ** 2 + dist ** 2 - l2 ** 2) / (2 * l1 * dist), -1.0, 1.0)
    perp = np.asarray(elbow_hint, float) - (np.asarray(elbow_hint, float) @ t_hat) * t_hat
    if np.linalg.norm(perp) < 1e-9:
        perp = np.cross(t_hat, [1.0, 0.0, 0.0])
    perp /= np.linalg.norm(perp)
    upper = cos_a * t_hat + np.sqrt(1 - cos_a ** 2) * perp
    elbow = S + l1 * upper
    fore = S + dist * t_hat - elbow
    r1 = aim(E - S, upper)
    M1 = Rotation.from_rotvec(r1).as_matrix()
    out = {limb.joints[0]: r1}
    if len(limb.joints) >= 2:   # the joints between shoulder and elbow stay at rest: M1 is the elbow's frame
        r2_world = aim(M1 @ (H - E), fore)
        out[elbow_joint(body, limb)] = M1.T @ r2_world
    return out


def pose_with(body: Body, rotations: dict[int, np.ndarray]) -> np.ndarray:
    """(J, 3) pose: zero rotations except ``rotations``."""
    p = np.zeros((body.num_joints, 3))
    for j, r in rotations.items():
        p[j] = r
    return p


def chest(body: Body) -> np.ndarray:
    """A point in front of the chest: between the shoulders, a little below them, forward by a
    third of an arm's reach."""
    arms = body.arms
    S = np.mean([body.rest[a.joints[0]] for a in arms], 0)
    reach = np.mean([limb_reach(body, a) for a in arms])
    return S + np.array([0.0, -0.15 * reach, 0.55 * reach])
