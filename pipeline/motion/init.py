"""`init_motion`: prompt + rig → the procedural base motion projected onto cubic NURBS."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.kinematics import RigTensors
from pipeline.motion.body import Body, analyse_body
from pipeline.motion.compose import compose
from pipeline.motion.feasibility import feasible_action
from pipeline.motion.grounding import derive_root, fit_root_steps, pose_root_free
from pipeline.motion.library import Design
from pipeline.motion.nurbs import (
    clamped_uniform_knots,
    evaluate_nurbs,
    fit_nurbs,
    rational_basis,
    sample_times,
    seam_rows,
)
from pipeline.motion.program import MotionProgram, Segment
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion
from pipeline.types import Rig

CONTACT_WEIGHT = 5.0   # w ≫ 1 on lower-limb control points during contact
TORSO_WEIGHT = 2.0     # moderate on root / spine / neck
LOW_CONFIDENCE = 0.35
ROM_MARGIN = 0.95      # keep the initial motion a little inside every joint limit


def init_motion(rig: Rig, prompt: str, options: AnimateOptions) -> MotionInit:
    """The initial motion of ``rig`` for ``prompt``.

    The prompt becomes a motion program (`pipeline.motion.program`), composed segment by
    segment (`pipeline.motion.compose`). ``options.action`` / ``options.morphology`` override
    what the prompt and the rig say; ``options.frames`` / ``options.fps`` set the sampling;
    ``options.no_motion_init`` returns the rest pose (still a valid NURBS motion). Raises
    InputError ``prompt_empty`` / ``prompt_too_long`` for a bad prompt and ``invalid_options``
    for an unknown action override.
    """
    program = resolve_program(prompt, options)
    spec = program.main
    morphology = options.morphology or rig.morphology
    body = analyse_body(rig, morphology)
    T, fps = options.frames, options.fps
    notes: list[str] = []
    if spec.confidence < LOW_CONFIDENCE:
        notes.append(f"prompt not understood (confidence {spec.confidence:.2f}); using '{spec.action}'")
    if options.no_motion_init:
        notes.append("motion initialisation disabled: rest pose")
        return MotionInit(spec, rest_nurbs(rig.skeleton.num_joints, T),
                          ContactSchedule(body.contact_joints, np.ones((T, len(body.contact_joints)), bool)),
                          True, notes, T, fps, morphology, spec.action, program=program.to_dict(),
                          spans=[{"start": 0, "end": T - 1, "verb": "rest", "layers": []}],
                          interpretation="rest pose (motion initialisation disabled)")
    action, _ = feasible_action(body, spec.action)
    performed = replace(spec, action=action)
    design, spans, compose_notes = compose(body, program, T, fps)
    notes += list(dict.fromkeys(compose_notes))
    nurbs = project(rig, body, design)
    seconds = [(sp.end - sp.start) / fps for sp in spans]
    performed_program = MotionProgram([Segment(sp.spec, sp.layers, seg.weight) for sp, seg in
                                       zip(spans, program.segments)], program.main, program.unused,
                                      program.negated, program.main_verb)
    return MotionInit(performed, nurbs, ContactSchedule(body.contact_joints, design.planted),
                      design.cyclic, notes, T, fps, morphology, spec.action, program=program.to_dict(),
                      spans=[sp.to_dict() for sp in spans], interpretation=performed_program.describe(seconds),
                      root_limit=design.root_limit)


def resolve_program(prompt: str, options: AnimateOptions) -> MotionProgram:
    """The prompt's motion program; with ``options.action`` a single segment of that action."""
    from pipeline.motion.program import parse_program  # noqa: PLC0415

    if options.action is None:
        return parse_program(prompt)
    return MotionProgram.single(resolve_action(prompt, options))


def resolve_action(prompt: str, options: AnimateOptions) -> ActionSpec:
    """Parse the prompt; an ``options.action`` override replaces the action (the prompt's speed,
    intensity and direction words still apply, and the prompt may then be empty)."""
    from pipeline.motion.prompt import ACTIONS, parse_prompt  # noqa: PLC0415

    if options.action is None:
        return parse_prompt(prompt)
    action = options.action.strip().lower()
    if action not in ACTIONS:
        raise InputError("invalid_options", f"unknown action {options.action!r}; valid: {', '.join(ACTIONS)}",
                         field="options.action")
    base = parse_prompt(prompt, use_model=False) if prompt and prompt.strip() else ActionSpec(action)
    return replace(base, action=action, confidence=1.0, evidence=base.evidence + ["options.action override"])


def num_control_points(frames: int, cycles: int, cyclic: bool, turning: bool = False) -> int:
    """K + 1: eight control points per cycle (enough for the gait waveform to within a few mm at
    the feet), 20 for one-off actions, at least 12, at most T. Turning gaits get 20 per cycle:
    the body turns only while a single foot is planted, and that stop-and-go heading needs the
    resolution to keep double-support feet from being dragged round."""
    n = (20 if turning else 8) * cycles + 4 if cyclic or turning else 20
    return int(min(frames, max(12, n)))


def rest_nurbs(num_joints: int, frames: int) -> NurbsMotion:
    N = num_control_points(frames, 1, True)
    return NurbsMotion.from_arrays(np.zeros((num_joints, N, 3)), np.ones((num_joints, N)), np.zeros((N, 3)),
                                   np.ones(N), clamped_uniform_knots(N))


