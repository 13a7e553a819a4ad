"""A 3-clip job (idle, walk, jump) against three single-clip jobs of the same clips.

    .venv/bin/python bench/clips.py [--drawing examples/drawings/kid.png] [--frames 48] [--repeat 1]

Each job runs all four stages in a fresh Python process, as `sketch2motion animate` would. The
3-clip job rigs once; the three single jobs rig three times and render three previews. Prints a
markdown table (wall and CPU seconds per stage; CPU counts every thread, steadier than wall on a
busy host) with the load average, and saves bench/out/clips.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, machine, print_table  # noqa: E402

STAGES = ("init", "optimize", "secondary", "render")
CLIPS = [{"name": "idle", "prompt": "standing idle"}, {"name": "walk", "prompt": "walks forward"},
         {"name": "jump", "prompt": "jumps up"}]


def child(drawing: Path, clips: list[dict], frames: int) -> None:
    """Run one job in this process and print its per-stage seconds as JSON."""
    from pipeline.config import AnimateOptions  # noqa: PLC0415
    from pipeline.stages import prepare_job_dir, run_stage  # noqa: PLC0415

    data: dict = {"frames": frames}
    if len(clips) > 1:
        data["clips"] = clips
    options = AnimateOptions.parse(data)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        prepare_job_dir(work, drawing, "sketch", clips[0]["prompt"], options)
        seconds, cpu = {}, {}
        for stage in STAGES:
            t, c = time.perf_counter(), time.process_time()
            run_stage(stage, work)
            seconds[stage] = time.perf_counter() - t
            cpu[stage] = time.process_time() - c
    print(json.dumps({"seconds": seconds, "cpu": cpu}))


def run_job(drawing: Path, clips: list[dict], frames: int) -> dict:
    cmd = [sys.executable, __file__, "--drawing", str(drawing), "--frames", str(frames),
           "--child", json.dumps(clips)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        sys.exit(f"job failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _sum(jobs: list[dict], key: str) -> dict[str, float]:
    return {s: sum(j[key][s] for j in jobs) for s in STAGES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drawing", type=Path, default=ROOT / "examples" / "drawings" / "kid.png")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each variant (the faster is kept)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.drawing, json.loads(args.child), args.frames)
        return
    load_before = os.getloadavg()
    best: dict[str, dict] = {}
    for _ in range(args.repeat):
        together = run_job(args.drawing, CLIPS, args.frames)
        singles = [run_job(args.drawing, [clip], args.frames) for clip in CLIPS]
        variants = {"one 3-clip job": {"seconds": together["seconds"], "cpu": together["cpu"]},
                    "three 1-clip jobs": {"seconds": _sum(singles, "seconds"), "cpu": _sum(singles, "cpu")}}
        for name, v in variants.items():
            if name not in best or sum(v["cpu"].values()) < sum(best[name]["cpu"].values()):
                best[name] = v
    load_after = os.getloadavg()
    header = ["variant", *[f"{s} s" for s in STAGES], "total s", "total CPU s"]
    rows = [[name, *[v["seconds"][s] for s in STAGES], sum(v["seconds"].values()), sum(v["cpu"].values())]
            for name, v in best.items()]
    a, b = (sum(best[n]["cpu"].values()) for n in ("one 3-clip job", "three 1-clip jobs"))
    rows.append(["3-clip / three jobs (CPU)", "", "", "", "", "", a / b])
    load = f"load average {load_before[0]:.1f} before, {load_after[0]:.1f} after"
    text = print_table(header, rows, f"Clips: {args.drawing.name}, {args.frames} frames per clip, "
                                     f"default options — {machine()} — {load}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "clips.md").write_text(text + "\n")
    print(f"saved {OUT / 'clips.md'}")


if __name__ == "__main__":
    main()
