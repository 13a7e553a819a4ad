"""Procedural motion capture files for tests and benchmarks: a humanoid walk and a quadruped trot.

The motion is designed once in a canonical frame (metres, +Y up, the body faces +Z, its left is
+X) and written out in the conventions real files use: Mixamo names in centimetres with a T-pose
rest, CMU names in inches with +Z up, −Y forward and an A-pose rest (arms 45° down), a quadruped
with front legs named ``FrontLeft...``. The BVH text is written here with its own Euler
conversion, so a test of the reader does not check the reader against itself.

The root's path is derived from the feet: on every frame the lowest feet are the planted ones and
the root moves so that they stay put, so a generated clip has no foot skating to begin with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

# (key, parent key, offset in the canonical frame, metres). Keys ending in "_end" are End Sites.
_Bone = tuple[str, str | None, tuple[float, float, float]]


def _sided(side: float, bones: list[_Bone]) -> list[_Bone]:
    prefix = "l_" if side > 0 else "r_"
    out: list[_Bone] = []
    for key, parent, (x, y, z) in bones:
        par = parent if parent in ("hips", "spine2", "chest") else prefix + str(parent)
        out.append((prefix + key, par, (side * x, y, z)))
    return out


def humanoid_bones() -> list[_Bone]:
    bones: list[_Bone] = [
        ("hips", None, (0.0, 0.95, 0.0)), ("spine", "hips", (0.0, 0.10, 0.0)),
        ("spine1", "spine", (0.0, 0.12, 0.0)), ("spine2", "spine1", (0.0, 0.12, 0.0)),
        ("neck", "spine2", (0.0, 0.14, 0.0)), ("head", "neck", (0.0, 0.10, 0.0)),
        ("head_end", "head", (0.0, 0.18, 0.0))]
    for side in (1.0, -1.0):
        bones += _sided(side, [
            ("shoulder", "spine2", (0.05, 0.10, 0.0)), ("arm", "shoulder", (0.12, 0.0, 0.0)),
            ("forearm", "arm", (0.27, 0.0, 0.0)), ("hand", "forearm", (0.24, 0.0, 0.0)),
            ("hand_end", "hand", (0.10, 0.0, 0.0)),
            ("upleg", "hips", (0.09, -0.05, 0.0)), ("leg", "upleg", (0.0, -0.42, 0.0)),
            ("foot", "leg", (0.0, -0.40, 0.0)), ("toe", "foot", (0.0, -0.06, 0.12)),
            ("toe_end", "toe", (0.0, 0.0, 0.06))])
    return bones


def quadruped_bones() -> list[_Bone]:
    bones: list[_Bone] = [
        ("hips", None, (0.0, 0.62, -0.30)), ("spine", "hips", (0.0, 0.02, 0.25)),
        ("chest", "spine", (0.0, 0.02, 0.25)), ("neck", "chest", (0.0, 0.12, 0.12)),
        ("head", "neck", (0.0, 0.08, 0.12)), ("head_end", "head", (0.0, 0.0, 0.15)),
        ("tail1", "hips", (0.0, 0.02, -0.12)), ("tail2", "tail1", (0.0, -0.02, -0.15)),
        ("tail3", "tail2", (0.0, -0.04, -0.15)), ("tail_end", "tail3", (0.0, -0.04, -0.12))]
    for side in (1.0, -1.0):
        bones += _sided(side, [
            ("hind_upleg", "hips", (0.10, -0.05, 0.0)), ("hind_leg", "hind_upleg", (0.0, -0.25, 0.04)),
            ("hind_foot", "hind_leg", (0.0, -0.25, -0.06)), ("hind_toe", "hind_foot", (0.0, -0.05, 0.05)),
            ("hind_toe_end", "hind_toe", (0.0, 0.0, 0.04)),
            ("front_upleg", "chest", (0.10, -0.07, 0.05)), ("front_leg", "front_upleg", (0.0, -0.27, -0.02)),
            ("front_foot", "front_leg", (0.0, -0.25, 0.02)), ("front_toe", "front_foot", (0.0, -0.05, 0.04)),
            ("front_toe_end", "front_toe", (0.0, 0.0, 0.04))])
    return bones


def _side_names(left: dict[str, str]) -> dict[str, str]:
    """Names for both sides from the left ones (``Left`` → ``Right``, ``l`` prefix → ``r``)."""
    out = {}
    for key, name in left.items():
        out[key] = name
        if key.startswith("l_"):
            if "Left" in name:
                right = name.replace("Left", "Right")
            elif name.endswith(".L"):
                right = name[:-2] + ".R"
            else:
                right = "r" + name[1:]
            out["r_" + key[2:]] = right
    return out


MIXAMO_NAMES = _side_names({
    "hips": "mixamorig:Hips", "spine": "mixamorig:Spine", "spine1": "mixamorig:Spine1",
    "spine2": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head",
    "l_shoulder": "mixamorig:LeftShoulder", "l_arm": "mixamorig:LeftArm",
    "l_forearm": "mixamorig:LeftForeArm", "l_hand": "mixamorig:LeftHand",
    "l_upleg": "mixamorig:LeftUpLeg", "l_leg": "mixamorig:LeftLeg", "l_foot": "mixamorig:LeftFoot",
    "l_toe": "mixamorig:LeftToeBase"})
CMU_NAMES = _side_names({
    "hips": "hip", "spine": "lowerback", "spine1": "upperback", "spine2": "thorax",
    "neck": "lowerneck", "head": "head", "l_shoulder": "lclavicle", "l_arm": "lhumerus",
    "l_forearm": "lradius", "l_hand": "lwrist", "l_upleg": "lfemur", "l_leg": "ltibia",
    "l_foot": "lfoot", "l_toe": "ltoes"})
BLENDER_NAMES = _side_names({
    "hips": "pelvis", "spine": "spine", "spine1": "spine.001", "spine2": "chest", "neck": "neck",
    "head": "head", "l_shoulder": "shoulder.L", "l_arm": "upper_arm.L", "l_forearm": "forearm.L",
    "l_hand": "hand.L", "l_upleg": "thigh.L", "l_leg": "shin.L", "l_foot": "foot.L",
    "l_toe": "toe.L"})
QUADRUPED_NAMES = _side_names({
    "hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head",
    "tail1": "Tail1", "tail2": "Tail2", "tail3": "Tail3",
    "l_hind_upleg": "LeftUpLeg", "l_hind_leg": "LeftLeg", "l_hind_foot": "LeftFoot",
    "l_hind_toe": "LeftToe", "l_front_upleg": "FrontLeftUpLeg", "l_front_leg": "FrontLeftLeg",
    "l_front_foot": "FrontLeftFoot", "l_front_toe": "FrontLeftToe"})


def _rx(a: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("x", np.asarray(a, np.float64)[..., None]).as_matrix()


def _ry(a: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("y", np.asarray(a, np.float64)[..., None]).as_matrix()


def _rz(a: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("z", np.asarray(a, np.float64)[..., None]).as_matrix()


@dataclass
class CanonicalClip:
    """A designed motion in the canonical frame. keys/parents/offsets: the skeleton (offsets
    (J, 3) metres); rot: (T, J, 3, 3) local rotations; root: (T, 3) root positions; fps."""

    keys: list[str]
    parents: list[int]
    offsets: np.ndarray
    rot: np.ndarray
    root: np.ndarray
    fps: float
    feet: list[str]

    def world(self) -> np.ndarray:
        """(T, J, 3) joint positions."""
        T, J = self.rot.shape[:2]
        R = np.empty_like(self.rot)
        P = np.empty((T, J, 3))
        for j in range(J):
            p = self.parents[j]
            if p < 0:
                R[:, j], P[:, j] = self.rot[:, j], self.root
            else:
                R[:, j] = R[:, p] @ self.rot[:, j]
                P[:, j] = P[:, p] + (R[:, p] @ self.offsets[j][:, None])[..., 0]
        return P


def _skeleton(bones: list[_Bone]) -> tuple[list[str], list[int], np.ndarray]:
    keys = [b[0] for b in bones]
    parents = [keys.index(b[1]) if b[1] else -1 for b in bones]
    return keys, parents, np.array([b[2] for b in bones], np.float64)


def _plant_root(clip: CanonicalClip, planted_count: int) -> None:
    """Move the root so that the lowest ``planted_count`` feet stay where they are, and lift it
    so that the lowest foot point touches y = 0."""
    T = clip.rot.shape[0]
    rest_root = clip.root[0].copy()
    clip.root[:] = rest_root
    P = clip.world()
    feet = [clip.keys.index(k) for k in clip.feet]
    foot_y = P[:, feet, 1]
    root = np.tile(rest_root, (T, 1))
    for t in range(1, T):
        stance = np.argsort(foot_y[t])[:planted_count]
        step = P[t, [feet[s] for s in stance]] - P[t - 1, [feet[s] for s in stance]]
        root[t, [0, 2]] = root[t - 1, [0, 2]] - step[:, [0, 2]].mean(0)
    root[:, 1] -= P[:, :, 1].min(1)
    clip.root = root


def humanoid_walk(frames: int = 61, fps: float = 30.0, cycle_hz: float = 1.0) -> CanonicalClip:
    """Two strides a second: hips swing ±0.45 rad, knees bend in the swing, arms hang from the
    T-pose and swing against the legs, the torso counter-rotates."""
    keys, parents, offsets = _skeleton(humanoid_bones())
    t = np.arange(frames) / fps
    rot = np.tile(np.eye(3), (frames, len(keys), 1, 1))
    phase = 2 * np.pi * cycle_hz * t

    def put(key: str, R: np.ndarray) -> None:
        rot[:, keys.index(key)] = R

    for prefix, side, shift in (("l_", 1.0, 0.0), ("r_", -1.0, np.pi)):
        ph = phase + shift
        hip = -0.45 * np.sin(ph)                                   # negative X: thigh forward
        knee = 0.08 + 0.75 * np.clip(np.cos(ph - 0.3), 0, None) ** 1.5
        put(prefix + "upleg", _rx(hip))
        put(prefix + "leg", _rx(knee))
        put(prefix + "foot", _rx(-0.4 * (knee - 0.08) + 0.15 * np.sin(ph)))
        put(prefix + "arm", _rx(0.35 * np.sin(ph)) @ _rz(-side * 1.30 * np.ones_like(t)))
        put(prefix + "forearm", _ry(-side * (0.35 + 0.15 * np.sin(ph))))
    put("hips", _ry(0.12 * np.sin(phase)) @ _rz(0.04 * np.cos(2 * phase)))
    put("spine1", _ry(-0.15 * np.sin(phase)))
    put("neck", _ry(0.03 * np.sin(phase)))
    root = np.tile(offsets[0], (frames, 1))
    clip = CanonicalClip(keys, parents, offsets, rot, root, fps, ["l_toe", "r_toe"])
    _plant_root(clip, 1)
    return clip


def quadruped_trot(frames: int = 61, fps: float = 30.0, cycle_hz: float = 2.0) -> CanonicalClip:
    """A trot: diagonal legs together (left front with right hind), the tail wagging."""
    keys, parents, offsets = _skeleton(quadruped_bones())
    t = np.arange(frames) / fps
    rot = np.tile(np.eye(3), (frames, len(keys), 1, 1))
    phase = 2 * np.pi * cycle_hz * t

    def put(key: str, R: np.ndarray) -> None:
        rot[:, keys.index(key)] = R

    for prefix, shift in (("l_", 0.0), ("r_", np.pi)):
        for end, extra in (("front", 0.0), ("hind", np.pi)):
            ph = phase + shift + extra
            swing = np.clip(np.cos(ph - 0.3), 0, None) ** 1.5
            put(f"{prefix}{end}_upleg", _rx(-0.35 * np.sin(ph)))
            put(f"{prefix}{end}_leg", _rx((-0.6 if end == "front" else 0.6) * swing))
            put(f"{prefix}{end}_foot", _rx((0.4 if end == "front" else -0.3) * swing))
    put("spine", _rx(0.03 * np.sin(2 * phase)))
    put("tail1", _ry(0.35 * np.sin(phase)))
    put("tail2", _ry(0.25 * np.sin(phase - 0.8)))
    put("head", _rx(0.05 * np.sin(2 * phase)))
    root = np.tile(offsets[0], (frames, 1))
    clip = CanonicalClip(keys, parents, offsets, rot, root, fps,
                         ["l_front_toe", "r_front_toe", "l_hind_toe", "r_hind_toe"])
    _plant_root(clip, 2)
    return clip


# ----------------------------------------------------------------------------- writing

Y_UP = np.eye(3)
# Canonical (left, up, forward) → a Z-up file whose character faces −Y (Blender's convention).
Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def a_pose(clip: CanonicalClip, degrees: float = 45.0) -> CanonicalClip:
    """The same motion over a rest pose with the arms lowered by ``degrees`` (an A-pose): the arm
    bones' offsets are rotated, and the rotations compensated so the posed body is unchanged."""
    offsets = clip.offsets.copy()
    rot = clip.rot.copy()
    for prefix, side in (("l_", 1.0), ("r_", -1.0)):
        if prefix + "arm" not in clip.keys:
            continue
        A = _rz(np.radians(-side * degrees))
        top = clip.keys.index(prefix + "arm")
        below = [j for j in range(len(clip.keys)) if _descends(clip.parents, j, top) and j != top]
        rot[:, top] = rot[:, top] @ A.T
        for j in below:
            offsets[j] = A @ offsets[j]
            if not clip.keys[j].endswith("_end"):
                rot[:, j] = A @ rot[:, j] @ A.T
    return CanonicalClip(clip.keys, clip.parents, offsets, rot, clip.root.copy(), clip.fps, clip.feet)


