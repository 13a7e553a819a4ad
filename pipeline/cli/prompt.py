"""`sketch2motion parse-prompt [--json] TEXT|-`: the motion program the pipeline reads from a
prompt (segments, layers, parts, sides, counts, paths) and its single-action class."""

from __future__ import annotations

import sys

import click

from pipeline.errors import InputError
from pipeline.io.jsonio import dumps


def _record(text: str, program) -> dict:
    """The single-action class's fields at the top (as before programs existed), the program
    beside them."""
    return {"prompt": text, **program.main.to_dict(), "main_verb": program.main_verb,
            "interpretation": program.describe(),
            "unused_words": program.unused, "program": program.to_dict()}


@click.command("parse-prompt")
@click.argument("text")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object instead of a summary")
@click.option("--no-model", is_flag=True, help="word rules only (no sentence-embedding fallback)")
def command(text: str, as_json: bool, no_model: bool) -> None:
    """Read the motion program and the single action, speed, intensity and direction from TEXT.

    With TEXT "-", read one prompt per line from stdin and print one JSON object per line (the
    embedding model is loaded once for the whole batch; blank lines are skipped).
    """
    from pipeline.io.inputs import check_prompt  # noqa: PLC0415
    from pipeline.motion.program import parse_programs  # noqa: PLC0415

    if text == "-":
        lines = [l.rstrip("\n") for l in sys.stdin if l.strip()]
        valid, errors = [], {}
        for i, line in enumerate(lines):
            try:
                check_prompt(line)
                valid.append(i)
            except InputError as exc:
                errors[i] = exc
        specs = dict(zip(valid, parse_programs([lines[i] for i in valid], use_model=not no_model)))
        for i, line in enumerate(lines):
            out = ({"prompt": line, "error": errors[i].to_dict()} if i in errors
                   else _record(line.strip(), specs[i]))
            click.echo(dumps(out))
        return
    try:
        program = parse_programs([text], use_model=not no_model)[0]
    except InputError as exc:
        if as_json:
            click.echo(dumps({"prompt": text, "error": exc.to_dict()}))
        else:
            click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(dumps(_record(text.strip(), program)))
        return
    spec = program.main
    click.echo(f"{program.main_verb} (single-action class {spec.action}, confidence {spec.confidence:.2f}): "
               f"speed ×{spec.speed:.2f}, intensity ×{spec.intensity:.2f}, direction {spec.direction}")
    click.echo(f"program: {program.describe()}")
    if program.unused:
        click.echo(f"unused words: {', '.join(program.unused)}")
    for e in spec.evidence:
        click.echo(f"  - {e}")
