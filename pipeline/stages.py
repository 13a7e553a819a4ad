"""The four stages of a job — init, optimize, secondary, render — as artifact-in, artifact-out
functions over one job directory. Used by the CLI (in-process) and the Celery tasks (one task
per stage).

Job directory layout:
  job.json            prompt, clips, options, input limits, input kind and checksums
                      (`prepare_job_dir`)
  input/upload.<ext>  the user's drawing or mesh; input/mask.img and input/motion.bvh when given
  <artifacts>         see `stage_outputs`: the rig is made once, then each clip (`pipeline.clips`)
                      has its own init / motion / secondary files and the render stage writes
                      them all into one GLB, one preview and one report
  .stages/<s>.json    completion marker: input fingerprint, seconds, artifact names

A stage is done when its marker exists with the fingerprint of its current inputs; running a
done stage is a no-op, so a retried or redelivered task is harmless. Every artifact is written
to a temporary name and renamed, and the marker is written last, so a worker killed mid-stage
leaves either nothing or whole files, never a marker for partial outputs.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from pipeline.clips import ClipSpec, apply_root_motion, clip_file, clip_motion_init, clip_options, job_clips
from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.bvh import animation_bvh
from pipeline.io.files import write_atomic
from pipeline.io.gltf_export import export_glb
from pipeline.io.jsonio import dumps_document
from pipeline.io.limits import InputLimits
from pipeline.memory import release_freed_memory
from pipeline.progress import Progress, null_progress, sub_progress

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class StageInfo:
    """One stage as the service shows it: ``weight`` is its share of a job's progress bar (by
    typical wall time: optimize dominates), ``label`` what the web page calls it."""

    name: str
    label: str
    weight: float


# The stage list, in order: the worker's tasks and queues, its progress, the API's per-stage
# progress and the web page all read it from here.
STAGE_INFO: tuple[StageInfo, ...] = (
    StageInfo("init", "Rig", 0.25),
    StageInfo("optimize", "Motion", 0.45),
    StageInfo("secondary", "Secondary", 0.10),
    StageInfo("render", "Render", 0.20),
)
STAGES: tuple[str, ...] = tuple(info.name for info in STAGE_INFO)


class StageRunner(Protocol):
    """The stage contract the worker runs jobs through. This module implements it; a test can
    hand the worker a stand-in with the same functions (tests/worker/fake_stages.py)."""

    STAGES: tuple[str, ...]

    def stage_is_done(self, stage: str, workdir: Path) -> bool:
        """Whether ``stage``'s artifacts in ``workdir`` are complete for its current inputs."""
        ...

    def run_stage(self, stage: str, workdir: Path, progress: Progress = ...) -> list[str]:
        """Run ``stage`` unless it is done; returns the names of its artifacts."""
        ...


def job_fraction(stage: str, fraction: float) -> float:
    """A job's overall progress when ``fraction`` of ``stage`` is done (each stage fills its
    weight of the bar)."""
    index = STAGES.index(stage)
    before = sum(info.weight for info in STAGE_INFO[:index])
    return min(1.0, before + STAGE_INFO[index].weight * min(max(fraction, 0.0), 1.0))


def stage_fraction(stage: str, job_progress: float) -> float:
    """Inverse of `job_fraction`: how much of ``stage`` a job's overall progress shows done."""
    index = STAGES.index(stage)
    before = sum(info.weight for info in STAGE_INFO[:index])
    return min(max((job_progress - before) / STAGE_INFO[index].weight, 0.0), 1.0)


# Files of the job as a whole, and files each clip has (named by `pipeline.clips.clip_file`).
_SHARED_OUTPUTS: dict[str, tuple[str, ...]] = {
    "init": ("rig.glb", "init.json", "overlay.png", "mask.png", "joints.json", "input.png",
             "input_thumbnail.png"),
    "optimize": (),
    "secondary": (),
    "render": ("animation.glb", "preview.mp4", "thumbnail.png", "contact_sheet.png", "preview.gif",
               "sprites.png", "sprites.json", "preview.webm", "report.json", "report.html"),
}
_CLIP_OUTPUTS: dict[str, tuple[str, ...]] = {
    "init": ("init.npz",), "optimize": ("motion.npz", "optimize.json"),
    "secondary": ("secondary.npz",), "render": ("animation.bvh",),
}
_SHARED_INPUTS: dict[str, tuple[str, ...]] = {
    "init": (), "optimize": ("rig.glb",), "secondary": ("rig.glb",), "render": ("rig.glb", "init.json"),
}
_CLIP_INPUTS: dict[str, tuple[str, ...]] = {
    "init": (), "optimize": ("init.npz",), "secondary": ("motion.npz",),
    "render": ("init.npz", "motion.npz", "secondary.npz", "optimize.json"),
}


