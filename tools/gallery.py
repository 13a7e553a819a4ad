"""`sketch2motion gallery [--examples examples] --out DIR`: every example × prompt, on one page.

Runs each bundled drawing with each of its prompts (examples/prompts.tsv) through the pipeline
(resumable job directories under ``DIR/jobs``), checks every result against the product targets
— GLB valid per the Khronos glTF-Validator, ground penetration under 1% of the character's
height, loop seam error under 1e-3 rad for cyclic actions, MP4 decodes to the right number of
frames — and writes ``DIR/index.html`` (videos, contact sheets, the checks) and
``DIR/gallery.json`` (the same numbers).
"""

from __future__ import annotations

import html
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import click

from pipeline.cli.animate import build_options
from pipeline.errors import InputError
from pipeline.io.jsonio import dumps
from tools.evaluate import Case, read_cases, run_case

PENETRATION_LIMIT = 0.01   # fraction of character height
SEAM_LIMIT = 1e-3          # radians


@dataclass
class Entry:
    """One gallery result and its checks (None = could not be checked)."""

    name: str
    drawing: str
    prompt: str
    kind: str
    job: str                                  # job directory relative to the gallery folder
    seconds: float = 0.0
    error: str | None = None
    morphology: str = ""
    action: str = ""
    cyclic: bool = False
    penetration: float = math.nan
    seam: float = math.nan
    glb_errors: list[str] | None = None
    glb_warnings: int | None = None
    mp4_frames: int | None = None
    frames: int = 0
    checks: dict[str, bool | None] = field(default_factory=dict)

    def passed(self) -> bool:
        return self.error is None and all(v is not False for v in self.checks.values())


def check_video(path: Path, frames: int) -> tuple[int | None, bool]:
    """(decoded frame count, decodes as H.264 with exactly ``frames`` frames)."""
    from pipeline.io.video import probe_mp4  # noqa: PLC0415

    try:
        info = probe_mp4(path)
    except Exception:  # noqa: BLE001 (any decoder failure is the finding itself)
        return None, False
    return info.frames, info.frames == frames and info.codec == "h264"


def validate_all(paths: list[Path]) -> list[dict | None]:
    """Khronos validator reports (one Node process for all files); None when it is unavailable."""
    from tools.gltf_validator import validate_files, validator_available  # noqa: PLC0415

    if not paths or not validator_available():
        return [None] * len(paths)
    reports: list[dict | None] = list(validate_files(paths, timeout=60 + 10 * len(paths)))
    return reports


def apply_checks(entry: Entry, report: dict, workdir: Path) -> None:
    m = report.get("metrics", {})
    entry.morphology, entry.action = report.get("morphology", ""), report.get("action", "")
    entry.cyclic = bool(report.get("action_detail", {}).get("cyclic"))
    entry.frames = int(report.get("frames", 0))
    entry.penetration = float(m.get("penetration_max", math.nan))
    entry.seam = float(m.get("loop_seam_error", math.nan))
    entry.checks["feet on the ground"] = bool(entry.penetration < PENETRATION_LIMIT)
    entry.checks["seamless loop"] = bool(entry.seam < SEAM_LIMIT) if entry.cyclic else None
    entry.mp4_frames, entry.checks["MP4 decodes"] = check_video(workdir / "preview.mp4", entry.frames)


def apply_validation(entry: Entry, report: dict | None) -> None:
    from tools.gltf_validator import error_messages  # noqa: PLC0415

    if report is None:
        entry.checks["GLB valid"] = None
        return
    entry.glb_errors = error_messages(report)
    entry.glb_warnings = int(report.get("issues", {}).get("numWarnings", 0))
    entry.checks["GLB valid"] = not entry.glb_errors


def build_gallery(cases: list[Case], out_dir: Path, options, echo=click.echo) -> list[Entry]:
    entries, glbs = [], []
    for case in cases:
        workdir = out_dir / "jobs" / case.name
        entry = Entry(case.name, case.input_path.name, case.prompt, case.kind,
                      os.path.relpath(workdir, out_dir))
        t0 = time.perf_counter()
        try:
            report = run_case(case, workdir, options)
            apply_checks(entry, report, workdir)
            glbs.append((entry, workdir / "animation.glb"))
        except InputError as exc:
            entry.error = f"{exc.code}: {exc.message}"
        except Exception as exc:  # noqa: BLE001 (the gallery shows the failure and goes on)
            entry.error = f"{type(exc).__name__}: {exc}"
        entry.seconds = time.perf_counter() - t0
        echo(f"{case.name:<14} {entry.seconds:6.1f} s  {entry.error or entry.morphology + ' / ' + entry.action}")
        entries.append(entry)
    for entry, validation in zip([e for e, _ in glbs], validate_all([p for _, p in glbs])):
        apply_validation(entry, validation)
    return entries


# ----------------------------------------------------------------------------- page


def _badge(name: str, ok: bool | None) -> str:
    cls, mark = {True: ("ok", "✓"), False: ("bad", "✗"), None: ("na", "–")}[ok]
    return f'<span class="badge {cls}">{mark} {html.escape(name)}</span>'


