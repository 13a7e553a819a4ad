"""Run one semantic case end to end — rig, prompt → program → NURBS → optimise → GLB — then
read the GLB back and apply the case's checks. Rigs are built once per (source, body class)
and shared by every prompt on them; the optimiser runs few iterations (the checks are about
what the motion does, which the procedural program decides and the physics only refines)."""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from pipeline.config import AnimateOptions
from pipeline.types import Rig
from tests.semantic.checks import Check
from tests.semantic.glb_motion import read_glb

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "drawings"
SHARED = ROOT.parent / "shared" / "data" / "drawings"
FRAMES, FPS, ITERATIONS = 48, 24, 12


@dataclass
class Case:
    """source: "synthetic:<kind>", "example:<name>" or "shared:<name>"; checks: all must pass."""

    source: str
    prompt: str
    checks: list[Check]
    frames: int = FRAMES


@dataclass
class Outcome:
    case: Case
    passed: bool
    details: list[str]
    interpretation: str
    morphology: str
    seconds: float
    glb: Path | None = None
    main_action: str = ""
    failures: list[str] = field(default_factory=list)


def shared_dir() -> Path:
    """The shared drawings: beside the checkout (worktrees), or inside it."""
    for cand in (SHARED, ROOT / "shared" / "data" / "drawings"):
        if cand.exists():
            return cand
    return SHARED


@lru_cache(maxsize=None)
def base_rig(source: str) -> Rig:
    """The rig of a case's source, built once."""
    kind, name = source.split(":", 1)
    if kind == "synthetic":
        from tools.synthetic import make_rig  # noqa: PLC0415

        return make_rig(name)
    from pipeline.rigging import rig_from_upload  # noqa: PLC0415

    if kind == "example":
        return rig_from_upload(EXAMPLES / f"{name}.png", AnimateOptions()).rig
    folder = shared_dir() / name
    return rig_from_upload(folder / "texture.png", AnimateOptions(), mask_path=folder / "mask.png").rig


def available(case: Case) -> bool:
    kind, name = case.source.split(":", 1)
    if kind == "shared":
        return (shared_dir() / name / "texture.png").exists()
    return kind != "example" or (EXAMPLES / f"{name}.png").exists()


def run_case(case: Case, out_dir: Path, iterations: int = ITERATIONS) -> Outcome:
    """Animate the case as a job would (the prompt may settle the body class) and check the GLB."""
    from pipeline.io.gltf_export import export_glb  # noqa: PLC0415
    from pipeline.motion import init_motion  # noqa: PLC0415
    from pipeline.optimize import optimize_motion  # noqa: PLC0415
    from pipeline.stages import _morphology_from_prompt  # noqa: PLC0415
    from pipeline.types import Animation, SecondaryMotion  # noqa: PLC0415

    t0 = time.perf_counter()
    options = AnimateOptions.parse({"frames": case.frames, "fps": FPS, "optimize": {"iterations": iterations}})
    rig, _ = _morphology_from_prompt(base_rig(case.source), case.prompt, options)
    init = init_motion(rig, case.prompt, options)
    res = optimize_motion(rig, init, options, prompt=case.prompt)
    anim = Animation(rig, res.motion, float(FPS), SecondaryMotion.empty(case.frames))
    out_dir.mkdir(parents=True, exist_ok=True)
    glb = out_dir / (hashlib.sha1(f"{case.source}\n{case.prompt}".encode()).hexdigest()[:12] + ".glb")
    export_glb(anim, glb)
    motion = read_glb(glb)
    results = [c(motion) for c in case.checks]
    details = [d for _, d in results]
    failures = [d for ok, d in results if not ok]
    return Outcome(case, not failures, details, init.interpretation, rig.morphology,
                   time.perf_counter() - t0, glb, init.action.action if init.action else "", failures)