def _with_clips(shared: tuple[str, ...], per_clip: tuple[str, ...], clips: int) -> tuple[str, ...]:
    return shared + tuple(clip_file(base, i) for i in range(clips) for base in per_clip)


def stage_outputs(stage: str, clips: int = 1) -> tuple[str, ...]:
    """Every artifact ``stage`` may write for a job of ``clips`` clips."""
    return _with_clips(_SHARED_OUTPUTS[stage], _CLIP_OUTPUTS[stage], clips)


def stage_inputs(stage: str, clips: int = 1) -> tuple[str, ...]:
    """What ``stage`` reads besides job.json and the input files."""
    return _with_clips(_SHARED_INPUTS[stage], _CLIP_INPUTS[stage], clips)


# The one-clip lists (the worker's attempt directories and the tests read these).
STAGE_OUTPUTS: dict[str, tuple[str, ...]] = {s: stage_outputs(s) for s in STAGES}
STAGE_INPUTS: dict[str, tuple[str, ...]] = {s: stage_inputs(s) for s in STAGES}
MEDIA_TYPES = {
    ".glb": "model/gltf-binary", ".mp4": "video/mp4", ".png": "image/png", ".gif": "image/gif",
    ".webm": "video/webm",
    ".json": "application/json", ".npz": "application/octet-stream", ".html": "text/html",
    ".bvh": "text/plain",
}


def warm_up() -> dict[str, float]:
    """Pay this process's one-off costs before its first job, as a worker does at start: the
    stages' imports, the sentence model and its prototype sentences, the preview's OpenGL
    context. Each step that fails is left to the first job (which then reports the error).
    Returns seconds per step."""
    def imports() -> None:
        import pipeline.io.video  # noqa: F401, PLC0415
        import pipeline.motion  # noqa: F401, PLC0415
        import pipeline.optimize  # noqa: F401, PLC0415
        import pipeline.physics.secondary  # noqa: F401, PLC0415
        import pipeline.render.preview  # noqa: F401, PLC0415
        import pipeline.report  # noqa: F401, PLC0415
        import pipeline.rigging  # noqa: F401, PLC0415

    def sentence_model() -> None:
        from pipeline.motion.prompt import parse_embedding  # noqa: PLC0415

        parse_embedding(["warming up"])          # loads the model and embeds the prototypes

    def opengl() -> None:
        from pipeline.render.preview import preview_renderer  # noqa: PLC0415

        preview_renderer("auto")

    seconds: dict[str, float] = {}
    for name, step in (("imports", imports), ("sentence model", sentence_model), ("opengl", opengl)):
        t0 = time.perf_counter()
        try:
            step()
        except Exception as exc:  # the first job meets it again and reports it
            log.warning("warm-up step %s failed: %s", name, exc)
        seconds[name] = time.perf_counter() - t0
    return seconds


# ----------------------------------------------------------------------------- job directory


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_json(path: Path, data: dict) -> None:
    """Every JSON artifact of a job: strict JSON, non-finite numbers null and listed
    (`pipeline.io.jsonio`)."""
    write_atomic(path, dumps_document(data).encode())


def _upload_suffix(path: Path, kind: str) -> str:
    if kind == "mesh":
        from pipeline.io.inputs import MESH_FORMATS, read_head, sniff_format  # noqa: PLC0415

        fmt = sniff_format(read_head(path))
        if fmt not in MESH_FORMATS:
            raise InputError("unsupported_format", "not a GLB, glTF, OBJ or PLY file", field="mesh")
        return "." + fmt
    return ".img"


