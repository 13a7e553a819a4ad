"""The semantic suite's table: every prompt, the program it was read as, each check's numbers.

    .venv/bin/python bench/semantic.py [--only TEXT] [--out DIR]

Each case rigs its source once (synthetic rigs, the example drawings, the shared children's
drawings), animates the prompt (48 frames, 12 optimiser iterations), exports the GLB, reads the
joints back from the file and checks what the sentence asks for (`tests/semantic/checks.py`).
Prints a markdown table and the pass rate; saves bench/out/semantic.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from common import OUT, machine  # noqa: E402

from tests.semantic.run import run_all, table  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="cases whose source or prompt contains this text")
    ap.add_argument("--out", type=Path, help="keep the GLBs here")
    args = ap.parse_args()
    t0 = time.perf_counter()
    outcomes = run_all(args.out, args.only, progress=lambda k, n, o: print(
        f"[{k}/{n}] {'ok ' if o.passed else 'BAD'} {o.case.source}: {o.case.prompt}", file=sys.stderr, flush=True))
    text = f"{machine()}\n\n{table(outcomes)}\n\nwall time {time.perf_counter() - t0:.0f} s\n"
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "semantic.md").write_text(text)


if __name__ == "__main__":
    main()
