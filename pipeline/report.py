"""The job report: report.json (numbers) and report.html (the same, for a person to look at)."""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.clips import clip_file, clip_options, job_clips
from pipeline.config import AnimateOptions
from pipeline.types import Animation


def _stage_seconds(workdir: Path) -> dict[str, float]:
    out = {}
    for stage in ("init", "optimize", "secondary", "render"):
        m = workdir / ".stages" / f"{stage}.json"
        if m.exists():
            out[stage] = float(json.loads(m.read_text())["seconds"])
    return out


def _loss_plot(workdir: Path, history: dict[str, list[float]]) -> str | None:
    """Save loss_curves.png (log-scale curves of every loss term); returns its name."""
    curves = {k: v for k, v in history.items() if v and np.any(np.asarray(v) > 0)}
    if not curves:
        return None
    from pipeline.io.plot import log_curves_png  # noqa: PLC0415

    log_curves_png(curves, workdir / "loss_curves.png")
    return "loss_curves.png"


@dataclass
class Measurements:
    """The report's costly part, which needs only the animations (the render stage measures it
    while the preview is drawn): per clip its physics metrics and its segments with theirs,
    and the loss plot's file name (None without curves)."""

    metrics: list[dict]
    segments: list[list[dict]]
    loss_plot: str | None


def measure(workdir: Path, anims: Animation | list[Animation]) -> Measurements:
    """Physics metrics of every clip and its segments, and loss_curves.png."""
    from pipeline.metrics import physics_metrics  # noqa: PLC0415
    from pipeline.motion import MotionInit  # noqa: PLC0415

    workdir = Path(workdir)
    anims = [anims] if isinstance(anims, Animation) else list(anims)
    metrics, segments = [], []
    for index, anim in enumerate(anims):
        init = MotionInit.load(workdir / clip_file("init.npz", index))
        metrics.append(physics_metrics(anim.rig, anim.motion, anim.fps, contacts=init.contacts,
                                       cyclic=init.cyclic, secondary=anim.secondary))
        segments.append(segment_metrics(anim, init, metrics[-1]))
    opt = json.loads((workdir / "optimize.json").read_text())
    return Measurements(metrics, segments, _loss_plot(workdir, opt.get("history", {})))


def build_report(workdir: Path, job: dict, options: AnimateOptions, anims: Animation | list[Animation],
                 export, render_seconds: float | None = None, measured: Measurements | None = None) -> dict:
    """Everything a client or a person wants to know about a finished job.

    The top-level fields describe the first clip (what a one-clip job always reported);
    ``clips`` has one entry per clip, in job order. ``measured``: `measure`'s result, when it
    was taken already.
    """
    workdir = Path(workdir)
    anims = [anims] if isinstance(anims, Animation) else list(anims)
    measured = measured or measure(workdir, anims)
    init_info = json.loads((workdir / "init.json").read_text())
    from pipeline.render.preview import Timeline  # noqa: PLC0415

    clips = [clip_report(workdir, job, options, i, anim, export, measured) for i, anim in enumerate(anims)]
    timeline = Timeline.of(anims)
    ends = timeline.starts[1:] + [len(timeline.frames)]
    for clip, start, end in zip(clips, timeline.starts, ends):
        clip["preview"] = {"start_frame": start, "end_frame": end - 1, "fps": timeline.fps}
    first, anim = clips[0], anims[0]
    timings = _stage_seconds(workdir)
    if render_seconds is not None:
        timings["render"] = render_seconds
    plot = measured.loss_plot
    return {
        "prompt": job["prompt"],
        "motion": job.get("motion"),
        "input_kind": job["kind"],
        "morphology": init_info["morphology"],
        "morphology_confidence": init_info["morphology_confidence"],
        "action": init_info["action"],
        "confidence": init_info["confidence"],
        "action_detail": {k: init_info.get(k) for k in ("speed", "intensity", "direction", "evidence",
                                                        "cyclic")},
        "notes": init_info.get("notes", []),
        "interpretation": interpretation(init_info),
        "segments": first["segments"],
        "frames": anim.num_frames,
        "fps": anim.fps,
        "duration_s": anim.duration,
        "joints": anim.rig.skeleton.num_joints,
        "vertices": int(len(anim.rig.mesh.vertices)),
        "faces": int(len(anim.rig.mesh.faces)),
        "guidance": options.guidance.backend,
        "ablation": {"no_motion_init": options.no_motion_init, "no_physics": options.no_physics,
                     "no_secondary": options.no_secondary},
        "seed": options.seed,
        "timings": timings,
        "optimize": first["optimize"],
        "metrics": first["metrics"],
        "root_motion": first["root_motion"],
        "velocity_m_s": first["velocity_m_s"],
        "export": {"bytes": export.bytes, "morph_targets": export.morph_targets,
                   "morph_max_error_m": export.morph_max_error,
                   "morph_rms_error_m": export.morph_rms_error,
                   "dynamic_vertices": int(len(anim.secondary.vertex_ids)) if anim.secondary else 0},
        "clips": clips,
        "files": {"glb": "animation.glb", "bvh": "animation.bvh", "video": "preview.mp4",
                  "thumbnail": "thumbnail.png",
                  "contact_sheet": "contact_sheet.png", "overlay": "overlay.png",
                  "loss_curves": plot, **_format_files(workdir)},
    }