def prepare_job_dir(workdir: Path, upload: Path, kind: str, prompt: str, options: AnimateOptions,
                    mask: Path | None = None, limits: InputLimits | None = None,
                    motion: Path | None = None, clips: list[ClipSpec] | None = None) -> None:
    """Copy the inputs into ``workdir`` and write job.json (idempotent for the same inputs).

    ``clips`` (validated by `pipeline.clips.parse_clips`) are the job's motions; None means
    ``options.clips``, or one clip of ``prompt`` without them (of ``motion`` when given: a BVH
    clip the init stage retargets instead of generating motion from the prompt). ``limits``
    (the defaults when None) are the budgets the inputs were accepted under; the stages read the
    inputs under the same ones (`job_limits`).
    """
    from pipeline.clips import clip_from_motion, clip_from_prompt  # noqa: PLC0415

    workdir = Path(workdir)
    (workdir / "input").mkdir(parents=True, exist_ok=True)
    target = workdir / "input" / f"upload{_upload_suffix(Path(upload), kind)}"
    if Path(upload).resolve() != target.resolve():
        write_atomic(target, Path(upload).read_bytes())
    one = clip_from_prompt(prompt) if motion is None else clip_from_motion(prompt, "input/motion.bvh")
    clips = list(clips or options.clips or [one])
    job = {"prompt": prompt or clips[0].prompt, "kind": kind,
           "clips": [c.model_dump(mode="json") for c in clips],
           "options": options.model_dump(mode="json"),
           "limits": (limits or InputLimits()).model_dump(mode="json"),
           "upload": target.name, "upload_sha256": _sha256(target), "mask": None}
    if mask is not None:
        mtarget = workdir / "input" / "mask.img"
        if Path(mask).resolve() != mtarget.resolve():
            write_atomic(mtarget, Path(mask).read_bytes())
        job["mask"], job["mask_sha256"] = mtarget.name, _sha256(mtarget)
    job["motion"] = None
    if motion is not None:
        btarget = workdir / "input" / "motion.bvh"
        if Path(motion).resolve() != btarget.resolve():
            write_atomic(btarget, Path(motion).read_bytes())
        job["motion"], job["motion_sha256"] = btarget.name, _sha256(btarget)
    # a clip's motion capture file is an input too: its bytes belong in the stages' fingerprint
    job["clip_motion_sha256"] = {c.motion: _sha256(workdir / c.motion) for c in clips
                                 if c.source != "prompt" and c.motion and (workdir / c.motion).is_file()}
    _write_json(workdir / "job.json", job)


def load_job(workdir: Path) -> tuple[dict, AnimateOptions]:
    job = json.loads((Path(workdir) / "job.json").read_text())
    return job, AnimateOptions.parse(job["options"])


def job_limits(job: dict) -> InputLimits:
    """The input limits a job was accepted under (the defaults for a job.json without them)."""
    return InputLimits.model_validate(job.get("limits") or {})


def _clip_count(workdir: Path) -> int:
    return len(job_clips(json.loads((Path(workdir) / "job.json").read_text())))


def _fingerprint(stage: str, workdir: Path) -> str:
    """Hash of the pipeline's version, job.json and the stage's input artifacts: a job folder
    kept across an upgrade is computed again rather than served from the old code's results."""
    import pipeline  # noqa: PLC0415

    h = hashlib.sha256(pipeline.__version__.encode())
    h.update((Path(workdir) / "job.json").read_bytes())
    for name in stage_inputs(stage, _clip_count(workdir)):
        p = Path(workdir) / name
        h.update(name.encode() + (_sha256(p).encode() if p.exists() else b"-"))
    return h.hexdigest()


def _marker(stage: str, workdir: Path) -> Path:
    return Path(workdir) / ".stages" / f"{stage}.json"


def stage_is_done(stage: str, workdir: Path) -> bool:
    """True when the stage's marker matches its current inputs and every output exists."""
    m = _marker(stage, workdir)
    if not m.exists():
        return False
    try:
        rec = json.loads(m.read_text())
    except (json.JSONDecodeError, OSError):
        return False
    return rec.get("fingerprint") == _fingerprint(stage, workdir) and all(
        (Path(workdir) / n).exists() for n in rec.get("artifacts", []))


def stage_record(stage: str, workdir: Path) -> dict | None:
    m = _marker(stage, workdir)
    return json.loads(m.read_text()) if m.exists() else None


