"""Cost of one optimiser iteration at 48 and 240 frames (physics only, default options).

    .venv/bin/python bench/iterations.py [--drawing examples/drawings/kid.png] [--prompt ...]
    ../baseline/.venv/bin/python bench/iterations.py           # the same with other code

The drawing is rigged and its motion initialised once per clip length; then `optimize_motion`
runs (after a short warm-up run) and the CPU time of the run is divided by the iterations it
took. The process uses one torch thread, as the physics-only optimiser does.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drawing", type=Path, default=ROOT / "examples" / "drawings" / "kid.png")
    parser.add_argument("--prompt", default="a child walking happily")
    parser.add_argument("--frames", type=int, nargs="*", default=[48, 240])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    from pipeline.config import AnimateOptions
    from pipeline.motion import MotionInit
    from pipeline.optimize import optimize_motion
    from pipeline.stages import _load_rig, load_job, prepare_job_dir, run_stage

    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}; {args.drawing.name}, "
          f"\"{args.prompt}\"; best of {args.repeat}\n")
    print("| frames | V | J | iterations run | CPU s | ms / iteration (CPU) | wall s |")
    print("|---|---|---|---|---|---|---|")
    per_iteration = {}
    for frames in args.frames:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            prepare_job_dir(work, args.drawing, "sketch", args.prompt, AnimateOptions.parse({"frames": frames}))
            run_stage("init", work)
            job, options = load_job(work)
            rig = _load_rig(work, job)
            init = MotionInit.load(work / "init.npz")
        optimize_motion(rig, init, AnimateOptions.parse({"frames": frames, "optimize": {"iterations": 3}}))
        runs = []
        for _ in range(args.repeat):
            c, t = time.process_time(), time.perf_counter()
            res = optimize_motion(rig, init, options)
            runs.append((time.process_time() - c, time.perf_counter() - t, res.iterations))
        cpu, wall, its = min(runs)
        per_iteration[frames] = 1000 * cpu / its
        print(f"| {frames} | {len(rig.mesh.vertices)} | {rig.skeleton.num_joints} | {its} | {cpu:.2f} | "
              f"{per_iteration[frames]:.1f} | {wall:.2f} |")
    if len(per_iteration) == 2:
        (a, ta), (b, tb) = sorted(per_iteration.items())
        print(f"\ncost per iteration × {tb / ta:.2f} for frames × {b / a:.1f}")


if __name__ == "__main__":
    main()
