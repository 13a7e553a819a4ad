"""Containers of the motion initialisation: what the prompt asked for, the NURBS motion, the
foot-contact schedule, and the bundle the init stage saves (`MotionInit`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.errors import ShapeError
from pipeline.io.jsonio import dumps
from pipeline.motion.nurbs import evaluate_nurbs, sample_times
from pipeline.motion.spec import DIRECTIONS, ActionSpec  # noqa: F401 (re-exported)
from pipeline.types import MotionParams, Skeleton


@dataclass
class ContactSchedule:
    """Which foot joints should be planted at each frame.

    foot_joints: n_feet joint indices; planted: (T, n_feet) bool.
    """

    foot_joints: list[int]
    planted: np.ndarray

    def __post_init__(self) -> None:
        self.foot_joints = [int(j) for j in self.foot_joints]
        self.planted = np.asarray(self.planted, dtype=bool)
        if self.planted.ndim != 2 or self.planted.shape[1] != len(self.foot_joints):
            raise ShapeError(f"planted: expected (T, {len(self.foot_joints)}), got {self.planted.shape}")

    @classmethod
    def none(cls, frames: int) -> "ContactSchedule":
        return cls([], np.zeros((frames, 0), dtype=bool))


@dataclass
class NurbsMotion:
    """Joint rotations and root translation as cubic NURBS over normalised time s ∈ [0, 1].

    rot_ctrl: (J, N, 3) axis-angle control points; rot_weights: (J, N) > 0;
    root_ctrl: (N, 3); root_weights: (N,) > 0; knots: (N + 4,) clamped, shared by all curves.
    Fields are torch tensors (numpy input is converted); pass tensors with ``requires_grad`` to
    optimise them — `evaluate` is differentiable with respect to all four.
    """

    rot_ctrl: torch.Tensor
    rot_weights: torch.Tensor
    root_ctrl: torch.Tensor
    root_weights: torch.Tensor
    knots: torch.Tensor
    degree: int = 3

    @classmethod
    def from_arrays(cls, rot_ctrl: np.ndarray, rot_weights: np.ndarray, root_ctrl: np.ndarray,
                    root_weights: np.ndarray, knots: np.ndarray) -> "NurbsMotion":
        """From numpy arrays of the shapes above (float32 tensors, no gradient)."""
        def tensor(a: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a), dtype=torch.float32)

        return cls(tensor(rot_ctrl), tensor(rot_weights), tensor(root_ctrl), tensor(root_weights),
                   tensor(knots))

    def __post_init__(self) -> None:
        for name in ("rot_ctrl", "rot_weights", "root_ctrl", "root_weights", "knots"):
            v = getattr(self, name)
            if not isinstance(v, torch.Tensor):
                setattr(self, name, torch.as_tensor(np.asarray(v), dtype=torch.float32))
        J, N = self.rot_ctrl.shape[:2]
        expect = {"rot_ctrl": (J, N, 3), "rot_weights": (J, N), "root_ctrl": (N, 3),
                  "root_weights": (N,), "knots": (N + self.degree + 1,)}
        for name, shape in expect.items():
            if tuple(getattr(self, name).shape) != shape:
                raise ShapeError(f"{name}: expected {shape}, got {tuple(getattr(self, name).shape)}")
        with torch.no_grad():
            if (self.rot_weights <= 0).any() or (self.root_weights <= 0).any():
                raise ShapeError("NURBS weights must be strictly positive")

    @property
    def num_joints(self) -> int:
        return self.rot_ctrl.shape[0]

    @property
    def num_ctrl(self) -> int:
        return self.rot_ctrl.shape[1]

    def evaluate(self, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample at s_t = t/(T−1): returns rot (T, J, 3) and root (T, 3)."""
        s = torch.as_tensor(sample_times(frames), dtype=self.rot_ctrl.dtype)
        rot = evaluate_nurbs(self.rot_ctrl, self.rot_weights, self.knots, s, self.degree)   # (J, T, 3)
        root = evaluate_nurbs(self.root_ctrl, self.root_weights, self.knots, s, self.degree)  # (T, 3)
        return rot.transpose(0, 1), root

    def to_motion_params(self, frames: int) -> MotionParams:
        """Sampled motion with zero local offsets (δ⁽⁰⁾ = 0), as numpy `MotionParams`."""
        with torch.no_grad():
            rot, root = self.evaluate(frames)
        return MotionParams(rot.numpy(), root.numpy(), np.zeros(rot.shape, np.float32))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k).detach().cpu().numpy().astype(np.float32)
                for k in ("rot_ctrl", "rot_weights", "root_ctrl", "root_weights", "knots")}


