"""Quality measures of an initial motion (used by the tests and bench/motion_init.py)."""

from __future__ import annotations

import numpy as np

from pipeline.kinematics import pose_numpy
from pipeline.motion.types import MotionInit
from pipeline.types import Rig


def seam_error(rot: np.ndarray) -> float:
    """Loop seam error of (T, J, 3) rotations: max(|Φ0 − Φ_{T−1}|, |(Φ1 − Φ0) − (Φ_{T−1} − Φ_{T−2})|)."""
    pose = np.abs(rot[0] - rot[-1]).max()
    vel = np.abs((rot[1] - rot[0]) - (rot[-1] - rot[-2])).max()
    return float(max(pose, vel))


def rom_ratio(rot: np.ndarray, limits: np.ndarray, root_heading_free: bool = True) -> float:
    """Largest |rotation| / limit over frames and joints. The root's turn about +Y is a heading
    (spin, walking in a circle), not a joint bend, so its Y component is left out by default."""
    mag = np.linalg.norm(rot, axis=-1)                          # (T, J)
    if root_heading_free:
        mag[:, 0] = np.linalg.norm(rot[:, 0, [0, 2]], axis=-1)
    return float((mag / limits[None]).max())


def foot_skate(joints: np.ndarray, contact_joints: list[int], planted: np.ndarray) -> float:
    """Largest horizontal step (metres per frame) of a foot planted at both ends of the step."""
    if not contact_joints:
        return 0.0
    feet = joints[:, contact_joints][:, :, [0, 2]]
    step = np.linalg.norm(feet[1:] - feet[:-1], axis=-1)           # (T-1, n)
    both = planted[1:] & planted[:-1]
    return float(step[both].max()) if both.any() else 0.0


def antiphase_error(a: np.ndarray, b: np.ndarray, cycles: int) -> float:
    """|lag − half cycle| / half cycle, where lag maximises the circular cross-correlation of two
    (T,) periodic signals (frame T−1 repeats frame 0, so T−1 samples are used)."""
    a, b = a[:-1] - a[:-1].mean(), b[:-1] - b[:-1].mean()
    n = len(a)
    corr = [float(np.dot(a, np.roll(b, -k))) for k in range(n)]
    period = n / cycles
    lag = int(np.argmax(corr)) % period
    half = period / 2
    return float(abs(lag - half) / half)


def evaluate_init(rig: Rig, init: MotionInit) -> dict[str, float]:
    """The checks of one initial motion: seam (rad), ROM ratio, skate (fraction of leg length per
    frame), frame-0 ground gap (fraction of height), deepest penetration (fraction of height),
    left/right anti-phase error of the first leg pair (fraction of half a cycle, NaN without)."""
    from pipeline.motion.body import analyse_body  # noqa: PLC0415

    m = init.motion_params()
    verts, G = pose_numpy(rig, m.rot, m.root, m.offsets)
    body = analyse_body(rig, init.morphology)
    height = max(rig.mesh.height, 1e-6)
    out = {
        "seam": seam_error(m.rot) if init.cyclic else float("nan"),
        "rom": rom_ratio(m.rot, rig.skeleton.rom_limits()),
        "skate": foot_skate(G[:, :, :3, 3], init.contacts.foot_joints, init.contacts.planted)
        / max(body.leg_length, 1e-6),
        "ground0": float(abs(verts[0, :, 1].min())) / height,
        "penetration": float(max(0.0, -verts[..., 1].min())) / height,
        "travel": float(np.linalg.norm(m.root[-1, [0, 2]] - m.root[0, [0, 2]])),
        "antiphase": float("nan"),
    }
    hind = [l for l in body.legs if not l.front]
    left = sorted([l for l in hind if l.sign > 0], key=lambda l: l.order)
    right = sorted([l for l in hind if l.sign < 0], key=lambda l: l.order)
    if init.cyclic and left and right and init.action.action in ("walk", "run", "crawl"):
        cycles = _cycles_of(m.rot[:, left[0].joints[0], 0])
        out["antiphase"] = antiphase_error(m.rot[:, left[0].joints[0], 0], m.rot[:, right[0].joints[0], 0], cycles)
    return out


def _cycles_of(signal: np.ndarray) -> int:
    """Dominant whole number of cycles of a periodic (T,) signal."""
    spec = np.abs(np.fft.rfft(signal[:-1] - signal[:-1].mean()))
    return max(1, int(np.argmax(spec[1:]) + 1))