def _descends(parents: list[int], j: int, ancestor: int) -> bool:
    while j >= 0:
        if j == ancestor:
            return True
        j = parents[j]
    return False


def to_bvh(clip: CanonicalClip, names: dict[str, str], basis: np.ndarray = Y_UP, scale: float = 1.0,
           order: str = "ZXY") -> str:
    """BVH text of ``clip`` with joint ``names`` (by key), axes ``basis`` (canonical → file),
    lengths × ``scale`` and rotation channels in ``order``."""
    T, J = clip.rot.shape[:2]
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(clip.parents):
        if p >= 0:
            children[p].append(j)
    rot_file = basis[None, None] @ clip.rot @ basis.T[None, None]
    root_file = (basis @ clip.root.T).T * scale
    chan_rot = " ".join(f"{a}rotation" for a in order)
    lines, columns = ["HIERARCHY"], []

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        off = basis @ clip.offsets[j] * scale
        key = clip.keys[j]
        if key.endswith("_end"):
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}",
                          f"{pad}}}"])
            return
        lines.append(f"{pad}{'ROOT' if clip.parents[j] < 0 else 'JOINT'} {names[key]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        euler = Rotation.from_matrix(rot_file[:, j]).as_euler(order, degrees=True)
        if clip.parents[j] < 0:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {chan_rot}")
            columns.append(root_file)
        else:
            lines.append(f"{pad}\tCHANNELS 3 {chan_rot}")
        columns.append(euler)
        for c in children[j]:
            emit(c, depth + 1)
        lines.append(f"{pad}}}")

    emit(0, 0)
    values = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / clip.fps:.6f}"]
    lines += [" ".join(f"{v:.5f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def mixamo_walk() -> str:
    """A humanoid walk: Mixamo names, centimetres, +Y up, T-pose, ZXY channels."""
    return to_bvh(humanoid_walk(), MIXAMO_NAMES, Y_UP, 100.0, "ZXY")


def cmu_walk() -> str:
    """The same walk: CMU names, inches, +Z up and −Y forward, A-pose, ZYX channels."""
    return to_bvh(a_pose(humanoid_walk()), CMU_NAMES, Z_UP, 1 / 0.0254, "ZYX")


def quadruped_trot_bvh() -> str:
    """A quadruped trot: hind legs named like a biped's, front legs ``FrontLeft...``, metres."""
    return to_bvh(quadruped_trot(), QUADRUPED_NAMES, Y_UP, 1.0, "ZXY")
