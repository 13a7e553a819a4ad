"""Run the semantic suite and print its table (used by `bench/semantic.py` and the test)."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from tests.semantic.cases import CASES
from tests.semantic.harness import Outcome, available, run_case


def run_all(out_dir: Path | None = None, only: str | None = None, progress=None) -> list[Outcome]:
    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="s2m-semantic-"))
    cases = [c for c in CASES if available(c) and (only is None or only in c.source or only in c.prompt)]
    outcomes = []
    for k, case in enumerate(cases):
        outcomes.append(run_case(case, out_dir))
        if progress:
            progress(k + 1, len(cases), outcomes[-1])
    return outcomes


def table(outcomes: list[Outcome]) -> str:
    rows = ["| source | prompt | body | program | checks | pass | s |", "|---|---|---|---|---|---|---|"]
    for o in outcomes:
        rows.append(f"| {o.case.source} | {o.case.prompt} | {o.morphology} | {o.interpretation} | "
                    f"{'; '.join(o.details)} | {'yes' if o.passed else '**no**'} | {o.seconds:.2f} |")
    n = sum(o.passed for o in outcomes)
    rows.append(f"\n{n} / {len(outcomes)} pass ({n / max(len(outcomes), 1):.0%})")
    return "\n".join(rows)


if __name__ == "__main__":
    res = run_all(only=sys.argv[1] if len(sys.argv) > 1 else None,
                  progress=lambda k, n, o: print(f"[{k}/{n}] {'ok ' if o.passed else 'BAD'} {o.case.source} "
                                                 f"{o.case.prompt!r}: {o.interpretation} | {'; '.join(o.details)}",
                                                 file=sys.stderr, flush=True))
    print(table(res))
