"""The table of error codes in README.md, generated from `pipeline.errors.ErrorCode`.

    .venv/bin/python tools/error_codes.py            # print the table
    .venv/bin/python tools/error_codes.py --write    # rewrite README.md's table in place
    .venv/bin/python tools/error_codes.py --check    # exit 1 when README.md's table is stale

The table sits between the markers ``<!-- error-codes:start -->`` and ``<!-- error-codes:end -->``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.errors import ErrorCode  # noqa: E402

README = ROOT / "README.md"
START, END = "<!-- error-codes:start -->", "<!-- error-codes:end -->"
KIND_TITLES = {"input": "your input", "request": "the request", "service": "the service"}


def table() -> str:
    """The Markdown table: one row per code, grouped by whose problem it is."""
    rows = ["| code | about | meaning |", "| --- | --- | --- |"]
    for kind in KIND_TITLES:
        rows += [f"| `{c.value}` | {KIND_TITLES[kind]} | {c.description} |" for c in ErrorCode
                 if c.kind == kind]
    return "\n".join(rows)


def readme_table(text: str) -> str:
    """The table currently between the markers (ValueError when they are missing)."""
    start, end = text.index(START) + len(START), text.index(END)
    return text[start:end].strip()


def with_table(text: str) -> str:
    start, end = text.index(START) + len(START), text.index(END)
    return text[:start] + "\n" + table() + "\n" + text[end:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help="rewrite README.md's table")
    group.add_argument("--check", action="store_true", help="fail when README.md's table is stale")
    args = parser.parse_args(argv)
    text = README.read_text(encoding="utf-8")
    if args.write:
        README.write_text(with_table(text), encoding="utf-8")
    elif args.check:
        if readme_table(text) != table():
            print("README.md's error table is stale: run tools/error_codes.py --write", file=sys.stderr)
            return 1
    else:
        print(table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
