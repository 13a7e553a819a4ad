"""`sketch2motion animate INPUT --prompt TEXT --out DIR`: the whole pipeline in-process.

`sketch2motion animate --rig DIR/rig.glb --prompt TEXT --out NEW`: a remix, the motion stages
only, on a rig made before (no rigging again); when the GLB lies in a job folder (an earlier
``--out``), its drawing's overlay, mask and joints are carried over."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click
from tqdm import tqdm

from pipeline.clips import parse_clips
from pipeline.io.files import write_atomic
from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io.inputs import check_prompt, load_motion, motion_frames, upload_kind
from pipeline.stages import STAGES, prepare_job_dir, prepare_remix_dir, run_stage


def build_options(options_file: Path | None, **overrides) -> AnimateOptions:
    """Options from a JSON file, then the command-line flags that were given."""
    data = json.loads(options_file.read_text()) if options_file else {}
    guidance = overrides.pop("guidance", None)
    iterations = overrides.pop("iterations", None)
    for key, value in overrides.items():
        if value is not None and value is not False:
            data[key] = value
    if guidance is not None:
        data.setdefault("guidance", {})["backend"] = guidance
    if iterations is not None:
        data.setdefault("optimize", {})["iterations"] = iterations
    return AnimateOptions.parse(data)


def clips_from_args(prompt: str | None, clip_args: tuple[str, ...], in_options: bool = False,
                    fps: int = 24):
    """``--clip NAME=PROMPT`` flags → validated clips (None: a one-clip job of ``--prompt``, or
    the clips of the ``--options`` file when ``in_options``). ``NAME=@FILE.bvh`` makes a motion
    capture clip of that file (read here, so a bad file fails before anything runs), as long as
    the clip at ``fps``; `stage_clip_motions` copies its file into the job."""
    given = sum((prompt is not None, bool(clip_args), in_options))
    if given == 0:
        raise click.UsageError("give --prompt TEXT or at least one --clip NAME=PROMPT")
    if given > 1:
        raise click.UsageError("give one of --prompt, --clip or clips in --options, not both")
    if not clip_args:
        return None
    raw = []
    for arg in clip_args:
        name, eq, text = arg.partition("=")
        if not eq:
            raise click.UsageError(f"--clip takes NAME=PROMPT, got {arg!r}")
        if text.startswith("@"):
            bvh = load_motion(Path(text[1:]))
            raw.append({"name": name, "source": "bvh", "motion": text[1:],
                        "frames": motion_frames(bvh.duration, fps)})
        else:
            raw.append({"name": name, "prompt": text})
    return parse_clips(raw)


def stage_clip_motions(clips, out_dir: Path):
    """Copy each motion capture clip's file into ``out_dir/input`` (``motion_<i>.bvh``, i the
    clip's index) and point the clip at it, relative to the job folder."""
    staged = []
    for i, clip in enumerate(clips):
        if clip.source == "bvh" and clip.motion:
            name = f"input/motion_{i}.bvh"
            (out_dir / "input").mkdir(parents=True, exist_ok=True)
            if Path(clip.motion).resolve() != (out_dir / name).resolve():
                write_atomic(out_dir / name, Path(clip.motion).read_bytes())
            clip = clip.model_copy(update={"motion": name})
        staged.append(clip)
    return staged


class _Bar:
    """A tqdm bar driven by a stage's progress(fraction, message) callback."""

    def __init__(self, stage: str, index: int):
        self.bar = tqdm(total=1000, desc=f"[{index}/{len(STAGES)}] {stage:<9}", unit="‰",
                        bar_format="{desc} {bar} {percentage:3.0f}% {elapsed} {postfix}",
                        file=sys.stderr, dynamic_ncols=True)

    def __call__(self, fraction: float, message: str = "") -> None:
        target = int(1000 * min(max(fraction, 0.0), 1.0))
        if target > self.bar.n:
            self.bar.update(target - self.bar.n)
        if message:
            self.bar.set_postfix_str(message[:40], refresh=False)

    def close(self) -> None:
        self.bar.close()


def _sets_frames(options_file: Path | None) -> bool:
    return options_file is not None and "frames" in json.loads(options_file.read_text())


@click.command("animate")
@click.argument("input_path", metavar="[INPUT]", required=False,
                type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--prompt", help='what the character does, e.g. "a dog running happily" '
              "(one clip; optional with --motion)")
@click.option("--clip", "clip_args", multiple=True, metavar="NAME=PROMPT",
              help='a named clip, repeatable (up to 10): --clip idle="stands still" --clip walk="walks"; '
                   "NAME=@FILE.bvh for a motion capture clip")
@click.option("--root-motion", type=click.Choice(["travel", "in_place"]),
              help="travel (default) or in_place: the root stays over the origin")