def control_weights(body: Body, design: Design, knots: np.ndarray) -> np.ndarray:
    """(J, N) rational weights: CONTACT_WEIGHT on leg joints at control points whose Greville
    time falls in a planted frame of that leg's foot, TORSO_WEIGHT on the torso, 1 elsewhere."""
    T = design.rot.shape[0]
    N = len(knots) - 4
    greville = np.array([knots[k + 1:k + 4].mean() for k in range(N)])
    frame = np.clip(np.round(greville * (T - 1)).astype(int), 0, T - 1)
    W = np.ones((body.num_joints, N))
    for j, label in enumerate(body.labels):
        if label in ("root", "spine", "neck"):
            W[j] = TORSO_WEIGHT
    for col, foot in enumerate(body.contact_joints):
        leg = body.leg_of_contact(foot)
        if leg is None:
            continue
        contact = design.planted[frame, col]
        for j in leg.joints:
            W[j, contact] = CONTACT_WEIGHT
    return W


STANCE_FIT_WEIGHT = 100.0   # fit leg joints more tightly where their foot is planted


def _fit_rotations(rot: np.ndarray, W: np.ndarray, knots: np.ndarray, cyclic: bool,
                   sample_weights: np.ndarray) -> np.ndarray:
    T = rot.shape[0]
    cons = [(row, 0.0) for row in seam_rows(T)] if cyclic else []
    return fit_nurbs(rot.transpose(1, 0, 2), W, knots, cons, sample_weights=sample_weights)  # (J, N, 3)


def stance_sample_weights(body: Body, design: Design) -> np.ndarray:
    """(J, T) least-squares weights: STANCE_FIT_WEIGHT on the joints of a leg (and on the torso
    carrying it) at the frames its foot is planted, so fitting errors land in the swing, where
    they cannot make a planted foot slide."""
    T = design.rot.shape[0]
    sw = np.ones((body.num_joints, T))
    for col, foot in enumerate(body.contact_joints):
        leg = body.leg_of_contact(foot)
        joints = list(leg.joints) if leg else [foot]
        j = int(body.parents[joints[0]]) if joints[0] else -1
        while j >= 0:            # the chain up to the root moves the foot too
            joints.append(j)
            j = int(body.parents[j])
        for j in joints:
            sw[j, design.planted[:, col]] = STANCE_FIT_WEIGHT
    return sw


def _evaluate(ctrl: np.ndarray, W: np.ndarray, knots: np.ndarray, T: int) -> np.ndarray:
    out = evaluate_nurbs(torch.as_tensor(ctrl), torch.as_tensor(W), knots, sample_times(T))
    return out.numpy()


def _limit_rom(ctrl: np.ndarray, W: np.ndarray, knots: np.ndarray, T: int, limits: np.ndarray) -> np.ndarray:
    """Scale each joint's control points (scaling the curve exactly, the rational basis being fixed)
    so that no sample exceeds ROM_MARGIN × its limit; the root's heading (Y) is exempt."""
    rot = _evaluate(ctrl, W, knots, T)                                  # (J, T, 3)
    mag = np.linalg.norm(rot, axis=-1).max(1)
    mag[0] = np.linalg.norm(rot[0][:, [0, 2]], axis=-1).max()
    scale = np.minimum(1.0, ROM_MARGIN * limits / np.maximum(mag, 1e-12))
    ctrl = ctrl * scale[:, None, None]
    if scale[0] < 1.0:   # undo the scaling of the heading
        ctrl[0, :, 1] /= scale[0]
    return ctrl


def rom_limits(rig: Rig, root_limit: float | None) -> np.ndarray:
    """(J,) joint limits of the rig, the root's widened to ``root_limit`` when the motion
    program asks for it (lying flat, rolling over)."""
    limits = rig.skeleton.rom_limits().astype(np.float64)
    if root_limit is not None:
        limits[0] = max(limits[0], root_limit)
    return limits


def project(rig: Rig, body: Body, design: Design) -> NurbsMotion:
    """Fit the dense design onto NURBS, then derive and fit the root translation from the fitted
    rotations, so the root matches exactly the motion the optimiser starts from."""
    T = design.rot.shape[0]
    rot = design.rot.copy()
    rot[:, 0, 1] += design.heading
    N = design.num_ctrl or num_control_points(T, design.cycles, design.cyclic,
                                              turning=bool(np.ptp(design.heading) > 0))
    knots = clamped_uniform_knots(N)
    W = control_weights(body, design, knots)
    limits = rom_limits(rig, design.root_limit)
    ctrl = _fit_rotations(rot, W, knots, design.cyclic, stance_sample_weights(body, design))
    ctrl = _limit_rom(ctrl, W, knots, T, limits)
    rot_fit = _evaluate(ctrl, W, knots, T).transpose(1, 0, 2)          # (T, J, 3)
    rt = RigTensors.from_rig(rig, dtype=torch.float64)
    joints, lowest = pose_root_free(rt, rot_fit, rig.skin_indices, rig.skin_weights)
    root = derive_root(joints, lowest, body.contact_joints, design.planted, design.flight_step,
                       design.air, design.heading, design.cyclic)
    w_root = np.ones((1, N))
    first = np.zeros(T); first[0] = 1.0
    loop = seam_rows(T)[0]
    cons = [(first, root[0][None]), (loop, (root[-1] - root[0])[None])]
    root_ctrl = fit_nurbs(root[None], w_root, knots, cons)[0]
    R = rational_basis(w_root, knots, sample_times(T))[0]               # (T, N)
    root_ctrl[:, [0, 2]] = fit_root_steps(R, joints, body.contact_joints, design.planted,
                                          np.diff(root[:, [0, 2]], axis=0), root[0, [0, 2]])
    root_fit = _evaluate(root_ctrl, w_root[0], knots, T)
    root_ctrl[:, 1] -= lowest[0] + root_fit[0, 1]        # frame 0's lowest vertex exactly on y = 0
    return NurbsMotion.from_arrays(ctrl, W, root_ctrl, w_root[0], knots)