def run_stage(stage: str, workdir: Path, progress: Progress = null_progress) -> list[str]:
    """Run one stage in ``workdir`` unless it is already done; returns its artifact names."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}")
    workdir = Path(workdir)
    record = stage_record(stage, workdir) if stage_is_done(stage, workdir) else None
    if record is not None:
        progress(1.0, "already done")
        return list(record["artifacts"])
    for name in stage_inputs(stage, _clip_count(workdir)):
        if not (workdir / name).exists():
            raise FileNotFoundError(f"stage {stage} needs {name}; run the earlier stages first")
    fingerprint = _fingerprint(stage, workdir)
    t0 = time.perf_counter()
    artifacts = _RUNNERS[stage](workdir, progress)
    release_freed_memory()               # a stage's temporaries must not weigh on the next one
    seconds = time.perf_counter() - t0
    _write_json(_marker(stage, workdir), {"stage": stage, "fingerprint": fingerprint,
                                          "seconds": seconds, "artifacts": artifacts})
    progress(1.0, "done")
    return artifacts


def run_all(workdir: Path, progress_for=lambda stage: null_progress) -> dict[str, list[str]]:
    """All stages in order; ``progress_for(stage)`` gives each stage's callback."""
    return {s: run_stage(s, workdir, progress_for(s)) for s in STAGES}


# ----------------------------------------------------------------------------- stages


def _load_rig(workdir: Path, job: dict):
    from pipeline.io.rig_memo import load_rig_file  # noqa: PLC0415

    # rig.glb holds the upload's mesh, so it is read under the same limits; parsed once per
    # process for the job's stages (read-only: see `pipeline.io.rig_memo`).
    return load_rig_file(Path(workdir) / "rig.glb", job_limits(job))


def _save_png(path: Path, image: np.ndarray) -> None:
    from pipeline.io.png import write_png  # noqa: PLC0415

    write_png(path, image)


def _run_init(workdir: Path, progress: Progress) -> list[str]:
    """Rig the upload (or take the rig a remix reuses), then give every clip its initial motion
    (its prompt read into a motion program, or its BVH retargeted)."""
    job, options = load_job(workdir)
    clips = job_clips(job)
    if job.get("rig_from"):
        rig, facts = _reuse_rig(workdir, job)
    else:
        rig, facts = _rig_upload(workdir, job, options, sub_progress(progress, 0, 0.7))
    progress(0.7, "reading the prompts")
    rigged = rig
    # Every clip animates the same body: all the prompts may name its subject ("a dog …").
    rig, note = _morphology_from_prompt(rig, ". ".join(c.prompt for c in clips if c.prompt), options)
    inits = []
    for i, clip in enumerate(clips):
        progress(0.7 + 0.25 * i / len(clips), f"initial motion of {clip.name}")
        init = clip_motion_init(rig, clip, options, workdir)
        if note:
            init.notes.insert(0, note)
        inits.append(init)
    progress(0.95, "writing the rig")
    if job.get("rig_from") and rig is rigged:  # a remix's rig, unchanged: the same file
        write_atomic(workdir / "rig.glb", _reused(workdir, "rig.glb").read_bytes())
    else:
        export_glb(rig, workdir / "rig.glb")
    for i, init in enumerate(inits):
        tmp = workdir / f".init.{i}.tmp.npz"
        init.save(tmp)
        tmp.replace(workdir / clip_file("init.npz", i))
    _write_review_files(workdir, rig, facts.pop("review"))
    clip_info = [{"name": clip.name, "source": clip.source, **_init_info(init)}
                 for clip, init in zip(clips, inits)]
    _write_json(workdir / "init.json", {
        "morphology": rig.morphology, "morphology_confidence": float(rig.morphology_confidence),
        **_init_info(inits[0]), "clips": clip_info, "joints": rig.skeleton.num_joints,
        "vertices": int(len(rig.mesh.vertices)), "faces": int(len(rig.mesh.faces)), **facts})
    # mask.png, joints.json and input.png exist for drawings only (a mesh has no drawing).
    return [n for n in stage_outputs("init", len(clips)) if (workdir / n).exists()]


