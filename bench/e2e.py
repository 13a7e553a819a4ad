"""End-to-end time per stage and peak memory on the example drawings.

    .venv/bin/python bench/e2e.py [--only dog fish ...] [--frames 48] [--iterations N]

Each drawing (with its first prompt) runs all four stages in a fresh Python process, as
`sketch2motion animate` would, so the peak RSS printed is that of one whole job. Prints a
markdown table and saves bench/out/e2e.png (stacked seconds per stage) and bench/out/e2e.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, machine, print_table  # noqa: E402

STAGES = ("init", "optimize", "secondary", "render")


def child(drawing: Path, prompt: str, frames: int, iterations: int | None) -> None:
    """Run one job in this process and print its numbers as JSON (the parent parses it)."""
    from common import peak_rss_mb  # noqa: PLC0415

    from pipeline.config import AnimateOptions  # noqa: PLC0415
    from pipeline.stages import prepare_job_dir, run_stage  # noqa: PLC0415

    data = {"frames": frames}
    if iterations is not None:
        data["optimize"] = {"iterations": iterations}
    options = AnimateOptions.parse(data)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        prepare_job_dir(work, drawing, "sketch", prompt, options)
        seconds, cpu = {}, {}
        for stage in STAGES:
            t, c = time.perf_counter(), time.process_time()
            run_stage(stage, work)
            seconds[stage] = time.perf_counter() - t
            cpu[stage] = time.process_time() - c   # all threads; steadier than wall on a busy host
        wall = time.perf_counter() - t0
        info = json.loads((work / "init.json").read_text())
    print(json.dumps({"seconds": seconds, "cpu": cpu, "wall": wall, "peak_mb": peak_rss_mb(),
                      "vertices": info["vertices"], "faces": info["faces"], "joints": info["joints"],
                      "morphology": info["morphology"], "action": info["action"]}))


def first_prompts(examples: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    with open(examples / "prompts.tsv", newline="") as fh:
        for row in csv.DictReader(fh, delimiter="\t"):
            out.setdefault(row["drawing"], row["prompt"])
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = [r["name"] for r in rows]
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(rows) + 2), 4), dpi=110)
    bottom = [0.0] * len(rows)
    for stage in STAGES:
        vals = [r["seconds"][stage] for r in rows]
        ax.bar(names, vals, bottom=bottom, label=stage)
        bottom = [b + v for b, v in zip(bottom, vals)]
    ax.axhline(30, color="k", ls="--", lw=1, label="30 s target")
    ax.set_ylabel("seconds")
    ax.set_title(f"sketch2motion per stage — {machine()}", fontsize=9)
    ax.legend(fontsize=8)
    plt.setp(ax.get_xticklabels(), rotation=40, ha="right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=Path, default=ROOT / "examples")
    parser.add_argument("--only", nargs="*")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--iterations", type=int)
    parser.add_argument("--child", nargs=2, metavar=("DRAWING", "PROMPT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(Path(args.child[0]), args.child[1], args.frames, args.iterations)
        return
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, prompt in first_prompts(args.examples).items():
        if args.only and name not in args.only:
            continue
        cmd = [sys.executable, __file__, "--frames", str(args.frames), "--child",
               str(args.examples / "drawings" / f"{name}.png"), prompt]
        if args.iterations is not None:
            cmd[2:2] = ["--iterations", str(args.iterations)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if proc.returncode != 0:
            print(f"{name}: failed\n{proc.stderr[-2000:]}", file=sys.stderr)
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        r["name"], r["prompt"] = name, prompt
        rows.append(r)
        print(f"{name}: {r['wall']:.1f} s, {r['peak_mb']:.0f} MiB", flush=True)
    if not rows:
        sys.exit("nothing ran")
    header = ["drawing", "morphology / action", "V", "F", "J", *STAGES, "total s", "CPU s",
              "peak RSS MiB"]
    table = [[r["name"], f"{r['morphology']} / {r['action']}", r["vertices"], r["faces"], r["joints"],
              *[r["seconds"][s] for s in STAGES], r["wall"], sum(r["cpu"].values()), r["peak_mb"]]
             for r in rows]
    n = len(rows)
    table.append(["mean (RSS: max)", "", "", "", "", *[sum(r["seconds"][s] for r in rows) / n for s in STAGES],
                  sum(r["wall"] for r in rows) / n, sum(sum(r["cpu"].values()) for r in rows) / n,
                  max(r["peak_mb"] for r in rows)])
    text = print_table(header, table, f"End to end, {args.frames} frames, default options, "
                                      f"guidance none — machine: {machine()}")
    (OUT / "e2e.md").write_text(text + "\n")
    plot(rows, OUT / "e2e.png")
    print(f"saved {OUT / 'e2e.png'} and {OUT / 'e2e.md'}")


if __name__ == "__main__":
    main()
