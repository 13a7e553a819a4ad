"""`sketch2motion parse-prompt [--json] TEXT|-`: what action the pipeline reads from a prompt."""

from __future__ import annotations

import json
import sys

import click

from pipeline.errors import InputError


def _record(text: str, spec) -> dict:
    return {"prompt": text, **spec.to_dict()}


@click.command("parse-prompt")
@click.argument("text")
@click.option("--json", "as_json", is_flag=True, help="print a JSON object instead of a summary")
@click.option("--no-model", is_flag=True, help="word rules only (no sentence-embedding fallback)")
def command(text: str, as_json: bool, no_model: bool) -> None:
    """Read the action, speed, intensity and direction from TEXT.

    With TEXT "-", read one prompt per line from stdin and print one JSON object per line (the
    embedding model is loaded once for the whole batch; blank lines are skipped).
    """
    from pipeline.io.inputs import check_prompt  # noqa: PLC0415
    from pipeline.motion.prompt import parse_prompts  # noqa: PLC0415

    if text == "-":
        lines = [l.rstrip("\n") for l in sys.stdin if l.strip()]
        valid, errors = [], {}
        for i, line in enumerate(lines):
            try:
                check_prompt(line)
                valid.append(i)
            except InputError as exc:
                errors[i] = exc
        specs = dict(zip(valid, parse_prompts([lines[i] for i in valid], use_model=not no_model)))
        for i, line in enumerate(lines):
            out = ({"prompt": line, "error": errors[i].to_dict()} if i in errors
                   else _record(line.strip(), specs[i]))
            click.echo(json.dumps(out))
        return
    try:
        spec = parse_prompts([text], use_model=not no_model)[0]
    except InputError as exc:
        if as_json:
            click.echo(json.dumps({"prompt": text, "error": exc.to_dict()}))
        else:
            click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(json.dumps(_record(text.strip(), spec)))
        return
    click.echo(f"{spec.action} (confidence {spec.confidence:.2f}): speed ×{spec.speed:.2f}, "
               f"intensity ×{spec.intensity:.2f}, direction {spec.direction}")
    for e in spec.evidence:
        click.echo(f"  - {e}")