def _init_info(init) -> dict:
    """What init.json says about one clip's initial motion."""
    a = init.action
    return {"action": a.action, "speed": a.speed, "intensity": a.intensity, "direction": a.direction,
            "confidence": float(a.confidence), "evidence": a.evidence, "cyclic": bool(init.cyclic),
            "notes": list(init.notes), "interpretation": init.interpretation, "program": init.program,
            "spans": init.spans, "frames": int(init.frames), "fps": int(init.fps)}


@dataclass
class _Review:
    """What the review step shows of a drawing's rig, in the drawing's displayed pixels.

    overlay: (H, W, 3) uint8 picture; mask: (H, W) bool silhouette; image: (H, W, 3) uint8
    drawing; joint_pixels: (J, 2) (x, y) of each joint; image_size: (W, H); photo: the sheet and
    crop found; copies: review files taken over as they are (a remix's, from its source job).
    A mesh has no drawing: only its overlay (a render of the mesh)."""

    overlay: np.ndarray | None = None
    mask: np.ndarray | None = None
    image: np.ndarray | None = None
    joint_pixels: np.ndarray | None = None
    image_size: tuple[int, int] | None = None
    photo: dict | None = None
    copies: dict[str, Path] = field(default_factory=dict)


def _rig_upload(workdir: Path, job: dict, options: AnimateOptions, progress: Progress):
    """Rig the job's upload; returns (rig, init.json's rig facts with the review data)."""
    from pipeline.rigging import rig_from_upload, skeleton_overlay  # noqa: PLC0415

    upload = workdir / "input" / job["upload"]
    mask = workdir / "input" / job["mask"] if job.get("mask") else None
    result = rig_from_upload(upload, options, mask_path=mask, progress=progress, limits=job_limits(job),
                             joints=_corrected_joints(workdir, job, options, mask))
    photo = None if result.frame is None else {
        **result.frame.record(), "left_out": [list(b) for b in result.left_out]}
    size = None if result.image is None else (result.image.shape[1], result.image.shape[0])
    review = _Review(skeleton_overlay(result), result.mask, result.image, result.joint_pixels, size, photo)
    return result.rig, {"rig_timings": result.timings, "photo": photo, "review": review}


def _corrected_joints(workdir: Path, job: dict, options: AnimateOptions, mask: Path | None):
    """A correction's joints (`pipeline.rigging.corrections.JointLayout`), checked again against
    the rig it corrects and the silhouette; None for a job without corrected joints."""
    from pipeline.rigging.corrections import (check_on_silhouette, parse_joints_file,  # noqa: PLC0415
                                              read_joint_layout)
    from pipeline.shape.image_io import load_mask  # noqa: PLC0415

    corrected = (job.get("corrections") or {}).get("joints")
    if not corrected or mask is None:
        return None
    source = json.loads((workdir / SOURCE_JOINTS).read_text())
    layout = read_joint_layout(parse_joints_file(workdir / corrected), source)
    width, height = source["image"]["width"], source["image"]["height"]
    silhouette = load_mask(mask, (height, width), job_limits(job).max_image_pixels)
    check_on_silhouette(layout, silhouette, [j["name"] for j in source["joints"]], options.crop)
    return layout


def _write_review_files(workdir: Path, rig, review: _Review) -> None:
    """overlay.png; for a drawing also mask.png (the silhouette used, resubmittable as `mask`),
    joints.json (the joints in the drawing's pixels, resubmittable as `joints`), input.png and
    input_thumbnail.png (input.png at most `INPUT_THUMBNAIL_SIDE` px: what a list of jobs shows).

    The overlay, mask, joints and input.png are in one frame: the whole upload's displayed pixels
    (upright, at its own size, the crop not cut out), the frame corrections are read in.
    input.png is not made smaller: a client that moves a joint over it must be able to send the
    pixel it sees."""
    from pipeline.rigging.joint_file import joints_document  # noqa: PLC0415

    for name, source in review.copies.items():
        write_atomic(workdir / name, source.read_bytes())
    pictures = {"overlay.png": review.overlay, "input.png": review.image,
                "input_thumbnail.png": None if review.image is None else _thumbnail(review.image),
                "mask.png": None if review.mask is None else review.mask.astype(np.uint8) * 255}
    # zlib releases the GIL: the pictures encode side by side (a 12-megapixel photo's overlay
    # and input.png take about 1.5 s each at level 3).
    with ThreadPoolExecutor(max_workers=2) as pool:
        for done in [pool.submit(_save_png, workdir / name, image)
                     for name, image in pictures.items() if image is not None]:
            done.result()
    if review.joint_pixels is not None and review.image_size is not None:
        _write_json(workdir / "joints.json",
                    joints_document(rig, review.joint_pixels, review.image_size, review.photo))