@dataclass
class MotionInit:
    """Output of `init_motion`: the initial motion the optimiser refines.

    frames/fps: the sampling the motion was designed for (T, fps); morphology: the body class the
    action was generated for; cyclic: whether joint rotations loop (frame 0 == frame T−1);
    program: the prompt's motion program (`MotionProgram.to_dict`); spans: frames [start, end]
    and verbs of each performed segment; interpretation: what was performed, in words;
    root_limit: the root's orientation range (radians) the program needs beyond the rig's ROM
    (lying flat, rolling over), None when the rig's limit holds.
    """

    action: ActionSpec
    nurbs: NurbsMotion
    contacts: ContactSchedule
    cyclic: bool
    notes: list[str] = field(default_factory=list)
    frames: int = 48
    fps: int = 24
    morphology: str = "biped"
    requested_action: str = ""
    program: dict | None = None
    spans: list[dict] = field(default_factory=list)
    interpretation: str = ""
    root_limit: float | None = None

    def rom_limits(self, skeleton: Skeleton) -> np.ndarray:
        """(J,) float32 ROM limits the optimiser holds this motion to: the skeleton's, the root's
        widened to ``root_limit``."""
        limits = skeleton.rom_limits().copy()
        if self.root_limit is not None:
            limits[0] = max(float(limits[0]), self.root_limit)
        return limits

    def motion_params(self) -> MotionParams:
        return self.nurbs.to_motion_params(self.frames)

    def summary(self) -> dict:
        """JSON-able description (what init.json and the report carry)."""
        return {
            "action": self.action.to_dict(), "requested_action": self.requested_action,
            "morphology": self.morphology, "cyclic": self.cyclic, "notes": list(self.notes),
            "frames": self.frames, "fps": self.fps, "foot_joints": self.contacts.foot_joints,
            "num_ctrl": self.nurbs.num_ctrl, "degree": self.nurbs.degree,
            "program": self.program, "spans": self.spans, "interpretation": self.interpretation,
            "root_limit": self.root_limit,
        }

    def save(self, path: str | Path) -> None:
        """One .npz: the NURBS arrays, the contact schedule and the JSON summary (key ``meta``)."""
        arrays = self.nurbs.arrays()
        with open(path, "wb") as fh:  # a file object: np.savez would append ".npz" to other names
            payload: dict[str, Any] = {
                **arrays, "planted": self.contacts.planted,
                "foot_joints": np.asarray(self.contacts.foot_joints, dtype=np.int64),
                "meta": np.array(dumps(self.summary()))}
            np.savez(fh, **payload)

    @classmethod
    def load(cls, path: str | Path) -> "MotionInit":
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            nurbs = NurbsMotion(z["rot_ctrl"], z["rot_weights"], z["root_ctrl"], z["root_weights"],
                                z["knots"], degree=int(meta.get("degree", 3)))
            contacts = ContactSchedule(z["foot_joints"].tolist(), z["planted"])
        return cls(ActionSpec.from_dict(meta["action"]), nurbs, contacts, bool(meta["cyclic"]),
                   list(meta["notes"]), int(meta["frames"]), int(meta["fps"]), meta["morphology"],
                   meta.get("requested_action", ""), meta.get("program"), list(meta.get("spans", [])),
                   meta.get("interpretation", ""), meta.get("root_limit"))
