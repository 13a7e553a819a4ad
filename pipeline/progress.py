"""Progress reporting: every stage takes a ``progress(fraction, message)`` callback.

The CLI draws it as a bar, the worker writes it to the job row (rate-limited) and raises
`pipeline.errors.Canceled` from it when the job was canceled, which stops the stage cleanly.
"""

from __future__ import annotations

from typing import Callable, Protocol


class Progress(Protocol):
    def __call__(self, fraction: float, message: str = "") -> None: ...


def null_progress(fraction: float, message: str = "") -> None:
    """A callback that ignores progress."""


def sub_progress(progress: Progress, start: float, end: float) -> Progress:
    """Map a sub-step's 0–1 progress into [start, end] of the caller's."""

    def report(fraction: float, message: str = "") -> None:
        progress(start + (end - start) * min(max(fraction, 0.0), 1.0), message)

    return report


ProgressFn = Callable[[float, str], None]
