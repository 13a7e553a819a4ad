"""Run the Khronos glTF-Validator (npm package ``gltf-validator``, through Node) on GLB files."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
_SCRIPT = Path(__file__).resolve().parent / "validate_gltf.js"


class ValidatorUnavailable(RuntimeError):
    """Node or the gltf-validator package is not installed (run the README's set-up)."""


def validator_available() -> bool:
    return bool(shutil.which("node")) and (_ROOT / "node_modules" / "gltf-validator").is_dir()


def validate_files(paths: Sequence[str | Path], timeout: float = 120.0) -> list[dict]:
    """Validate several files in one Node process; returns one report dict per file.

    A report has ``issues.numErrors``, ``issues.numWarnings`` and ``issues.messages`` (the
    validator's own format); a file the validator could not even read has a ``fatal`` key.
    """
    if not validator_available():
        raise ValidatorUnavailable("glTF validator needs `node` and `npm install` in " + str(_ROOT))
    proc = subprocess.run(["node", str(_SCRIPT), *map(str, paths)], capture_output=True, text=True,
                          timeout=timeout, cwd=_ROOT, check=True)
    return [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]


def validate_glb(path: str | Path) -> dict:
    """Validate one file (see `validate_files`)."""
    return validate_files([path])[0]


def error_messages(report: dict) -> list[str]:
    """The error-severity messages of a report (severity 0), as readable strings."""
    if "fatal" in report:
        return [report["fatal"]]
    return [f"{m.get('code')}: {m.get('message')} at {m.get('pointer', '')}"
            for m in report["issues"]["messages"] if m.get("severity") == 0]