def _num(x: float, fmt: str) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _card(e: Entry, drawings_rel: str) -> str:
    job = html.escape(e.job)
    drawing = f'<img class="drawing" src="{html.escape(drawings_rel)}/{html.escape(e.drawing)}" alt="drawing">'
    if e.error:
        body = f'<p class="error">{html.escape(e.error)}</p>'
    else:
        body = (f'<video src="{job}/preview.mp4" autoplay loop muted playsinline></video>'
                f'<p>{html.escape(e.morphology)} · {html.escape(e.action)}'
                f'{" (cyclic)" if e.cyclic else ""} · {e.seconds:.0f} s</p>'
                f'<p>penetration {_num(e.penetration * 100, ".2f")}% of height · '
                f'seam {_num(e.seam, ".1e")} rad · frames {e.mp4_frames}/{e.frames}</p>'
                f'<p>{" ".join(_badge(k, v) for k, v in e.checks.items())}</p>'
                + (f'<p class="error">{html.escape("; ".join(e.glb_errors[:3]))}</p>' if e.glb_errors else "")
                + f'<p><a href="{job}/report.html">report</a> · <a href="{job}/animation.glb">GLB</a>'
                  f' · <a href="{job}/contact_sheet.png">contact sheet</a></p>'
                  f'<a href="{job}/contact_sheet.png">'
                  f'<img class="sheet" src="{job}/contact_sheet.png" alt="frames"></a>')
    return (f'<div class="card {"pass" if e.passed() else "fail"}"><h3>{html.escape(e.prompt)}</h3>'
            f'<div class="pair">{drawing}</div>{body}</div>')


def write_index(entries: list[Entry], out_dir: Path, drawings_dir: Path) -> Path:
    drawings_rel = os.path.relpath(drawings_dir, out_dir)
    checks = sorted({k for e in entries for k in e.checks})
    summary = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{sum(e.checks.get(k) is True for e in entries)}</td>"
        f"<td>{sum(e.checks.get(k) is False for e in entries)}</td>"
        f"<td>{sum(e.checks.get(k) is None for e in entries)}</td></tr>" for k in checks)
    failed = sum(e.error is not None for e in entries)
    cards = "\n".join(_card(e, drawings_rel) for e in entries)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Sketch2Motion gallery</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
body{{font:14px/1.4 system-ui,sans-serif;margin:0 auto;max-width:1400px;padding:1rem;color:#222}}
.grid{{display:grid;grid-template-columns:repeat(auto-fill,minmax(330px,1fr));gap:1rem}}
.card{{border:1px solid #ddd;border-radius:8px;padding:.6rem;background:#fff}}
.card.fail{{border-color:#d33;background:#fff6f6}} h3{{font-size:1rem;margin:.2rem 0 .5rem}}
video,.sheet{{width:100%;border-radius:6px;border:1px solid #eee}}
.drawing{{width:45%;float:right;margin-left:.4rem;border:1px solid #eee}}
.badge{{display:inline-block;border-radius:4px;padding:0 .35rem;margin:.1rem;font-size:.8rem}}
.ok{{background:#dfd}} .bad{{background:#fcc}} .na{{background:#eee;color:#777}} .error{{color:#b00}}
table{{border-collapse:collapse}} th,td{{border-bottom:1px solid #eee;padding:.2rem .7rem;text-align:left}}
</style></head><body>
<h1>Sketch2Motion gallery</h1>
<p>{len(entries)} results from {len({e.drawing for e in entries})} drawings; {failed} failed to run.
Targets: GLB valid (Khronos glTF-Validator), penetration &lt; {PENETRATION_LIMIT:.0%} of height,
loop seam error &lt; {SEAM_LIMIT:g} rad for cyclic actions, MP4 decodes with every frame.</p>
<table><tr><th>check</th><th>pass</th><th>fail</th><th>n/a</th></tr>{summary}</table>
<div class="grid">
{cards}
</div></body></html>
"""
    out = out_dir / "index.html"
    out.write_text(page, encoding="utf-8")
    return out


@click.command("gallery")
@click.option("--examples", "examples_dir", default="examples", show_default=True,
              type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="folder with drawings/ and prompts.tsv")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path))
@click.option("--only", multiple=True, help="only these drawings (file stems); repeatable")
@click.option("--limit", type=int, help="only the first N results")
@click.option("--frames", type=int)
@click.option("--iterations", type=int)
@click.option("--options", "options_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--strict", is_flag=True, help="exit 1 when any result fails a check")
def command(examples_dir: Path, out_dir: Path, only: tuple[str, ...], limit: int | None,
            frames: int | None, iterations: int | None, options_file: Path | None,
            strict: bool) -> None:
    """Render every example drawing × prompt into OUT/index.html with its checks."""
    drawings = examples_dir / "drawings"
    try:
        options = build_options(options_file, frames=frames, iterations=iterations)
        cases = read_cases(drawings, examples_dir / "prompts.tsv", only)[:limit]
    except InputError as exc:
        click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = build_gallery(cases, out_dir, options)
    records = [{k: None if isinstance(v, float) and math.isnan(v) else v
                for k, v in asdict(e).items()} for e in entries]
    (out_dir / "gallery.json").write_text(dumps(records, indent=2), encoding="utf-8")
    index = write_index(entries, out_dir, drawings)
    passed = sum(e.passed() for e in entries)
    click.echo(f"{passed}/{len(entries)} results pass every check\n  {index}")
    if strict and passed < len(entries):
        sys.exit(1)
