"""Job rows → response bodies (the only place that knows both shapes)."""

from __future__ import annotations

import math
from functools import lru_cache

from sqlalchemy.orm import Session

from api.schemas import (ArtifactOut, ClipOut, Interpretation, JobError, JobLinks, JobOut, StageProgress,
                         StageTiming)
from pipeline.clips import clip_from_prompt, clip_options
from pipeline.config import AnimateOptions
from pipeline.errors import ErrorCode
from pipeline.stages import STAGE_INFO, STAGES, job_fraction, stage_fraction
from store import repository
from store.models import Job, utcnow
from store.repository import JobRecord

API_PREFIX = "/v1"


def job_url(job_id) -> str:
    return f"{API_PREFIX}/jobs/{job_id}"


def artifact_url(job_id, name: str) -> str:
    return f"{job_url(job_id)}/artifacts/{name}"


def stage_progress(status: str, stage: str | None, progress: float,
                   outcomes: dict[str, str] | None = None) -> list[StageProgress]:
    """Each stage's state and fraction: stages before the current one are done (unless their last
    attempt failed), the current one runs (its share of ``progress``) or shows where the job
    stopped, later ones are pending; a job waiting between stages (shown ``queued``) has its
    last stage done once its progress reached that stage's end. ``outcomes``: each stage's last
    attempt outcome, if known."""
    outcomes = outcomes or {}
    current = STAGES.index(stage) if stage in STAGES else -1
    finished_current = status == "queued" and current >= 0 and \
        progress >= job_fraction(STAGES[current], 1.0) - 1e-6
    out = []
    for index, info in enumerate(STAGE_INFO):
        outcome = outcomes.get(info.name)
        state, fraction = "pending", 0.0
        if status == "succeeded" or outcome in ("succeeded", "skipped") or \
                (index < current and outcome != "failed") or (index == current and finished_current):
            state, fraction = "done", 1.0
        elif index == current and status == "running":
            state, fraction = "running", stage_fraction(info.name, progress)
        elif index == current and status in ("failed", "canceled"):
            state, fraction = status, 1.0  # a full bar marks where the job stopped
        out.append(StageProgress(stage=info.name, label=info.label, state=state, fraction=fraction))
    return out


def job_out(job: JobRecord) -> JobOut:
    """The response body of a job."""
    artifacts = [ArtifactOut(name=a.name, size=a.size, media_type=a.media_type,
                             checksum=a.checksum, url=artifact_url(job.id, a.name))
                 for a in job.artifacts]
    timings = {run.stage: round(run.seconds, 3) for run in job.stage_runs
               if run.outcome in ("succeeded", "skipped") and run.seconds is not None}
    error = (JobError(code=_listed(job.error_code), message=job.error_message or job.error_code)
             if job.error_code else None)
    status = job.shown_status
    options = AnimateOptions.model_validate(job.options or {})
    return JobOut(
        id=job.id, status=status, stage=job.stage, progress=_fraction(job.progress),
        message=_message(job.status, status, job.message), queue_position=job.queue_position,
        prompt=job.prompt, input_kind=job.input_kind, mode=job.mode, from_job=job.source_job_id,
        options=options, clips=job_clips_out(job.prompt, options),
        attempts=job.attempts, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at, timings=timings,
        stages=[StageTiming(stage=r.stage, attempt=r.attempt, outcome=r.outcome,
                            seconds=None if r.seconds is None else round(r.seconds, 3))
                for r in job.stage_runs],
        stage_progress=stage_progress(status, job.stage, job.progress,
                                      {r.stage: r.outcome for r in job.stage_runs}),
        error=error, artifacts=artifacts,
        links=JobLinks(self=job_url(job.id), events=f"{job_url(job.id)}/events",
                       artifacts={a.name: a.url for a in artifacts}),
        interpretation=prompt_interpretation(job.prompt))


def job_clips_out(prompt: str, options: AnimateOptions) -> list[ClipOut]:
    """The clips of a job, each with its effective frames, fps and root motion."""
    out = []
    for clip in options.clips or [clip_from_prompt(prompt)]:
        own = clip_options(options, clip)
        out.append(ClipOut(name=clip.name, prompt=clip.prompt, frames=own.frames, fps=own.fps,
                           root_motion=own.root_motion))
    return out


@lru_cache(maxsize=1024)
def prompt_interpretation(prompt: str | None) -> Interpretation | None:
    """The prompt's motion program by the word rules (cheap, no model); None for no prompt."""
    from pipeline.errors import InputError  # noqa: PLC0415
    from pipeline.motion.program import parse_program  # noqa: PLC0415

    if not prompt or not prompt.strip():
        return None
    try:
        program = parse_program(prompt, use_model=False)
    except InputError:
        return None
    understood = program.main.confidence >= 0.35
    return Interpretation(text=program.describe() if understood else "", main_action=program.main.action,
                          main_verb=program.main_verb, unused_words=program.unused, understood=understood)


def _listed(code: str) -> ErrorCode:
    """A stored job error code as an `ErrorCode`; a row written by an older release with a code
    since retired reads as internal_error (its message still says what happened)."""
    return ErrorCode(code) if code in ErrorCode.__members__ else ErrorCode.internal_error


def _fraction(value: float) -> float:
    """A stored progress as a number in [0, 1] (never NaN: responses are strict JSON)."""
    return min(max(value, 0.0), 1.0) if math.isfinite(value) else 0.0


def _message(row_status: str, shown_status: str, message: str) -> str:
    """A job shown as queued although its row runs (between stages) says so."""
    if row_status == "running" and shown_status == "queued":
        return f"waiting for a worker ({message})" if message else "waiting for a worker"
    return message


def job_snapshot(session: Session, job: Job) -> dict:
    """The small JSON body of a server-sent event."""
    waiting = repository.is_waiting(job.status, job.lease_token, job.lease_expires_at, utcnow())
    status = "queued" if waiting else job.status
    return {"id": str(job.id), "status": status, "stage": job.stage,
            "progress": round(_fraction(job.progress), 4),
            "message": _message(job.status, status, job.message),
            "queue_position": repository.queue_position(session, job=job),
            "stage_progress": [s.model_dump() for s in stage_progress(status, job.stage, job.progress)],
            "error": ({"code": _listed(job.error_code).value, "message": job.error_message}
                      if job.error_code else None)}
