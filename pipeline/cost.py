"""How much worker time a job's options ask for, estimated before anything runs.

The two terms that grow with the options dominate a job (BENCHMARKS.md, end to end, 48 frames
and default options on a 2-core x86-64: init 1.4 s, optimize 2.0 s, secondary 0.1 s, render
3.5 s):

* optimize: ``frames × iterations`` pose evaluations, about 0.42 ms each (2.0 s for 48 × 100);
* render: ``frames × (size × supersample)²`` shaded pixels, about 70 ns each (3.5 s for
  48 × 1024²).

Init and secondary are nearly constant (``BASE_SECONDS``). The estimate is meant for refusing
requests that would occupy a worker for many minutes, not for scheduling: it is within a factor
of about two of measured times.
"""

from __future__ import annotations

from pipeline.config import AnimateOptions

BASE_SECONDS = 2.0                # init + secondary at default options
SECONDS_PER_POSE_STEP = 4.2e-4    # one frame of one optimisation iteration
SECONDS_PER_PIXEL_FRAME = 7.0e-8  # one supersampled pixel of one rendered frame


def estimate_seconds(options: AnimateOptions) -> float:
    """Estimated CPU-worker seconds of a whole job with these options."""
    # Every clip is optimised and rendered (the rig is made once).
    frames = sum(clip.frames or options.frames for clip in options.clips) if options.clips else options.frames
    pose_steps = frames * options.optimize.iterations
    pixel_frames = frames * (options.render.size * options.render.supersample) ** 2
    return BASE_SECONDS + SECONDS_PER_POSE_STEP * pose_steps + SECONDS_PER_PIXEL_FRAME * pixel_frames
