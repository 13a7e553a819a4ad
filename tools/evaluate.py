"""`sketch2motion eval INPUTS_DIR --prompts FILE.tsv --out DIR`: many jobs, one table of metrics.

Every (input, prompt) case runs through `pipeline.stages` once per variant — the full method and
the paper's ablations (no motion init, no physics, no secondary) — each in its own job directory
under ``DIR/jobs``, so an interrupted evaluation resumes where it stopped (done stages are
skipped). Writes ``DIR/metrics.csv`` (one row per case × variant) and ``DIR/metrics.md`` (every
metric per case, means per morphology, and the ablation table). T2VA and MVFC are added when
X-CLIP / CLIP directories are given (or set in S2M_XCLIP_MODEL_DIR / S2M_CLIP_MODEL_DIR); without
them the table says so rather than guessing.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import click
import numpy as np

from pipeline.cli.animate import build_options
from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.inputs import upload_kind
from pipeline.stages import STAGES, prepare_job_dir, run_stage

if TYPE_CHECKING:  # the model-based metrics load lazily
    from pipeline.metrics import EncoderBundle

VARIANTS: dict[str, dict] = {  # variant name → AnimateOptions overrides
    "full": {},
    "no_motion_init": {"no_motion_init": True},
    "no_physics": {"no_physics": True},
    "no_secondary": {"no_secondary": True},
}
VARIANT_TITLES = {"full": "full method", "no_motion_init": "w/o motion initialization",
                  "no_physics": "w/o physics-based regularization",
                  "no_secondary": "w/o secondary motion"}
# Columns of the tables, in order; ↑ higher is better, ↓ lower is better.
METRIC_COLUMNS = [
    ("t2va", "T2VA ↑"), ("mld", "MLD ↓"), ("mvfc", "MVFC ↑"),
    ("foot_skating", "skate ↓"), ("penetration_max", "pen. max ↓"),
    ("penetration_mean", "pen. mean ↓"), ("floating", "float ↓"), ("jitter", "jitter ↓"),
    ("rom_violation_rate", "ROM viol. ↓"), ("rom_violation_max", "ROM max ↓"),
    ("bone_length_error", "bone err ↓"), ("loop_seam_error", "seam ↓"),
]


@dataclass
class Case:
    """One input file with one prompt."""

    name: str          # unique, filesystem-safe: <input stem>-<prompt index>
    input_path: Path
    prompt: str
    kind: str = ""     # expected kind (column "kind" of the TSV, or a drawing's KINDS entry)


@dataclass
class CaseResult:
    case: Case
    variant: str
    workdir: Path
    report: dict = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    error: str | None = None

    def row(self) -> dict:
        r = self.report
        out = {"case": self.case.name, "input": self.case.input_path.name,
               "prompt": self.case.prompt, "variant": self.variant, "kind": self.case.kind,
               "morphology": r.get("morphology", ""), "action": r.get("action", ""),
               "cyclic": r.get("action_detail", {}).get("cyclic", ""),
               "error": self.error or "", "seconds": round(self.seconds, 3)}
        out.update({k: self.metrics.get(k, math.nan) for k, _ in METRIC_COLUMNS})
        out.update({f"time_{s}": r.get("timings", {}).get(s, math.nan) for s in STAGES})
        return out


# ----------------------------------------------------------------------------- cases


def read_cases(inputs_dir: Path, prompts_file: Path, only: tuple[str, ...] = ()) -> list[Case]:
    """Cases from a TSV with columns ``drawing`` (an input file's stem or name) and ``prompt``.

    Raises InputError("invalid_options") for a TSV naming an input that is not in INPUTS_DIR.
    """
    files = {p.stem: p for p in sorted(inputs_dir.iterdir()) if p.is_file()}
    files.update({p.name: p for p in files.values()})
    kinds = _drawing_kinds(inputs_dir)
    with open(prompts_file, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    if rows and not {"drawing", "prompt"} <= set(rows[0]):
        raise InputError("invalid_options", f"{prompts_file} needs the columns drawing and prompt")
    cases: list[Case] = []
    counts: dict[str, int] = {}
    for row in rows:
        key, prompt = row["drawing"].strip(), row["prompt"].strip()
        if not key or not prompt or (only and key not in only):
            continue
        if key not in files:
            raise InputError("invalid_options", f"{prompts_file}: no input named {key!r} in {inputs_dir}")
        path = files[key]
        counts[path.stem] = counts.get(path.stem, 0) + 1
        cases.append(Case(f"{path.stem}-{counts[path.stem]}", path, prompt,
                          (row.get("kind") or kinds.get(path.stem, "")).strip()))
    return cases


def _drawing_kinds(inputs_dir: Path) -> dict[str, str]:
    """The KINDS table of examples/make_drawings.py when INPUTS_DIR is the bundled gallery."""
    script = inputs_dir.parent / "make_drawings.py"
    if not script.is_file():
        return {}
    import importlib.util  # noqa: PLC0415

    spec = importlib.util.spec_from_file_location("make_drawings", script)
    if spec is None or spec.loader is None:
        return {}
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_drawings", module)
    try:
        spec.loader.exec_module(module)
    except Exception:  # noqa: BLE001 (a broken helper script only loses the grouping)
        return {}
    return dict(getattr(module, "KINDS", {}))


# ----------------------------------------------------------------------------- running


def run_case(case: Case, workdir: Path, options: AnimateOptions, progress_for=None) -> dict:
    """All stages of one case in ``workdir`` (resumable); returns report.json."""
    prepare_job_dir(workdir, case.input_path, upload_kind(case.input_path), case.prompt, options)
    for stage in STAGES:
        run_stage(stage, workdir, progress_for(stage) if progress_for else (lambda f, m="": None))
    return json.loads((workdir / "report.json").read_text())


def case_physics_metrics(workdir: Path) -> dict[str, float]:
    """physics_metrics of a finished job, secondary motion included (MLD and penetration must see
    the spring-mass residuals, or the no-secondary ablation would be indistinguishable)."""
    from pipeline.metrics import physics_metrics  # noqa: PLC0415
    from pipeline.motion import MotionInit  # noqa: PLC0415
    from pipeline.stages import load_animation  # noqa: PLC0415

    anim = load_animation(workdir)
    init = MotionInit.load(workdir / "init.npz")
    return physics_metrics(anim.rig, anim.motion, anim.fps, contacts=init.contacts,
                           cyclic=init.cyclic, secondary=anim.secondary)


def render_views(workdir: Path, frames: int = 4, views: int = 4, size: int = 224,
                 elevation: float = 15.0) -> np.ndarray:
    """(frames, views, size, size, 3) uint8: the animation from K azimuths evenly around it,
    at evenly spaced frames (the inputs of MVFC).

    Each frame is moved horizontally so the character's centre is at the origin: MVFC compares
    views of one pose, and framing the whole root path would make a travelling character tiny.
    """
    import torch  # noqa: PLC0415

    from pipeline.render import orbit_cameras, render_frames  # noqa: PLC0415
    from pipeline.render.preview import posed_vertices  # noqa: PLC0415
    from pipeline.render.shading import Material  # noqa: PLC0415
    from pipeline.stages import load_animation  # noqa: PLC0415

    anim = load_animation(workdir)
    verts = posed_vertices(anim)                                           # (T, V, 3)
    pick = np.linspace(0, verts.shape[0] - 1, frames).round().astype(int)
    verts = verts[pick].clone()
    centre = (verts.amax(1) + verts.amin(1)) / 2                            # (frames, 3)
    verts[..., [0, 2]] -= centre[:, None, [0, 2]]
    az = torch.arange(views, dtype=torch.float64) * (360.0 / views)
    cams = orbit_cameras(verts, az, torch.full_like(az, elevation), fill=0.9)
    faces = torch.from_numpy(anim.rig.mesh.faces)
    with torch.no_grad():
        img = render_frames(verts, faces, cams, size, supersample=2,
                            material=Material.from_mesh(anim.rig.mesh))
    return (img.permute(0, 1, 3, 4, 2).clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()


@dataclass
class ModelScorer:
    """T2VA / MVFC with models loaded once for all cases; None where a model is not configured."""

    xclip: EncoderBundle | None = None
    clip: EncoderBundle | None = None
    notes: list[str] = field(default_factory=list)

    @classmethod
    def create(cls, xclip_dir: Path | None, clip_dir: Path | None) -> "ModelScorer":
        from pipeline import metrics  # noqa: PLC0415

        scorer = cls()
        for attr, given, env, loader in (("xclip", xclip_dir, metrics.XCLIP_ENV, metrics.load_xclip),
                                         ("clip", clip_dir, metrics.CLIP_ENV, metrics.load_clip)):
            if given is None and not os.environ.get(env):
                scorer.notes.append(f"{attr.upper()} not configured ({env} unset): its metric is blank")
                continue
            setattr(scorer, attr, loader(given))  # a wrong path is an error, not a silent skip
        return scorer

    def score(self, workdir: Path, prompt: str) -> dict[str, float]:
        from pipeline import metrics  # noqa: PLC0415
        from pipeline.io.video import read_mp4  # noqa: PLC0415

        out = {}
        if self.xclip is not None:
            out["t2va"] = metrics.text_video_alignment(prompt, read_mp4(workdir / "preview.mp4"),
                                                       self.xclip)
        if self.clip is not None:
            out["mvfc"] = metrics.multiview_consistency(render_views(workdir), self.clip)
        return out


def evaluate(cases: list[Case], out_dir: Path, base: AnimateOptions, variants: list[str],
             scorer: ModelScorer, echo=click.echo) -> list[CaseResult]:
    """Run every case × variant; a failing case is recorded with its error and skipped."""
    results = []
    for case in cases:
        for variant in variants:
            workdir = out_dir / "jobs" / case.name / variant
            options = base.with_updates(**VARIANTS[variant])
            res = CaseResult(case, variant, workdir)
            t0 = time.perf_counter()
            try:
                res.report = run_case(case, workdir, options)
                res.metrics = {**case_physics_metrics(workdir), **scorer.score(workdir, case.prompt)}
            except InputError as exc:
                res.error = f"{exc.code}: {exc.message}"
            except Exception as exc:  # noqa: BLE001 (one broken case must not stop the evaluation)
                res.error = f"{type(exc).__name__}: {exc}"
                (workdir / "error.txt").parent.mkdir(parents=True, exist_ok=True)
                (workdir / "error.txt").write_text(traceback.format_exc())
            res.seconds = time.perf_counter() - t0
            echo(f"{case.name:<14} {variant:<15} {res.seconds:6.1f} s  "
                 f"{res.error or res.report.get('morphology', '') + ' / ' + str(res.report.get('action', ''))}")
            results.append(res)
    return results


# ----------------------------------------------------------------------------- tables


def _fmt(x) -> str:
    if isinstance(x, (float, np.floating)):
        return "—" if math.isnan(x) else f"{x:.4g}"
    return str(x)


def _mean(values) -> float:
    v = np.asarray([x for x in values if isinstance(x, (int, float)) and not math.isnan(x)], float)
    return float(v.mean()) if len(v) else math.nan


def _md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def markdown_report(results: list[CaseResult], notes: list[str]) -> str:
    keys = [k for k, _ in METRIC_COLUMNS]
    titles = [t for _, t in METRIC_COLUMNS]
    full = [r for r in results if r.variant == "full"]
    parts = ["# Evaluation", ""]
    parts += [f"- {n}" for n in notes] + ([""] if notes else [])
    parts += ["## Every case (full method)", "",
              _md_table(["case", "prompt", "morphology", "action", *titles, "s"],
                        [[r.case.name, r.case.prompt, r.report.get("morphology", "—"),
                          r.error or r.report.get("action", "—"),
                          *[r.metrics.get(k, math.nan) for k in keys], r.seconds] for r in full]), ""]
    groups: dict[str, list[CaseResult]] = {}
    for r in full:
        if not r.error:
            groups.setdefault(r.report.get("morphology", "?"), []).append(r)
    parts += ["## Means per morphology (as classified; full method)", "",
              _md_table(["morphology", "cases", *titles],
                        [[m, len(rs), *[_mean(r.metrics.get(k, math.nan) for r in rs) for k in keys]]
                         for m, rs in sorted(groups.items())]), ""]
    by_variant: dict[str, list[CaseResult]] = {}
    for r in results:
        by_variant.setdefault(r.variant, []).append(r)
    if len(by_variant) > 1:
        ok_cases = {r.case.name for r in results if not r.error}
        for r in results:  # the ablation compares the same cases: drop any that failed anywhere
            if r.error:
                ok_cases.discard(r.case.name)
        rows = []
        for v in VARIANTS:
            rs = [r for r in by_variant.get(v, []) if r.case.name in ok_cases]
            if v in by_variant:
                rows.append([VARIANT_TITLES[v], len(rs),
                             *[_mean(r.metrics.get(k, math.nan) for r in rs) for k in keys]])
        parts += ["## Ablation (means over the same cases)", "",
                  _md_table(["method", "cases", *titles], rows), ""]
    failed = [r for r in results if r.error]
    if failed:
        parts += ["## Failures", ""] + [f"- {r.case.name} / {r.variant}: {r.error}" for r in failed]
    return "\n".join(parts) + "\n"


def write_outputs(results: list[CaseResult], out_dir: Path, notes: list[str]) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out_dir / "metrics.csv", out_dir / "metrics.md"
    rows = [r.row() for r in results]
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        if rows:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    md_path.write_text(markdown_report(results, notes), encoding="utf-8")
    return csv_path, md_path


# ----------------------------------------------------------------------------- command


@click.command("eval")
@click.argument("inputs_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--prompts", "prompts_file", required=True,
              type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="TSV with columns drawing (input file stem) and prompt")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path))
@click.option("--variant", "variants", multiple=True, type=click.Choice(list(VARIANTS)),
              help="variants to run (default: all four, for the ablation table)")
@click.option("--only", multiple=True, help="only these inputs (file stems); repeatable")
@click.option("--limit", type=int, help="only the first N cases")
@click.option("--frames", type=int)
@click.option("--iterations", type=int)
@click.option("--seed", type=int)
@click.option("--options", "options_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="JSON file with AnimateOptions fields for every case")
@click.option("--xclip-dir", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="local X-CLIP model for T2VA (default $S2M_XCLIP_MODEL_DIR)")
@click.option("--clip-dir", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="local CLIP model for MVFC (default $S2M_CLIP_MODEL_DIR)")
def command(inputs_dir: Path, prompts_file: Path, out_dir: Path, variants: tuple[str, ...],
            only: tuple[str, ...], limit: int | None, frames: int | None, iterations: int | None,
            seed: int | None, options_file: Path | None, xclip_dir: Path | None,
            clip_dir: Path | None) -> None:
    """Run INPUTS_DIR × prompts through the pipeline (and its ablations); tabulate every metric."""
    try:
        base = build_options(options_file, frames=frames, iterations=iterations, seed=seed)
        cases = read_cases(inputs_dir, prompts_file, only)[:limit]
        scorer = ModelScorer.create(xclip_dir, clip_dir)
    except InputError as exc:
        click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    if not cases:
        click.echo("no cases to run", err=True)
        sys.exit(2)
    chosen = list(variants) or list(VARIANTS)
    click.echo(f"{len(cases)} cases × {len(chosen)} variants")
    results = evaluate(cases, out_dir, base, chosen, scorer)
    csv_path, md_path = write_outputs(results, out_dir, scorer.notes)
    click.echo(f"  {csv_path}\n  {md_path}")
    if any(r.error for r in results):
        sys.exit(1)
