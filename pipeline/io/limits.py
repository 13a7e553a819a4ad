"""`InputLimits`: every budget a user's input is held to, defined once.

The service settings fill it (``S2M_MAX_VERTICES`` and friends are its fields with the settings'
prefix), the API checks uploads against it, and ``job.json`` carries the limits a job was accepted
under, so the worker holds the job to the same numbers the API did. The CLI uses the defaults.

This module imports nothing heavy: the settings classes inherit from `InputLimits`.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from pipeline.errors import InputError


class InputLimits(BaseModel):
    """Budgets of one request: its body, its text fields, images, meshes and motion capture."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_upload_bytes: int = Field(25 * 1024 * 1024, ge=1024, description="whole request body")
    max_text_bytes: int = Field(64 * 1024, ge=1024, description="one text form field (prompt, options)")
    max_prompt_chars: int = Field(500, ge=1, description="after normalisation")
    max_image_pixels: int = Field(40_000_000, ge=64, description="a drawing or a mask, from its header")
    max_texture_pixels: int = Field(4096 * 4096, ge=64, description="a texture inside an uploaded mesh")
    max_vertices: int = Field(200_000, ge=3, description="an uploaded mesh, all primitives together")
    max_faces: int = Field(400_000, ge=1, description="triangles of an uploaded mesh")
    max_nodes: int = Field(10_000, ge=1, description="nodes of an uploaded glTF scene")
    max_animation_keys: int = Field(1_000_000, ge=1,
                                    description="an uploaded animation's keyframes × scene nodes")
    max_motion_bytes: int = Field(16 * 1024 * 1024, ge=1024, description="a motion capture (BVH) file")
    max_motion_joints: int = Field(512, ge=2, description="joints of a BVH file, end sites included")
    max_motion_frames: int = Field(20_000, ge=1, description="frames of a BVH file")

    @classmethod
    def from_fields(cls, source: BaseModel) -> "InputLimits":
        """The limits among ``source``'s fields (a settings object that inherits them)."""
        return cls.model_validate(source.model_dump(include=set(cls.model_fields)))


def check_mesh_budget(vertices: int, faces: int, limits: InputLimits) -> None:
    """``mesh_too_large`` when a mesh has more vertices or faces than ``limits`` allow."""
    if vertices > limits.max_vertices or faces > limits.max_faces:
        raise InputError("mesh_too_large", f"the mesh has {vertices} vertices and {faces} faces; "
                         f"the limit is {limits.max_vertices} vertices and {limits.max_faces} faces",
                         field="mesh")
