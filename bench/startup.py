"""Start-up: how long until a job shows its first progress, from a cold process and in a worker.

    .venv/bin/python bench/startup.py [--before ../baseline] [--repeat 3]

"cold CLI": a fresh process doing what `sketch2motion animate` does (import the command, write the
job folder, run the init stage): seconds from the process's start to the first progress report
and to the end of init. "worker": a fresh process set up like a worker's pool child (the stage
code imported before the fork, then `pipeline.stages.warm_up` where the code has it, as
`worker_process_init` runs it), then two jobs' init stages one after the other: start-up time,
then each job's time to first progress and its init seconds. Two prompts: one the rules read,
one only the sentence model understands (its first use loads the model and the prototypes).
With ``--before`` every measurement also runs with that checkout's code, alternating.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROMPTS = ("a child walking happily", "the kid celebrates a goal")


def _init_timed(drawing: Path, prompt: str) -> dict:
    """Run one job's init stage in this process: seconds to its first progress and to its end."""
    import tempfile  # noqa: PLC0415

    from pipeline.cli.animate import build_options  # noqa: PLC0415
    from pipeline.stages import prepare_job_dir, run_stage  # noqa: PLC0415

    first: list[float] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        prepare_job_dir(Path(tmp), drawing, "sketch", prompt, build_options(None))
        run_stage("init", Path(tmp), lambda f, m="": first.append(time.perf_counter()) if not first else None)
    return {"first_progress": first[0] - t0, "init": time.perf_counter() - t0}


def child_cold(drawing: Path, prompt: str, started: float) -> None:
    r = _init_timed(drawing, prompt)
    now = time.time()
    print(json.dumps({"first_progress": now - started - (r["init"] - r["first_progress"]),
                      "init": now - started}))


def child_worker(drawing: Path, prompt: str) -> None:
    import pipeline.stages as stages  # noqa: PLC0415 (a worker's main process imports it before forking)

    t0 = time.perf_counter()
    warm_up = getattr(stages, "warm_up", None)
    if warm_up is not None:
        warm_up()
    start_up = time.perf_counter() - t0
    jobs = [_init_timed(drawing, prompt) for _ in range(2)]
    print(json.dumps({"start_up": start_up, "jobs": jobs}))


def run(code: Path, mode: str, drawing: Path, prompt: str) -> dict:
    python = code / ".venv" / "bin" / "python"
    cmd = [str(python), __file__, "--child", mode, str(drawing), prompt, repr(time.time())]
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", "PYTHONPATH": str(code)}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=code, env=env, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--drawing", type=Path, default=ROOT / "examples" / "drawings" / "kid.png")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        mode, drawing, prompt, started = args.child
        if mode == "cold":
            child_cold(Path(drawing), prompt, float(started))
        else:
            child_worker(Path(drawing), prompt)
        return
    codes = {"after": ROOT} | ({"before": args.before.resolve()} if args.before else {})
    results: dict[tuple[str, str, str], list[dict]] = {}
    for _ in range(args.repeat):
        for prompt in PROMPTS:
            for mode in ("cold", "worker"):
                for label, code in codes.items():
                    results.setdefault((label, mode, prompt), []).append(run(code, mode, args.drawing, prompt))

    def med(label, mode, prompt, key):
        runs = results[(label, mode, prompt)]
        return statistics.median(key(r) for r in runs)

    print(f"\nload average {' '.join(f'{x:.1f}' for x in os.getloadavg())}; median of {args.repeat}; "
          f"drawing {args.drawing.name}\n")
    labels = list(codes)[::-1]
    print("| prompt | measure | " + " | ".join(labels) + " |")
    print("|---|---|" + "---|" * len(labels))
    rows = [("cold CLI: process start → first progress (s)", "cold", lambda r: r["first_progress"]),
            ("cold CLI: process start → init done (s)", "cold", lambda r: r["init"]),
            ("worker child start-up (s)", "worker", lambda r: r["start_up"]),
            ("worker, first job: → first progress (s)", "worker", lambda r: r["jobs"][0]["first_progress"]),
            ("worker, first job: init stage (s)", "worker", lambda r: r["jobs"][0]["init"]),
            ("worker, second job: → first progress (s)", "worker", lambda r: r["jobs"][1]["first_progress"]),
            ("worker, second job: init stage (s)", "worker", lambda r: r["jobs"][1]["init"])]
    for prompt in PROMPTS:
        for name, mode, key in rows:
            cells = [f"{med(label, mode, prompt, key):.2f}" for label in labels]
            print(f"| {prompt} | {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
