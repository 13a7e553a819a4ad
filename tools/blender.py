"""Blender, headless, as an independent reader of the GLBs the project writes (developer tool).

Debian's ``blender`` 3.4 runs its glTF importer in the system Python 3.11, which needs numpy
older than 1.24; `scripts/install_blender.sh` installs Blender and such a numpy into
``.blender-numpy`` (or ``$S2M_BLENDER_NUMPY``), put on Blender's PYTHONPATH for these runs only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = Path(__file__).resolve().parent / "blender_import.py"
PREFIX = "S2M_BLENDER "


def blender_executable() -> str | None:
    return os.environ.get("S2M_BLENDER") or shutil.which("blender")


def numpy_dir() -> Path:
    return Path(os.environ.get("S2M_BLENDER_NUMPY", ROOT / ".blender-numpy"))


def missing_reason() -> str | None:
    """Why Blender cannot import GLBs here (None when it can)."""
    if blender_executable() is None:
        return "blender is not installed (bash scripts/install_blender.sh installs Debian's blender 3.4)"
    if not (numpy_dir() / "numpy").is_dir():
        return (f"no numpy < 1.24 for Blender's glTF importer in {numpy_dir()} "
                "(bash scripts/install_blender.sh installs one)")
    return None


def import_glbs(paths: Sequence[str | Path], timeout: float = 300.0) -> list[dict]:
    """Import each GLB into an empty Blender scene; one report per file (see blender_import.py)."""
    reason = missing_reason()
    if reason:
        raise RuntimeError(reason)
    env = {**os.environ, "PYTHONPATH": str(numpy_dir())}
    proc = subprocess.run([blender_executable() or "blender", "-b", "--factory-startup", "--python-exit-code", "3",
                           "--python", str(SCRIPT), "--", *map(str, paths)],
                          capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    reports = [json.loads(line[len(PREFIX):]) for line in proc.stdout.splitlines() if line.startswith(PREFIX)]
    if proc.returncode != 0 or len(reports) != len(paths):
        raise RuntimeError(f"blender failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return reports
