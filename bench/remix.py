"""Remix against the full job: the same drawing's rig animated again with another prompt.

    .venv/bin/python bench/remix.py [--only kid dog fish] [--rounds 3] [--frames 48]

In one warm process (as a worker runs them; one untimed job first), for each drawing and round:
a full job (rigging + motion) with the drawing's first prompt, then a remix of it
(`pipeline.stages.prepare_remix_dir`: the motion stages only) with a second prompt, the two
alternating so a change of machine load hits both alike. Prints the median seconds per stage,
the remix's share of the full job's time and the load average before and after; saves
bench/out/remix.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, machine, print_table  # noqa: E402

STAGES = ("init", "optimize", "secondary", "render")
REMIX_PROMPT = "jumping up and down happily"


def run_job(workdir: Path) -> dict[str, float]:
    """Every stage of the prepared job in ``workdir``; wall seconds per stage."""
    from pipeline.stages import run_stage  # noqa: PLC0415

    seconds = {}
    for stage in STAGES:
        t0 = time.perf_counter()
        run_stage(stage, workdir)
        seconds[stage] = time.perf_counter() - t0
    return seconds


def full_then_remix(drawing: Path, prompt: str, options, tmp: Path) -> tuple[dict, dict]:
    from pipeline.stages import prepare_job_dir, prepare_remix_dir  # noqa: PLC0415

    full, remix = tmp / "full", tmp / "remix"
    t0 = time.perf_counter()
    prepare_job_dir(full, drawing, "sketch", prompt, options)
    full_s = {"prepare": time.perf_counter() - t0, **run_job(full)}
    t0 = time.perf_counter()
    prepare_remix_dir(remix, full / "rig.glb", REMIX_PROMPT, options, source_dir=full)
    remix_s = {"prepare": time.perf_counter() - t0, **run_job(remix)}
    return full_s, remix_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=["kid", "dog", "fish"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=48)
    args = parser.parse_args()

    from e2e import first_prompts  # noqa: PLC0415
    from pipeline.config import AnimateOptions  # noqa: PLC0415

    examples = ROOT / "examples"
    prompts = first_prompts(examples)
    options = AnimateOptions.parse({"frames": args.frames})
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:  # warm-up: imports, torch's first calls
        full_then_remix(examples / "drawings" / f"{args.only[0]}.png", prompts[args.only[0]], options,
                        Path(tmp))
    rows, shares = [], []
    for name in args.only:
        fulls, remixes = [], []
        for _ in range(args.rounds):
            with tempfile.TemporaryDirectory() as tmp:
                full_s, remix_s = full_then_remix(examples / "drawings" / f"{name}.png", prompts[name],
                                                  options, Path(tmp))
            fulls.append(full_s)
            remixes.append(remix_s)
        for label, runs in (("full", fulls), ("remix", remixes)):
            med = {k: statistics.median(r[k] for r in runs) for k in ("prepare", *STAGES)}
            total = statistics.median(sum(r.values()) for r in runs)
            rows.append([name, label, *[round(med[k], 3) for k in ("prepare", *STAGES)], round(total, 2)])
        share = statistics.median(sum(r.values()) / sum(f.values()) for f, r in zip(fulls, remixes))
        shares.append(share)
        rows.append([name, "remix / full", "", "", "", "", "", f"{100 * share:.0f} %"])
    load_after = os.getloadavg()
    header = ["drawing", "job", "prepare s", "init s", "optimize s", "secondary s", "render s",
              "total s (median)"]
    title = (f"{args.frames} frames, default options, {args.rounds} alternating rounds · "
             f"{machine()} · load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    text = print_table(header, rows, title=title)
    verdict = f"remix / full, median over drawings: {100 * statistics.median(shares):.0f} % (target ≤ 60 %)"
    print(verdict)
    OUT.mkdir(exist_ok=True)
    (OUT / "remix.md").write_text(text + "\n\n" + verdict + "\n")


if __name__ == "__main__":
    main()