# A phone photo's input.png is tens of megabytes; a job card shows it 48 px wide.
INPUT_THUMBNAIL_SIDE = 160


def _thumbnail(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 scaled so its long side is at most `INPUT_THUMBNAIL_SIDE`, aspect kept."""
    from PIL import Image  # noqa: PLC0415

    picture = Image.fromarray(image)
    picture.thumbnail((INPUT_THUMBNAIL_SIDE, INPUT_THUMBNAIL_SIDE), Image.Resampling.BOX)
    return np.asarray(picture)


# ----------------------------------------------------------------------------- remix


# A remix's copies of its source's rig, rig facts and review files: input/source_<name> (flat:
# a stage attempt's directory links the job folder's files one level deep).
REVIEW_PICTURES = ("overlay.png", "mask.png", "input.png", "input_thumbnail.png")
REUSED_FILES = ("rig.glb", "init.json", "joints.json", *REVIEW_PICTURES)


def _reused(workdir: Path, name: str) -> Path:
    return Path(workdir) / "input" / f"source_{name}"


def prepare_remix_dir(workdir: Path, rig: Path, prompt: str, options: AnimateOptions, *,
                      source_dir: Path | None = None, source_job: str | None = None,
                      limits: InputLimits | None = None, motion: Path | None = None) -> str:
    """A job that animates an existing rig again: its init stage takes the rig as it is (no
    silhouette, skeleton, inflation or skinning) and only reads the new prompt.

    ``rig``: the rigged GLB (a job's rig.glb); ``source_dir``: the job folder it comes from, if
    any, whose upload, rig facts (init.json) and review files (overlay, mask, joints, input
    picture) are carried over. ``motion``: a BVH clip to retarget instead of the prompt's
    motion. Returns the job's input kind (the source's; "mesh" for a bare GLB).
    """
    workdir, rig = Path(workdir), Path(rig)
    (workdir / "input").mkdir(parents=True, exist_ok=True)
    if source_dir is not None and (Path(source_dir) / "job.json").exists():
        source, _ = load_job(source_dir)
        kind, upload = source["kind"], Path(source_dir) / "input" / source["upload"]
        for name in REUSED_FILES[1:]:
            if (Path(source_dir) / name).exists():
                write_atomic(_reused(workdir, name), (Path(source_dir) / name).read_bytes())
    else:
        kind, upload = "mesh", rig
    write_atomic(_reused(workdir, "rig.glb"), rig.read_bytes())
    prepare_job_dir(workdir, upload, kind, prompt, options, limits=limits, motion=motion)
    job, _ = load_job(workdir)
    job["rig_from"] = {"job": source_job, "rig_sha256": _sha256(_reused(workdir, "rig.glb"))}
    _write_json(workdir / "job.json", job)
    return kind


CORRECTED_JOINTS = "input/joints.json"
SOURCE_JOINTS = "input/source_joints.json"  # the rig corrected: what the joints are checked against


def prepare_correction_dir(workdir: Path, source_dir: Path, prompt: str, options: AnimateOptions, *,
                           mask: Path | None = None, joints: Path | None = None,
                           source_job: str | None = None, limits: InputLimits | None = None) -> str:
    """A job that rigs a finished job's drawing again, from a corrected silhouette (``mask``)
    and/or corrected joints (``joints``: its joints.json with moved pixels, labels, sides or
    parents; `pipeline.rigging.corrections`). Corrected joints without a new mask keep the
    silhouette the source used (its mask.png). Returns the input kind ("sketch")."""
    source_dir = Path(source_dir)
    source, _ = load_job(source_dir)
    if mask is None and joints is not None and (source_dir / "mask.png").exists():
        mask = source_dir / "mask.png"
    prepare_job_dir(workdir, source_dir / "input" / source["upload"], source["kind"], prompt, options,
                    mask=mask, limits=limits)
    job, _ = load_job(workdir)
    job["corrections"] = {"from_job": source_job, "joints": None}
    if joints is not None:
        target = Path(workdir) / CORRECTED_JOINTS
        write_atomic(target, Path(joints).read_bytes())
        write_atomic(Path(workdir) / SOURCE_JOINTS, (source_dir / "joints.json").read_bytes())
        job["corrections"].update(joints=CORRECTED_JOINTS, joints_sha256=_sha256(target))
    _write_json(Path(workdir) / "job.json", job)
    return source["kind"]


def _reuse_rig(workdir: Path, job: dict):
    """A remix's rig, as its source left it; returns (rig, init.json's rig facts with the
    review data: the source's files, joints.json rebuilt for the labels the prompt may change)."""
    from pipeline.io.rig_memo import load_rig_file  # noqa: PLC0415
    from pipeline.rigging import skeleton_overlay  # noqa: PLC0415
    from pipeline.rigging.upload import RigResult  # noqa: PLC0415

    rig = load_rig_file(_reused(workdir, "rig.glb"), job_limits(job))
    if rig is None:
        raise InputError("invalid_rig", "the remix's rig.glb has no skin", field="from_job")
    facts_file = _reused(workdir, "init.json")
    facts = json.loads(facts_file.read_text()) if facts_file.exists() else {}
    review = _Review(copies={n: _reused(workdir, n) for n in REVIEW_PICTURES if _reused(workdir, n).exists()})
    if "overlay.png" not in review.copies:
        review.overlay = skeleton_overlay(RigResult(rig))
    if _reused(workdir, "joints.json").exists():
        doc = json.loads(_reused(workdir, "joints.json").read_text())
        pixels = [j.get("pixel") for j in doc.get("joints", [])]
        if doc.get("image") and len(pixels) == rig.skeleton.num_joints and None not in pixels:
            review.joint_pixels = np.asarray(pixels, float)
            review.image_size = (int(doc["image"]["width"]), int(doc["image"]["height"]))
            review.photo = doc.get("photo")
    return rig, {"rig_timings": {}, "photo": facts.get("photo"), "rig_from": job["rig_from"],
                 "review": review}


def _morphology_from_prompt(rig, prompt: str, options: AnimateOptions):
    """Let a prompt naming the subject ("a dog ...") settle an uncertain body class (the rule:
    `pipeline.rigging.morphology.class_from_prompt`).

    Returns (rig, note): the rig, relabelled when its class changed, and a note for the report.
    """
    from pipeline.motion.prompt import subject_morphology, tokenize  # noqa: PLC0415
    from pipeline.rigging.morphology import PROMPT_SUBJECT_WINS_BELOW, class_from_prompt  # noqa: PLC0415
    from pipeline.rigging.upload import with_morphology  # noqa: PLC0415

    if options.morphology is not None:
        if options.morphology == rig.morphology:
            return rig, None
        return with_morphology(rig, options.morphology, 1.0), None
    subject = class_from_prompt(rig.morphology, rig.morphology_confidence,
                                subject_morphology(tokenize(prompt or "")))
    if subject is None:
        return rig, None
    note = (f"body class {rig.morphology} ({rig.morphology_confidence:.2f}) from the drawing "
            f"replaced by {subject}, the prompt's subject")
    return with_morphology(rig, subject, PROMPT_SUBJECT_WINS_BELOW), note


def _run_optimize(workdir: Path, progress: Progress) -> list[str]:
    from pipeline.motion import MotionInit  # noqa: PLC0415
    from pipeline.optimize import optimize_motion  # noqa: PLC0415

    job, options = load_job(workdir)
    clips = job_clips(job)
    rig = _load_rig(workdir, job)
    for i, clip in enumerate(clips):
        own = clip_options(options, clip)
        init = MotionInit.load(workdir / clip_file("init.npz", i))
        res = optimize_motion(rig, init, own, prompt=clip.prompt,
                              progress=sub_progress(progress, i / len(clips), (i + 1) / len(clips)))
        motion, velocity = apply_root_motion(rig, res.motion, own.root_motion, own.fps)
        tmp = workdir / f".motion.{i}.tmp.npz"
        motion.save_npz(tmp)
        tmp.replace(workdir / clip_file("motion.npz", i))
        _write_json(workdir / clip_file("optimize.json", i), {
            "iterations": res.iterations, "seconds": res.seconds, "history": res.history,
            "root_motion": {"mode": own.root_motion, "velocity_m_s": velocity.tolist()}})
    return list(stage_outputs("optimize", len(clips)))


def _run_secondary(workdir: Path, progress: Progress) -> list[str]:
    from pipeline.types import MotionParams, SecondaryMotion  # noqa: PLC0415

    job, options = load_job(workdir)
    clips = job_clips(job)
    rig = None if options.no_secondary else _load_rig(workdir, job)
    for i, clip in enumerate(clips):
        motion = MotionParams.load_npz(workdir / clip_file("motion.npz", i))
        if rig is None:
            sec = SecondaryMotion.empty(motion.num_frames)
        else:
            from pipeline.physics.secondary import simulate_secondary  # noqa: PLC0415

            sec = simulate_secondary(rig, motion, clip_options(options, clip),
                                     progress=sub_progress(progress, i / len(clips), (i + 1) / len(clips)))
        tmp = workdir / f".secondary.{i}.tmp.npz"
        np.savez(tmp, vertex_ids=sec.vertex_ids, residuals=sec.residuals)
        tmp.replace(workdir / clip_file("secondary.npz", i))
    return list(stage_outputs("secondary", len(clips)))


def load_animations(workdir: Path) -> list:
    """Every clip's final Animation (the rig, loaded once, + optimised and secondary motion),
    named by its clip, in job order."""
    from pipeline.types import Animation, MotionParams, SecondaryMotion  # noqa: PLC0415

    job, options = load_job(workdir)
    rig = _load_rig(workdir, job)
    out = []
    for i, clip in enumerate(job_clips(job)):
        motion = MotionParams.load_npz(workdir / clip_file("motion.npz", i))
        with np.load(workdir / clip_file("secondary.npz", i)) as z:
            sec = SecondaryMotion(z["vertex_ids"], z["residuals"])
        out.append(Animation(rig, motion, float(clip_options(options, clip).fps), sec, name=clip.name))
    return out


def load_animation(workdir: Path):
    """The job's first clip as an Animation (rig + optimised motion + secondary motion)."""
    return load_animations(workdir)[0]


def _run_render(workdir: Path, progress: Progress) -> list[str]:
    from pipeline.render.preview import preview_renderer, write_preview  # noqa: PLC0415
    from pipeline.report import build_report, measure, write_report_html  # noqa: PLC0415

    t0 = time.perf_counter()
    job, options = load_job(workdir)
    anims = load_animations(workdir)
    renderer, why_not_gl = preview_renderer(options.render.renderer)
    # The GLB and BVH files are written, and the report's metrics measured, in a second thread
    # while the preview is drawn (the preview leaves part of the second core idle).
    with ThreadPoolExecutor(max_workers=1) as pool:
        exported = pool.submit(_write_animation_files, workdir, anims, options)
        measured = pool.submit(measure, workdir, anims)
        write_preview(anims, workdir, options.render, progress=sub_progress(progress, 0.02, 0.85),
                      renderer=renderer)
        export = exported.result()
        progress(0.9, "measuring")
        measurements = measured.result()
    report = build_report(workdir, job, options, anims, export, render_seconds=time.perf_counter() - t0,
                          measured=measurements)
    report["renderer"] = {"preview": renderer, "requested": options.render.renderer, "note": why_not_gl}
    _write_json(workdir / "report.json", report)
    write_report_html(workdir, report)
    return [n for n in stage_outputs("render", len(anims)) if (workdir / n).exists()]


def _write_animation_files(workdir: Path, anims: list, options: AnimateOptions):
    """animation.glb (every clip) and each clip's BVH; returns the GLB export's facts."""
    export = export_glb(anims, workdir / "animation.glb", morph_targets=options.secondary.morph_targets)
    for i, anim in enumerate(anims):
        write_atomic(workdir / clip_file("animation.bvh", i), animation_bvh(anim).encode())
    return export


_RUNNERS = {"init": _run_init, "optimize": _run_optimize, "secondary": _run_secondary,
            "render": _run_render}


def clear_job_dir(workdir: Path) -> None:
    """Remove a job directory and everything in it."""
    shutil.rmtree(workdir, ignore_errors=True)
