"""`AnimateOptions`: the one model of pipeline options shared by the CLI, the API and the worker.

Frozen pydantic models with ``extra="forbid"`` so a misspelled option is an error, not a silent
default. Groups mirror the stages; top-level fields are the ones a user touches most.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pipeline.clips import ClipSpec, parse_clips
from pipeline.errors import InputError

Morphology = Literal["biped", "quadruped", "flying", "aquatic", "non-living"]


class _Options(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RigOptions(_Options):
    """Drawing → rigged mesh (pipeline.shape, pipeline.rigging)."""

    face_budget: int = Field(8000, ge=500, le=60000, description="target triangle count of the inflated mesh")
    working_size: int = Field(1024, ge=128, le=4096, description="long side the drawing is resized to")
    thickness: float = Field(1.0, gt=0.0, le=4.0, description="scale of the inflation height field")
    character_height: float = Field(1.0, gt=0.0, le=100.0, description="metres; the rig is scaled to it")
    max_joints: int = Field(96, ge=2, le=256)


class LossWeights(_Options):
    """λ of each regularisation term (pipeline.physics.losses; the optimiser's batched form:
    pipeline.physics.objective)."""

    smooth: float = Field(1.0, ge=0)
    vel: float = Field(0.05, ge=0)
    acc: float = Field(1.0, ge=0)
    rom: float = Field(10.0, ge=0)
    sym: float = Field(0.5, ge=0)
    cyclic: float = Field(100.0, ge=0)
    ground: float = Field(100.0, ge=0)
    contact: float = Field(50.0, ge=0)
    offset: float = Field(10.0, ge=0)
    offset_temporal: float = Field(30.0, ge=0, description="λ_δ inside L_offset (dense δ jitters without it)")
    prior: float = Field(1.0, ge=0, description="stay close to the procedural initial motion")
    mosds: float = Field(1.0, ge=0)


class OptimizeOptions(_Options):
    """Algorithm 1's loop (pipeline.optimize)."""

    iterations: int = Field(100, ge=0, le=5000)
    lr_rot: float = Field(1.5e-2, gt=0)
    lr_root: float = Field(2e-2, gt=0)
    lr_offset: float = Field(5e-3, gt=0)
    weight_decay: float = Field(1e-5, ge=0)
    weights: LossWeights = LossWeights()
    # λ(u): each weight is multiplied by a linear ramp from `start` to `end` over the iterations.
    schedule: dict[str, tuple[float, float]] = Field(
        default_factory=lambda: {"mosds": (1.0, 0.3), "smooth": (0.5, 1.0), "offset": (1.0, 2.0)})
    plateau_patience: int = Field(25, ge=1)

    @field_validator("schedule")
    @classmethod
    def _schedule_names_losses(cls, schedule: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        # A misspelt loss would silently keep its weight: refuse it, naming the valid ones.
        valid = list(LossWeights.model_fields)
        unknown = sorted(set(schedule) - set(valid))
        if unknown:
            raise ValueError(f"unknown loss {unknown[0]!r} in the schedule; valid: {', '.join(valid)}")
        return schedule
    plateau_tolerance: float = Field(1e-4, ge=0)
    contact_threshold: float = Field(0.03, gt=0, description="τ, fraction of character height")


class GuidanceOptions(_Options):
    """Diffusion guidance (pipeline.guidance)."""

    backend: Literal["none", "mosds"] = "none"
    cfg_scale: float = Field(10.0, ge=1.0)
    t_min: float = Field(0.02, ge=0.0, le=1.0)
    t_max: float = Field(0.50, ge=0.0, le=1.0)
    lambda_appear: float = Field(0.1, ge=0)
    lambda_motion: float = Field(1.0, ge=0)
    render_size: int = Field(256, ge=32, le=512)
    guidance_frames: int = Field(16, ge=2, le=64)

    @model_validator(mode="after")
    def _range(self):
        if self.t_min >= self.t_max:
            raise ValueError("t_min must be below t_max")
        return self


class SecondaryOptions(_Options):
    """Spring–mass secondary motion (pipeline.physics.secondary)."""

    k_pos: float = Field(100.0, gt=0)
    k_struct: float = Field(200.0, ge=0)
    damping: float = Field(8.0, ge=0)
    gravity: float = Field(9.81, ge=0)
    mass: float = Field(1.0, gt=0)
    substeps: int = Field(8, ge=1, le=64)
    v_max: float = Field(5.0, gt=0, description="m/s")
    d_max: float = Field(0.2, gt=0, description="fraction of character height")
    morph_targets: int = Field(8, ge=1, le=64, description="K morph targets in the GLB")


class RenderOptions(_Options):
    """Preview video, thumbnail and contact sheet (pipeline.render)."""

    size: int = Field(512, ge=64, le=1080)
    supersample: int = Field(2, ge=1, le=4)
    background: tuple[float, float, float] = (0.93, 0.94, 0.96)
    view: Literal["auto", "front", "three_quarter", "side", "orbit"] = Field(
        "auto", description="auto: the three-quarter view, or mostly the side for a profile drawing")
    renderer: Literal["auto", "opengl", "torch"] = Field(
        "auto", description="preview rasterizer: auto = OpenGL (headless EGL) when available, else torch")
    transparent: bool = Field(False, description="preview.gif with a transparent background "
                                                 "instead of the floor")
    gif_size: int = Field(256, ge=32, le=1080, description="preview.gif's side in pixels")
    sprite_size: int = Field(192, ge=16, le=1024, description="side of one sprites.png tile")
    webm: bool = Field(False, description="also write preview.webm (VP9 with alpha) when the encoder "
                       "exists: on request, as it costs about as much as the MP4")


class AnimateOptions(_Options):
    """Everything that decides an animation. Same inputs + options + seed → same GLB bytes."""

    frames: int = Field(48, ge=8, le=240)
    fps: int = Field(24, ge=8, le=60)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    morphology: Morphology | None = Field(None, description="override the automatic classification")
    action: str | None = Field(None, description="override the action read from the prompt")
    crop: tuple[int, int, int, int] | None = Field(
        None, description="(x, y, width, height) of the drawing in the upload's displayed pixels "
                          "(after EXIF orientation); only that part is used")
    clips: list[ClipSpec] | None = Field(
        None, description="named clips of one rig, each {name, prompt, frames?, fps?, root_motion?}"
                          " (1–10); None: one clip of the job's prompt")
    root_motion: Literal["travel", "in_place"] = Field(
        "travel", description="travel: the character moves through the scene; in_place: its root "
                              "stays over the origin (the report gives the velocity to move it by)")
    no_motion_init: bool = Field(False, description="ablation: start from the rest pose")
    no_physics: bool = Field(False, description="ablation: no physics regularisation")
    no_secondary: bool = Field(False, description="ablation: no spring–mass secondary motion")
    rig: RigOptions = RigOptions()
    optimize: OptimizeOptions = OptimizeOptions()
    guidance: GuidanceOptions = GuidanceOptions()
    secondary: SecondaryOptions = SecondaryOptions()
    render: RenderOptions = RenderOptions()

    @field_validator("clips", mode="before")
    @classmethod
    def _valid_clips(cls, clips):
        # parse_clips raises typed InputErrors (too_many_clips, duplicate_clip_name, …), which
        # pass through pydantic unchanged.
        if clips is None:
            return None
        return parse_clips([c.model_dump() if isinstance(c, ClipSpec) else c for c in clips]
                           if isinstance(clips, (list, tuple)) else clips)

    @model_validator(mode="after")
    def _crop_size(self):
        if self.crop is not None and (self.crop[2] <= 0 or self.crop[3] <= 0 or min(self.crop[:2]) < 0):
            raise ValueError("crop is (x, y, width, height) with x, y ≥ 0 and a positive width and height")
        return self

    @classmethod
    def parse(cls, data: dict | str | None) -> "AnimateOptions":
        """Validate user-supplied options; errors become `InputError("invalid_options")`."""
        try:
            if data is None:
                return cls()
            if isinstance(data, str):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as exc:
            first = exc.errors()[0]
            loc = ".".join(str(p) for p in first["loc"]) or None
            raise InputError("invalid_options", f"{loc}: {first['msg']}" if loc else first["msg"],
                             field=f"options.{loc}" if loc else "options") from None

    def with_updates(self, **changes) -> "AnimateOptions":
        """A validated copy with top-level fields replaced."""
        return AnimateOptions.parse({**self.model_dump(), **changes})
