"""Guidance backends by name: one plain dict, no import side effects.

`make_guidance` builds the backend an `AnimateOptions` asks for. The `mosds` model directory comes
from the argument or the ``S2M_T2V_MODEL_DIR`` setting, read when the backend is made.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from pydantic_settings import BaseSettings, SettingsConfigDict

from pipeline.config import GuidanceOptions
from pipeline.errors import UnknownBackendError
from pipeline.guidance.base import Guidance
from pipeline.guidance.null import NoGuidance


class GuidanceSettings(BaseSettings):
    """Service settings of the guidance (environment variables with the S2M_ prefix)."""

    model_config = SettingsConfigDict(env_prefix="S2M_", extra="ignore")
    t2v_model_dir: Path | None = None


def _make_none(options: GuidanceOptions, model_dir: Path | None, device) -> Guidance:
    return NoGuidance()


def _make_mosds(options: GuidanceOptions, model_dir: Path | None, device) -> Guidance:
    from pipeline.guidance.mosds import MoSDSGuidance, load_t2v_model  # noqa: PLC0415

    directory = model_dir if model_dir is not None else GuidanceSettings().t2v_model_dir
    return MoSDSGuidance(load_t2v_model(directory, device=device), options)


BACKENDS: dict[str, Callable[[GuidanceOptions, Path | None, torch.device | str | None], Guidance]] = {
    "none": _make_none,
    "mosds": _make_mosds,
}


def make_guidance(name: str, options: GuidanceOptions | None = None, model_dir: Path | str | None = None,
                  device: torch.device | str | None = None) -> Guidance:
    """The backend called ``name``; `UnknownBackendError` lists the valid names otherwise.

    Raises `InputError("guidance_unavailable")` when `mosds` has no complete model directory.
    """
    if name not in BACKENDS:
        raise UnknownBackendError("guidance", name, list(BACKENDS))
    return BACKENDS[name](options or GuidanceOptions(), Path(model_dir) if model_dir else None, device)
