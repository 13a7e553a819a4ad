"""Make the example results the web page plays on a first visit: three bundled drawings animated
by the project's own pipeline, small enough to ship with the page.

    .venv/bin/python tools/make_web_examples.py            # writes api/static/examples/

Each example is `api/static/examples/<name>.glb` (at most `MAX_BYTES`); `examples.json` lists
them with the prompt and what the prompt was read as (from the job's report). A test
(tests/tools/test_web_examples.py) keeps them valid glTF, small, and in step with the list.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "api" / "static" / "examples"
MANIFEST = OUT / "examples.json"
MAX_BYTES = 300 * 1024
# name, drawing in examples/drawings, prompt: one biped, one quadruped, one flying body.
EXAMPLES = (
    ("kid-waving", "kid.png", "a kid waving hello"),
    ("dog-running", "dog.png", "a dog running happily"),
    ("eagle-flying", "eagle.png", "an eagle flying in a circle"),
)
# Small on purpose: a short clip, a coarse mesh, a few optimisation steps.
OPTIONS = {"frames": 24, "fps": 12, "seed": 0, "optimize": {"iterations": 20},
           "rig": {"working_size": 512, "face_budget": 2500},
           "render": {"size": 96, "supersample": 1}}


def animate(drawing: Path, prompt: str, workdir: Path) -> dict:
    """Run the whole pipeline (the `animate` command) and return its report."""
    options = workdir / "options.json"
    options.write_text(json.dumps(OPTIONS))
    subprocess.run([sys.executable, "-c", "from pipeline.cli import main; main()", "animate", str(drawing),
                    "--prompt", prompt, "--out", str(workdir / "out"), "--options", str(options), "--quiet"],
                   cwd=ROOT, check=True)
    return json.loads((workdir / "out" / "report.json").read_text())


def make(out: Path = OUT) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for name, drawing, prompt in EXAMPLES:
        with tempfile.TemporaryDirectory(prefix="s2m-example-") as tmp:
            report = animate(ROOT / "examples" / "drawings" / drawing, prompt, Path(tmp))
            glb = Path(tmp) / "out" / "animation.glb"
            size = glb.stat().st_size
            if size > MAX_BYTES:
                raise SystemExit(f"{name}: {size} bytes, more than the {MAX_BYTES} an example may have")
            shutil.copyfile(glb, out / f"{name}.glb")
        entries.append({"name": name, "file": f"{name}.glb", "drawing": drawing, "prompt": prompt,
                        "read_as": report["interpretation"]["text"], "action": report["action"],
                        "morphology": report["morphology"], "duration_s": round(report["duration_s"], 3)})
        print(f"{name}: {size / 1024:.0f} KB, {report['morphology']}, {report['interpretation']['text']}")
    (out / "examples.json").write_text(json.dumps({"options": OPTIONS, "examples": entries}, indent=2) + "\n")
    return entries


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=OUT)
    make(parser.parse_args().out)


if __name__ == "__main__":
    main()
