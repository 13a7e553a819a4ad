"""Clips: several motions of one rig in one job (idle, walk, jump …), one glTF animation each.

A job is rigged once; every clip then gets its own initial motion, optimisation and secondary
motion, and the render stage writes them all into one GLB sharing the skin. A clip's motion comes
from a *source*: ``"prompt"`` (text → procedural motion, `pipeline.motion.init_motion`) or any
other source registered in `MOTION_SOURCES` (motion capture registers ``"bvh"``).

Files: a clip's per-stage artifacts are named by `clip_file` (clip 0 keeps the one-clip names, so
a one-clip job's folder is what it always was). Root motion (`apply_root_motion`) turns a
travelling clip into one in place and measures the velocity an engine should move it by.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.config import AnimateOptions
    from pipeline.io.limits import InputLimits
    from pipeline.motion.types import MotionInit
    from pipeline.types import MotionParams, Rig

MAX_CLIPS = 10
MAX_CLIP_NAME_CHARS = 64
DEFAULT_CLIP_NAME = "animation"
FRAMES_RANGE = (8, 240)      # the same bounds as AnimateOptions.frames / .fps
FPS_RANGE = (8, 60)

RootMotion = Literal["travel", "in_place"]


class ClipSpec(BaseModel):
    """One clip of a job, as job.json stores it.

    frames / fps / root_motion: None means the job's options. source: where the motion comes from
    (a key of `MOTION_SOURCES`); motion: for a non-prompt source, its file relative to the job
    folder.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    prompt: str = ""
    frames: int | None = None
    fps: int | None = None
    root_motion: RootMotion | None = None
    source: str = "prompt"
    motion: str | None = None


# ----------------------------------------------------------------------------- validation


def _check_name(name: object, field: str) -> str:
    if not isinstance(name, str):
        raise InputError("invalid_clip", "a clip's name must be a string", field=field)
    name = unicodedata.normalize("NFC", name).strip()
    if not name:
        raise InputError("invalid_clip", "a clip's name is empty", field=field)
    if len(name) > MAX_CLIP_NAME_CHARS:
        raise InputError("invalid_clip", f"the clip name has {len(name)} characters; at most "
                         f"{MAX_CLIP_NAME_CHARS} are allowed", field=field)
    if any(unicodedata.category(c) in ("Cc", "Cf", "Cs", "Zl", "Zp") for c in name):
        raise InputError("invalid_clip", "a clip's name contains control or invisible characters",
                         field=field)
    return name