def _format_files(workdir: Path) -> dict:
    """The other renders of the preview, None where one was not written."""
    names = {"gif": "preview.gif", "sprites": "sprites.png", "sprites_json": "sprites.json",
             "webm": "preview.webm"}
    return {k: (n if (workdir / n).exists() else None) for k, n in names.items()}


def clip_report(workdir: Path, job: dict, options: AnimateOptions, index: int, anim: Animation,
                export, measured: Measurements) -> dict:
    """One clip's entry: what it was asked and understood, its physics, root motion and morph
    targets, and where it sits in the preview."""
    clip = job_clips(job)[index]
    own = clip_options(options, clip)
    opt = json.loads((workdir / clip_file("optimize.json", index)).read_text())
    info = json.loads((workdir / "init.json").read_text())
    clip_info = (info.get("clips") or [info])[index]
    metrics = measured.metrics[index]
    history = opt.get("history", {})
    root = opt.get("root_motion") or {"mode": "travel", "velocity_m_s": [0.0, 0.0, 0.0]}
    morph = export.clips[index] if getattr(export, "clips", None) else None
    return {
        "name": clip.name, "index": index, "source": clip.source, "prompt": clip.prompt,
        "bvh": clip_file("animation.bvh", index),
        "action": clip_info.get("action"), "notes": clip_info.get("notes", []),
        "interpretation": interpretation(clip_info),
        "segments": measured.segments[index],
        "metrics": metrics,
        "frames": anim.num_frames, "fps": anim.fps, "duration_s": anim.duration,
        "root_motion": root["mode"], "velocity_m_s": [float(v) for v in root["velocity_m_s"]],
        "optimize": {"iterations": opt.get("iterations"),
                     "final_losses": {k: v[-1] for k, v in history.items() if v}},
        "export": None if morph is None else {
            "first_target": morph.first_target, "morph_targets": morph.morph_targets,
            "morph_max_error_m": morph.morph_max_error, "morph_rms_error_m": morph.morph_rms_error},
        "seconds": {"optimize": opt.get("seconds")},
        "requested": {"frames": own.frames, "fps": own.fps},
    }


def interpretation(init_info: dict) -> dict:
    """What was understood and performed: readable text, the program's main verb (which the
    single-action class can differ from: "sits down slowly" is class idle, verb sit), the words
    no rule read, the verbs the prompt ruled out."""
    program = init_info.get("program") or {}
    return {"text": init_info.get("interpretation", ""), "main_verb": program.get("main_verb", ""),
            "unused_words": program.get("unused", []), "negated": program.get("negated", [])}


def segment_metrics(anim: Animation, init, clip_metrics: dict) -> list[dict]:
    """Per segment of the program: its frames, verb, layers and the physics metrics over its
    frames (the clip's own numbers when there is one segment)."""
    from pipeline.metrics import physics_metrics  # noqa: PLC0415
    from pipeline.motion.types import ContactSchedule  # noqa: PLC0415
    from pipeline.types import MotionParams, SecondaryMotion  # noqa: PLC0415

    spans = init.spans or [{"start": 0, "end": anim.num_frames - 1, "verb": init.action.action, "layers": []}]
    if len(spans) == 1:
        return [{**spans[0], "metrics": clip_metrics}]
    out = []
    m, sec = anim.motion, anim.secondary
    for sp in spans:
        a, b = int(sp["start"]), int(sp["end"]) + 1
        part = MotionParams(m.rot[a:b], m.root[a:b], m.offsets[a:b])
        part_sec = SecondaryMotion(sec.vertex_ids, sec.residuals[a:b]) if sec is not None else None
        contacts = ContactSchedule(init.contacts.foot_joints, init.contacts.planted[a:b])
        out.append({**sp, "metrics": physics_metrics(anim.rig, part, anim.fps, contacts=contacts,
                                                     cyclic=False, secondary=part_sec)})
    return out


