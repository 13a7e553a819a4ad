"""Job rows → response bodies (the only place that knows both shapes)."""

from __future__ import annotations

from functools import lru_cache

from sqlalchemy.orm import Session

from api.schemas import ArtifactOut, Interpretation, JobError, JobLinks, JobOut, StageTiming
from store import repository
from store.models import Job
from store.repository import JobRecord

API_PREFIX = "/v1"


def job_url(job_id) -> str:
    return f"{API_PREFIX}/jobs/{job_id}"


def artifact_url(job_id, name: str) -> str:
    return f"{job_url(job_id)}/artifacts/{name}"


def job_out(job: JobRecord) -> JobOut:
    """The response body of a job."""
    artifacts = [ArtifactOut(name=a.name, size=a.size, media_type=a.media_type,
                             checksum=a.checksum, url=artifact_url(job.id, a.name))
                 for a in job.artifacts]
    timings = {run.stage: round(run.seconds, 3) for run in job.stage_runs
               if run.outcome in ("succeeded", "skipped") and run.seconds is not None}
    error = (JobError(code=job.error_code, message=job.error_message or job.error_code)
             if job.error_code else None)
    return JobOut(
        id=job.id, status=job.status, stage=job.stage, progress=min(max(job.progress, 0.0), 1.0),
        message=job.message, queue_position=job.queue_position,
        prompt=job.prompt, input_kind=job.input_kind, options=job.options or {},
        attempts=job.attempts, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at, timings=timings,
        stages=[StageTiming(stage=r.stage, attempt=r.attempt, outcome=r.outcome,
                            seconds=None if r.seconds is None else round(r.seconds, 3))
                for r in job.stage_runs],
        error=error, artifacts=artifacts,
        links=JobLinks(self=job_url(job.id), events=f"{job_url(job.id)}/events",
                       artifacts={a.name: a.url for a in artifacts}),
        interpretation=prompt_interpretation(job.prompt))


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
                          unused_words=program.unused, understood=understood)


def job_snapshot(session: Session, job: Job) -> dict:
    """The small JSON body of a server-sent event."""
    return {"id": str(job.id), "status": job.status, "stage": job.stage,
            "progress": round(min(max(job.progress, 0.0), 1.0), 4), "message": job.message,
            "queue_position": repository.queue_position(session, job=job),
            "error": ({"code": job.error_code, "message": job.error_message}
                      if job.error_code else None)}