@click.option("--rig", "rig_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="animate this rigged GLB (an earlier job's rig.glb) without rigging again")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="folder for the results")
@click.option("--mask", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="silhouette image overriding the automatic one (white inside)")
@click.option("--motion", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="a BVH motion capture clip to retarget instead of generating motion from text "
                   "(frames default to the clip's length)")
@click.option("--frames", type=int, help="number of frames (8–240, default 48)")
@click.option("--fps", type=int, help="frames per second (8–60, default 24)")
@click.option("--seed", type=int, help="random seed (same inputs + seed → same GLB)")
@click.option("--iterations", type=int, help="optimisation iterations")
@click.option("--guidance", type=click.Choice(["none", "mosds"]), help="diffusion guidance backend")
@click.option("--morphology", type=click.Choice(["biped", "quadruped", "flying", "aquatic", "non-living"]),
              help="override the body classification")
@click.option("--options", "options_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="JSON file with any AnimateOptions fields")
@click.option("--no-motion-init", is_flag=True, help="ablation: start from the rest pose")
@click.option("--no-physics", is_flag=True, help="ablation: no physics regularisation")
@click.option("--no-secondary", is_flag=True, help="ablation: no secondary motion")
@click.option("--quiet", is_flag=True, help="no progress bars")
def command(input_path: Path | None, prompt: str | None, clip_args: tuple[str, ...], out_dir: Path,
            mask: Path | None, motion: Path | None, options_file: Path | None, rig_path: Path | None,
            quiet: bool, **flags) -> None:
    """Turn a drawing or a mesh (INPUT) and a prompt (or named clips, or a BVH clip) into
    animation.glb, preview.mp4 and a report; with --rig instead of INPUT, animate an earlier rig
    again."""
    if (input_path is None) == (rig_path is None):
        raise click.UsageError("give a drawing or mesh (INPUT) or --rig RIG.glb, not both")
    if rig_path is not None and mask is not None:
        raise click.UsageError("--mask changes the rig; it cannot go with --rig")
    try:
        options = build_options(options_file, **flags)
        if motion is not None:
            if clip_args or options.clips is not None:
                raise click.UsageError("--motion makes a one-clip job: give it without --clip")
            bvh = load_motion(motion)
            if flags.get("frames") is None and not _sets_frames(options_file):
                options = AnimateOptions.parse({**options.model_dump(mode="json"),
                                                "frames": motion_frames(bvh.duration, options.fps)})
            prompt = check_prompt(prompt) if prompt and prompt.strip() else ""
            clips = None
        else:
            clips = clips_from_args(prompt, clip_args, in_options=options.clips is not None,
                                    fps=options.fps)
            if clips is not None:   # the job's clips travel in its options
                clips = stage_clip_motions(clips, out_dir)
                options = options.with_updates(clips=[c.model_dump() for c in clips])
            prompt = "" if prompt is None else check_prompt(prompt)
        if rig_path is not None:
            source = rig_path.parent if (rig_path.parent / "job.json").exists() else None
            if source is not None and source.resolve() == out_dir.resolve():
                raise click.UsageError("--out must be a new folder, not the rig's own")
            prepare_remix_dir(out_dir, rig_path, prompt, options, source_dir=source, motion=motion)
        else:
            assert input_path is not None
            prepare_job_dir(out_dir, input_path, upload_kind(input_path), prompt, options, mask=mask,
                            motion=motion)
        t0 = time.perf_counter()
        for i, stage in enumerate(STAGES, start=1):
            bar = None if quiet else _Bar(stage, i)
            try:
                run_stage(stage, out_dir, bar or (lambda f, m="": None))
            finally:
                if bar:
                    bar.close()
    except InputError as exc:
        click.echo(f"error [{exc.code}]: {exc.message}", err=True)
        sys.exit(2)
    report = json.loads((out_dir / "report.json").read_text())
    click.echo(f"{summary_line(report)} · {time.perf_counter() - t0:.1f} s")
    if len(report["clips"]) > 1:
        for clip in report["clips"]:
            click.echo(f"  clip {clip['name']}: {clip['action']} · {clip['frames']} frames · "
                       f"{clip['root_motion']}")
    for name in ("animation.glb", "preview.mp4", "report.html"):
        click.echo(f"  {out_dir / name}")


def summary_line(report: dict) -> str:
    """The job in one line: body, what plays (the interpretation, e.g. "kick (right leg) (0.7 s),
    then hop (left leg) (1.3 s)"; the prompt's single-action class when there is none: that class
    can name another verb than the one performed), confidence, frames."""
    plays = (report.get("interpretation") or {}).get("text") or report["action"]
    return (f"{report['morphology']} ({report['morphology_confidence']:.2f}) · {plays} "
            f"({report['confidence']:.2f}) · {report['frames']} frames at {report['fps']} fps")