def _format_links(files: dict) -> str:
    links = [(files.get(k), label) for k, label in (("gif", "GIF"), ("sprites", "sprite sheet"),
                                                    ("sprites_json", "sprite atlas"), ("webm", "WebM"))]
    return "".join(f' · <a href="{html.escape(src)}" download>{label}</a>' for src, label in links if src)


def _clips_table(report: dict) -> str:
    """One row per clip (a job of several clips only)."""
    clips = report.get("clips") or []
    if len(clips) < 2:
        return ""
    rows = {f"{c['name']} (“{c['prompt']}”)": {
        "action": c["action"], "frames": c["frames"], "fps": c["fps"], "root motion": c["root_motion"],
        "velocity m/s": ", ".join(f"{v:.2f}" for v in c["velocity_m_s"]),
        "foot skating": c["metrics"].get("foot_skating")} for c in clips}
    return f"<h2>Clips</h2>{_table(rows)}"


def _table(rows: dict) -> str:
    cells = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_fmt(v))}</td></tr>"
                    for k, v in rows.items())
    return f"<table>{cells}</table>"


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return "; ".join(_fmt(x) for x in v) or "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


def _title(report: dict) -> str:
    if report.get("prompt"):
        return f"“{report['prompt']}”"
    return f"motion capture {report.get('motion') or ''}".strip()


def write_report_html(workdir: Path, report: dict) -> Path:
    """report.html beside the artifacts; every picture and the video are relative links, so the
    folder can be moved or served as it is."""
    from pipeline.io.files import write_atomic  # noqa: PLC0415

    workdir = Path(workdir)
    files = report["files"]
    drawing = next(iter(sorted((workdir / "input").glob("upload.img"))), None)
    pics = []
    if drawing is not None and report["input_kind"] == "sketch":
        pics.append(("drawing", "input/upload.img"))
    pics.append(("mask and skeleton", files["overlay"]))
    if files.get("loss_curves"):
        pics.append(("loss curves", files["loss_curves"]))
    figures = "".join(f'<figure><img src="{html.escape(src)}" alt="{html.escape(cap)}">'
                      f"<figcaption>{html.escape(cap)}</figcaption></figure>" for cap, src in pics)
    classification = {"morphology": f"{report['morphology']} ({report['morphology_confidence']:.2f})",
                      "action": f"{report['action']} ({report['confidence']:.2f})",
                      "understood": report["interpretation"]["text"] or "—",
                      "unused words": ", ".join(report["interpretation"]["unused_words"]) or "—",
                      **report["action_detail"], "notes": "; ".join(report["notes"]) or "—"}
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Sketch2Motion report</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
body{{font:15px/1.45 system-ui,sans-serif;margin:0 auto;max-width:1100px;padding:1rem;color:#222}}
h1{{font-size:1.4rem}} h2{{font-size:1.1rem;margin-top:1.6rem}}
.row{{display:flex;flex-wrap:wrap;gap:1rem;align-items:flex-start}}
figure{{margin:0}} img,video{{max-width:100%;border:1px solid #ddd;border-radius:6px}}
figure img{{max-height:320px}} figcaption{{font-size:.85rem;color:#666}}
table{{border-collapse:collapse;font-size:.9rem}}
th,td{{border-bottom:1px solid #eee;padding:.2rem .6rem;text-align:left}}
th{{font-weight:600;color:#444}}
</style></head><body>
<h1>{html.escape(_title(report))}</h1>
<div class="row">
<video src="{files['video']}" controls autoplay loop muted playsinline width="512"></video>
<div>{_table(classification)}<p><a href="{files['glb']}" download>animation.glb</a> ·
<a href="report.json">report.json</a>{_format_links(files)}</p></div></div>
{_clips_table(report)}
<h2>Input and rig</h2><div class="row">{figures}</div>
<h2>Frames</h2><img src="{files['contact_sheet']}" alt="contact sheet">
<h2>Metrics</h2>{_table(report['metrics'])}
<h2>Segments</h2>{_table({f"{sg['verb']} (frames {sg['start']}–{sg['end']})":
                          {k: sg['metrics'].get(k) for k in ('foot_skating', 'penetration_max', 'floating',
                                                             'rom_violation_max', 'jitter')}
                          for sg in report['segments']})}
<h2>Timings (seconds)</h2>{_table(report['timings'])}
<h2>Run</h2>{_table({'frames': report['frames'], 'fps': report['fps'], 'joints': report['joints'],
                     'vertices': report['vertices'], 'faces': report['faces'],
                     'guidance': report['guidance'], 'seed': report['seed'],
                     'iterations': report['optimize']['iterations'], **report['ablation'],
                     **{f'export {k}': v for k, v in report['export'].items()}})}
</body></html>
"""
    out = workdir / "report.html"
    write_atomic(out, page.encode())
    return out