def _check_range(value: object, bounds: tuple[int, int], field: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not bounds[0] <= value <= bounds[1]:
        raise InputError("invalid_clip", f"{field.rsplit('.', 1)[-1]} must be an integer from "
                         f"{bounds[0]} to {bounds[1]}, got {value!r}", field=field)
    return value


def parse_clips(raw: object, limits: InputLimits | None = None) -> list[ClipSpec]:
    """Validate a user's clip list (a JSON array of objects) → ClipSpecs.

    Raises InputError: ``too_many_clips`` (none, or more than `MAX_CLIPS`), ``invalid_clip`` (not
    an object, unknown key, bad name / frames / fps / root_motion), ``duplicate_clip_name`` (names
    equal ignoring case), and the prompt codes for a prompt clip's prompt. ``field`` is
    ``clips[i].<key>``.
    """
    from pipeline.io.inputs import check_prompt  # noqa: PLC0415 (inputs imports this module's users)

    if not isinstance(raw, list):
        raise InputError("invalid_clip", "clips must be a JSON array of {name, prompt} objects",
                         field="clips")
    if not 1 <= len(raw) <= MAX_CLIPS:
        raise InputError("too_many_clips", f"a job has 1 to {MAX_CLIPS} clips, got {len(raw)}",
                         field="clips")
    clips: list[ClipSpec] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(raw):
        where = f"clips[{i}]"
        if not isinstance(item, dict):
            raise InputError("invalid_clip", "each clip is an object {name, prompt, frames?, fps?}",
                             field=where)
        name = _check_name(item.get("name"), f"{where}.name")
        key = name.casefold()
        if key in seen:
            raise InputError("duplicate_clip_name", f"clips {seen[key]} and {i} are both named "
                             f"{name!r}", field=f"{where}.name")
        seen[key] = i
        source = item.get("source", "prompt")
        prompt = item.get("prompt", "")
        if source == "prompt":
            try:
                prompt = check_prompt(prompt, limits)
            except InputError as exc:
                raise InputError(exc.code, exc.message, field=f"{where}.prompt") from None
        fields = {**item, "name": name, "prompt": prompt,
                  "frames": _check_range(item.get("frames"), FRAMES_RANGE, f"{where}.frames"),
                  "fps": _check_range(item.get("fps"), FPS_RANGE, f"{where}.fps")}
        try:
            clips.append(ClipSpec.model_validate(fields))
        except ValidationError as exc:
            first = exc.errors()[0]
            key_name = ".".join(str(p) for p in first["loc"])
            raise InputError("invalid_clip", f"{key_name}: {first['msg']}",
                             field=f"{where}.{key_name}") from None
    return clips


def clip_from_prompt(prompt: str) -> ClipSpec:
    """The one clip of a job given a single prompt (today's jobs)."""
    return ClipSpec(name=DEFAULT_CLIP_NAME, prompt=prompt)


def clip_from_motion(prompt: str, path: str) -> ClipSpec:
    """The one clip of a job given a BVH file (``path`` relative to the job folder)."""
    return ClipSpec(name=DEFAULT_CLIP_NAME, prompt=prompt, source="bvh", motion=path)


def job_clips(job: dict) -> list[ClipSpec]:
    """The clips of a job.json (one clip of its prompt or BVH for a folder written before clips)."""
    raw = job.get("clips")
    if not raw:
        if job.get("motion"):
            return [clip_from_motion(job.get("prompt", ""), f"input/{job['motion']}")]
        return [clip_from_prompt(job.get("prompt", ""))]
    return [ClipSpec.model_validate(c) for c in raw]


# ----------------------------------------------------------------------------- files and options


def clip_file(base: str, index: int) -> str:
    """The artifact name of clip ``index``'s ``base`` file: ``motion.npz`` for clip 0,
    ``motion_2.npz`` for clip 2 (artifact names are flat; see `store.artifacts.ARTIFACT_NAME`)."""
    if index == 0:
        return base
    stem, dot, ext = base.partition(".")
    return f"{stem}_{index}{dot}{ext}"


def clip_options(options: AnimateOptions, clip: ClipSpec) -> AnimateOptions:
    """The job's options with the clip's own frames / fps / root motion."""
    changes = {k: v for k, v in (("frames", clip.frames), ("fps", clip.fps),
                                 ("root_motion", clip.root_motion)) if v is not None}
    return options.with_updates(**changes) if changes else options


# ----------------------------------------------------------------------------- motion sources

MotionSource = Callable[["Rig", ClipSpec, "AnimateOptions", Path], "MotionInit"]


def prompt_motion_init(rig: Rig, clip: ClipSpec, options: AnimateOptions, workdir: Path) -> MotionInit:
    """Text → procedural initial motion (the prompt's motion program)."""
    from pipeline.motion import init_motion  # noqa: PLC0415

    return init_motion(rig, clip.prompt, options)


def bvh_motion_init(rig: Rig, clip: ClipSpec, options: AnimateOptions, workdir: Path) -> MotionInit:
    """A BVH clip retargeted onto the rig (`pipeline.motion.mocap`), read under the limits the
    job was accepted under."""
    import json  # noqa: PLC0415

    from pipeline.io.inputs import load_motion  # noqa: PLC0415
    from pipeline.io.limits import InputLimits  # noqa: PLC0415
    from pipeline.motion.mocap import retarget  # noqa: PLC0415

    if not clip.motion:
        raise InputError("invalid_clip", f"clip {clip.name!r} has no motion file", field="clips")
    job = json.loads((Path(workdir) / "job.json").read_text())
    limits = InputLimits.model_validate(job.get("limits") or {})
    motion = load_motion(Path(workdir) / clip.motion, limits)
    return retarget(motion, rig, options, source_name=Path(clip.motion).name)


MOTION_SOURCES: dict[str, MotionSource] = {"prompt": prompt_motion_init, "bvh": bvh_motion_init}


def register_motion_source(name: str, source: MotionSource) -> None:
    """Make ``name`` a valid `ClipSpec.source`: ``source(rig, clip, options, workdir)`` returns
    the clip's MotionInit with ``options.frames`` frames at ``options.fps``."""
    MOTION_SOURCES[name] = source


def clip_motion_init(rig: Rig, clip: ClipSpec, options: AnimateOptions, workdir: Path) -> MotionInit:
    """The initial motion of one clip, from its source, sampled at the clip's frames and fps."""
    source = MOTION_SOURCES.get(clip.source)
    if source is None:
        raise InputError("invalid_clip", f"unknown motion source {clip.source!r}; valid: "
                         f"{', '.join(sorted(MOTION_SOURCES))}", field="clips.source")
    return source(rig, clip, clip_options(options, clip), Path(workdir))


# ----------------------------------------------------------------------------- root motion


def root_path(rig: Rig, motion: MotionParams) -> np.ndarray:
    """World position of the root joint (the pelvis of a body) per frame: (T, 3)."""
    return rig.skeleton.rest_offsets[0][None] + motion.offsets[:, 0] + motion.root


def root_velocity(rig: Rig, motion: MotionParams, fps: float) -> np.ndarray:
    """Mean horizontal velocity of the root over the clip (3,), m/s; y is 0."""
    path = root_path(rig, motion)
    T = len(path)
    if T < 2:
        return np.zeros(3)
    v = (path[-1] - path[0]) * fps / (T - 1)
    return np.array([v[0], 0.0, v[2]], dtype=np.float64)


WANDER_LIMIT = 0.015     # of the character's height: an in-place root may sway this much


def apply_root_motion(rig: Rig, motion: MotionParams, mode: RootMotion, fps: float
                      ) -> tuple[MotionParams, np.ndarray]:
    """(motion as ``mode`` asks, the travelling clip's mean velocity (3,) in m/s).

    ``in_place`` takes the clip's mean velocity out of the root's horizontal path (x, z) and
    centres what is left over the origin: every vertex moves by the same −v·t, so a foot planted
    in the travelling clip stays planted on a ground moving at −v under the in-place one (what an
    engine does when it moves the character by the reported velocity). What is left is the
    root's sway within the clip; where it is wider than `WANDER_LIMIT` of the height (a jump
    that lands ahead, a walk in a circle), it is removed too and the root stays exactly over
    the origin. Height (the bob of a walk, a jump's arc) and every rotation stay. ``travel``
    returns the motion unchanged.
    """
    velocity = root_velocity(rig, motion, fps)
    if mode == "travel":
        return motion, velocity
    from pipeline.types import MotionParams  # noqa: PLC0415

    path = root_path(rig, motion).astype(np.float64)[:, [0, 2]]  # (T, 2) horizontal
    t = np.arange(len(path)) / fps
    sway = path - path[0] - t[:, None] * velocity[[0, 2]]        # (T, 2), 0 at both ends
    sway -= sway.mean(0)
    height = float(np.ptp(rig.mesh.vertices[:, 1])) or 1.0
    if np.abs(sway).max() > WANDER_LIMIT * height:
        sway[:] = 0.0
    root = motion.root.astype(np.float64).copy()
    root[:, [0, 2]] -= path - sway
    return MotionParams(motion.rot, root, motion.offsets), velocity
