"""Every JSON a job writes is strict JSON (RFC 8259): no NaN or Infinity, which browsers'
`JSON.parse` refuses. A metric that does not apply (a jump has no loop seam) is null, and the
document lists it under ``non_finite``."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from PIL import Image

from pipeline.config import AnimateOptions
from pipeline.io.jsonio import loads_strict
from pipeline.stages import prepare_job_dir, run_all
from tests.pipeline.rigging import sketches

SMALL = {"frames": 12, "optimize": {"iterations": 3}, "secondary": {"substeps": 2},
         "rig": {"working_size": 256, "face_budget": 1500}, "render": {"size": 64, "supersample": 1}}


def _run(tmp_path: Path, sketch, prompt: str) -> Path:
    drawing = tmp_path / f"{sketch.name}.png"
    Image.fromarray(sketch.image).save(drawing)
    workdir = tmp_path / sketch.name
    prepare_job_dir(workdir, drawing, "sketch", prompt, AnimateOptions.parse(SMALL))
    run_all(workdir)
    return workdir


def _json_files(workdir: Path) -> list[Path]:
    return sorted(workdir.glob("*.json")) + sorted((workdir / ".stages").glob("*.json"))


@pytest.mark.slow
def test_a_jump_and_a_walk_write_only_strict_json(tmp_path):
    jump = _run(tmp_path, sketches.bunny(), "a bunny jumping")
    walk = _run(tmp_path, sketches.quadruped(), "a dog walking")
    for workdir in (jump, walk):
        files = _json_files(workdir)
        assert {"job.json", "init.json", "optimize.json", "report.json", "joints.json"} <= \
            {f.name for f in files}
        for path in files:
            loads_strict(path.read_text())  # raises on NaN / Infinity
    jumped = loads_strict((jump / "report.json").read_text())
    assert jumped["action_detail"]["cyclic"] is False
    assert jumped["metrics"]["loop_seam_error"] is None
    assert jumped["non_finite"]["$.metrics.loop_seam_error"] == "NaN"
    walked = loads_strict((walk / "report.json").read_text())
    assert walked["action_detail"]["cyclic"] is True
    seam = walked["metrics"]["loop_seam_error"]
    assert isinstance(seam, float) and math.isfinite(seam)
    assert "$.metrics.loop_seam_error" not in walked.get("non_finite", {})
