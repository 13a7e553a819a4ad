"""Feet that may stay planted: a pose or a transition that moves two planted feet differently
would drag one of them, so only the feet moving with the steadiest one stay planted."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.motion.body import Body
from pipeline.motion.library.base import Design


def joint_positions(body: Body, rot: np.ndarray) -> np.ndarray:
    """(T, J, 3) root-relative joint positions of rotations (T, J, 3) on the body's rest pose."""
    T, J = rot.shape[:2]
    R = Rotation.from_rotvec(rot.reshape(-1, 3)).as_matrix().reshape(T, J, 3, 3)
    world = np.zeros((T, J, 3, 3))
    pos = np.zeros((T, J, 3))
    world[:, 0] = R[:, 0]
    for j in range(1, J):
        p = int(body.parents[j])
        world[:, j] = world[:, p] @ R[:, j]
        pos[:, j] = pos[:, p] + world[:, p] @ (body.rest[j] - body.rest[p])
    return pos


CONTACT_DRIFT = 0.004    # fraction of the body height a planted foot may move per frame against another


def replan_contacts(body: Body, design: Design, start: int, stop: int) -> None:
    """Inside frames [start, stop) of a transition keep planted only the feet that move with the
    steadiest planted foot: two planted feet whose legs blend differently would be dragged."""
    if design.planted.shape[1] < 2 or stop - start < 2:
        return
    feet = joint_positions(body, design.rot[start:stop])[:, body.contact_joints][:, :, [0, 2]]   # (W, C, 2)
    planted = design.planted[start:stop]
    steps = np.diff(feet, axis=0)                                                              # (W-1, C, 2)
    still = np.where(planted[1:] & planted[:-1], np.linalg.norm(steps, axis=-1), np.inf)
    for t in range(len(steps)):
        cols = np.nonzero(np.isfinite(still[t]))[0]
        if len(cols) < 2:
            continue
        anchor = cols[np.argmin(still[t, cols])]
        drift = np.linalg.norm(steps[t, cols] - steps[t, anchor], axis=-1)
        for c, d in zip(cols, drift):
            if d > CONTACT_DRIFT * body.height:
                design.planted[start + t, c] = design.planted[start + t + 1, c] = False


