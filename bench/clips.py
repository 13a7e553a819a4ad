"""A 3-clip job (idle, walk, jump) against three single-clip jobs of the same clips.

    .venv/bin/python bench/clips.py [--drawing examples/drawings/kid.png] [--frames 48] [--repeat 1]
    .venv/bin/python bench/clips.py --in-place [--only kid dog cat]

Each job runs all four stages in a fresh Python process, as `sketch2motion animate` would. The
3-clip job rigs once; the three single jobs rig three times and render three previews. Prints a
markdown table (wall and CPU seconds per stage; CPU counts every thread, steadier than wall on a
busy host) with the load average, and saves bench/out/clips.md.

``--in-place``: for each example drawing, one job of two clips, the same walk travelling and in
place; read back from the GLB: the in-place root's horizontal drift and vertical bob, and the
planted feet's slide (the travelling clip's against the ground, the in-place one's against a
ground moving at the reported velocity). Saves bench/out/in_place.md.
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


def in_place_row(drawing: Path, frames: int) -> list:
    """One drawing's walk, travelling and in place (one job, two clips): numbers from the GLB."""
    import numpy as np  # noqa: PLC0415

    from pipeline.config import AnimateOptions  # noqa: PLC0415
    from pipeline.motion import MotionInit  # noqa: PLC0415
    from pipeline.stages import prepare_job_dir, run_stage  # noqa: PLC0415
    from tests.semantic.glb_motion import read_glb  # noqa: PLC0415

    options = AnimateOptions.parse({"frames": frames, "render": {"size": 128, "supersample": 1}, "clips": [
        {"name": "walk", "prompt": "walks forward"},
        {"name": "walk_in_place", "prompt": "walks forward", "root_motion": "in_place"}]})
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        prepare_job_dir(work, drawing, "sketch", "", options)
        for stage in STAGES:
            run_stage(stage, work)
        report = json.loads((work / "report.json").read_text())
        moving, still = (read_glb(work / "animation.glb", n) for n in ("walk", "walk_in_place"))
        init = MotionInit.load(work / "init_1.npz")
    v = np.asarray(report["clips"][1]["velocity_m_s"])
    h, fps = moving.height, report["clips"][1]["fps"]
    feet, planted = init.contacts.foot_joints, np.asarray(init.contacts.planted, bool)

    def slide(pos, ground):
        rel = pos + (np.arange(len(pos)) / fps)[:, None, None] * ground
        speed = np.linalg.norm(np.diff(rel[..., [0, 2]], axis=0), axis=-1) * fps / h
        both = planted[1:] & planted[:-1]
        return float(speed[both].mean()) if both.any() else float("nan")

    pelvis = still.positions[:, 0]
    return [drawing.stem, report["morphology"], float(np.linalg.norm(v)), np.abs(pelvis[:, [0, 2]]).max() / h,
            float(np.ptp(pelvis[:, 1]) / h), slide(moving.positions[:, feet], np.zeros(3)),
            slide(still.positions[:, feet], v)]


def in_place_table(drawings: list[Path], frames: int) -> None:
    load = os.getloadavg()[0]
    rows = [in_place_row(d, frames) for d in drawings]
    header = ["drawing", "body", "speed m/s", "in-place drift (h)", "bob (h)",
              "planted slide, travel (h/s)", "planted slide, in place (h/s)"]
    text = print_table(header, rows, f"In place vs travelling walk, {frames} frames, default "
                                     f"optimisation — {machine()} — load average {load:.1f}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "in_place.md").write_text(text + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drawing", type=Path, default=ROOT / "examples" / "drawings" / "kid.png")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each variant (the faster is kept)")
    parser.add_argument("--in-place", action="store_true", help="the in-place walk table instead")
    parser.add_argument("--only", nargs="*", default=["kid", "dog", "cat", "dino"])
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.drawing, json.loads(args.child), args.frames)
        return
    if args.in_place:
        in_place_table([ROOT / "examples" / "drawings" / f"{n}.png" for n in args.only], args.frames)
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
