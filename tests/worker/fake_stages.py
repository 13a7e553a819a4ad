"""A stand-in for `pipeline.stages` with the same contract (`pipeline.stages.StageRunner`), for
unit tests of the task logic: `StageContext(..., stages=fake_stages)`.

Each stage writes its outputs atomically and then a marker; ``work.log`` in the job directory
gets one line per stage actually executed, so tests can count real work. Behaviour is steered by
environment variables: FAKE_STAGE_STEPS progress calls per stage, FAKE_STAGE_DELAY seconds
between them, and prompts steer faults: "fail-input" makes init raise an InputError,
"crash-worker" makes optimize end its worker process abruptly (every attempt), and "big-output"
makes render write FAKE_BIG_OUTPUT_BYTES (64 MiB by default) for a disk that cannot hold them,
and "wedge-consumer" makes init create FAKE_WEDGE_FILE, which wedges the fake worker's consumer
(`tests.worker.fake_worker`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from pipeline.errors import InputError
from pipeline.progress import null_progress
from pipeline.stages import STAGES  # the same stage list as the real stages
__all__ = ["STAGES", "run_stage", "stage_is_done"]
OUTPUTS = {"init": ["rig.glb", "init.json"], "optimize": ["motion.npz"], "secondary": ["secondary.npz"],
           "render": ["animation.glb", "report.json"]}
STAGE_OUTPUTS = OUTPUTS


def _marker(stage: str, workdir: Path) -> Path:
    return Path(workdir) / ".stages" / f"{stage}.json"


def stage_is_done(stage: str, workdir: Path) -> bool:
    return _marker(stage, workdir).exists()


def _write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def run_stage(stage: str, workdir: Path, progress=null_progress) -> list[str]:
    workdir = Path(workdir)
    if stage_is_done(stage, workdir):
        return list(OUTPUTS[stage])
    job = json.loads((workdir / "job.json").read_text())
    if stage == "init" and job["prompt"] == "fail-input":
        raise InputError("no_shape_found", "the drawing is blank", field="sketch")
    # Count work in the job directory itself, also when the worker runs the stage in an attempt
    # directory (`.attempts/<run id>` inside it).
    job_dir = workdir.parent.parent if workdir.parent.name == ".attempts" else workdir
    with open(job_dir / "work.log", "a") as log:
        log.write(stage + "\n")
    if stage == "init" and job["prompt"] == "wedge-consumer" and os.environ.get("FAKE_WEDGE_FILE"):
        Path(os.environ["FAKE_WEDGE_FILE"]).touch()
    if stage == "optimize" and job["prompt"] == "crash-worker":
        os._exit(70)  # as if the machine died mid-stage: no clean-up, no exception
    if stage == "render" and job["prompt"] == "big-output":
        with open(workdir / "animation.glb", "wb") as out:
            for _ in range(int(os.environ.get("FAKE_BIG_OUTPUT_BYTES", str(64 << 20))) >> 20):
                out.write(b"\0" * (1 << 20))
    steps = int(os.environ.get("FAKE_STAGE_STEPS", "4"))
    delay = float(os.environ.get("FAKE_STAGE_DELAY", "0"))
    for step in range(steps):
        progress(step / steps, f"step {step}")
        time.sleep(delay)
    for name in OUTPUTS[stage]:
        _write(workdir / name, f"{stage}:{name}:{job['prompt']}".encode())
    (workdir / ".stages").mkdir(exist_ok=True)
    _write(_marker(stage, workdir), json.dumps({"artifacts": OUTPUTS[stage]}).encode())
    progress(1.0, "done")
    return list(OUTPUTS[stage])
