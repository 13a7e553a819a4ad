"""Typed errors. Users can cause `InputError`s; every one carries a stable `code`.

The API maps an `InputError` to a 4xx body ``{code, message, field}``; the worker fails the job with
the same code and message. Everything else is a bug or an environment problem.
"""

from __future__ import annotations


class PipelineError(Exception):
    """Base of every error the pipeline raises on purpose."""


class InputError(PipelineError):
    """Something the user sent cannot be processed.

    Codes in use (stable; clients match on them): ``no_shape_found``, ``image_too_large``,
    ``unsupported_format``, ``mesh_too_large``, ``invalid_mesh``, ``invalid_rig``, ``prompt_empty``,
    ``prompt_too_long``, ``invalid_options``, ``guidance_unavailable``, ``model_unavailable``.
    """

    def __init__(self, code: str, message: str, field: str | None = None):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.field = field

    def to_dict(self) -> dict:
        return {"code": self.code, "message": self.message, "field": self.field}


class ConfigError(PipelineError):
    """Options or settings are inconsistent (a programming or deployment mistake)."""


class UnknownBackendError(ConfigError):
    def __init__(self, kind: str, name: str, valid: list[str]):
        super().__init__(f"unknown {kind} backend {name!r}; valid: {', '.join(sorted(valid))}")
        self.name = name
        self.valid = sorted(valid)


class ShapeError(PipelineError):
    """A tensor reached a public function with the wrong shape."""


class SimulationDivergedError(PipelineError):
    """A simulation or optimisation produced NaN or inf."""


class ExportError(PipelineError):
    """An artifact could not be written."""


class Canceled(PipelineError):
    """Raised from a progress callback to stop a stage cooperatively."""


def check_shape(name: str, shape: tuple, expected: tuple) -> None:
    """Raise `ShapeError` unless ``shape`` matches ``expected`` (``None`` = any size there)."""
    if len(shape) != len(expected) or any(e is not None and s != e for s, e in zip(shape, expected)):
        raise ShapeError(f"{name}: expected shape {expected}, got {tuple(shape)}")
