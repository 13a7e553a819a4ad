"""Submitting and canceling jobs: the few steps that span the store, the row and the broker.

`submit_job` writes the job directory, commits the row, then enqueues (a lost enqueue leaves a
queued row that the sweeper re-enqueues). The API calls these instead of re-implementing them.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable
from pathlib import Path

from pipeline.config import AnimateOptions
from pipeline.io.limits import InputLimits
from store import repository as repo
from store.artifacts import sha256_file, store_from_settings
from store.db import session_scope
from store.artifacts import is_disk_full
from store.models import Job
from store.settings import Settings, get_settings

log = logging.getLogger(__name__)


class StorageFull(Exception):
    """The artifact disk has no room for a new job (the API answers 507 storage_full)."""


def submit_job(*, upload: Path, kind: str, prompt: str, options: AnimateOptions,
               owner_id: uuid.UUID | None, mask: Path | None = None, idempotency_key: str | None = None,
               request_checksum: str | None = None, settings: Settings | None = None,
               enqueue: bool = True, limits: InputLimits | None = None,
               motion: Path | None = None) -> tuple[Job, bool]:
    """Create (or find, for a repeated idempotency key) a job; returns (job, created).

    ``limits`` (the settings' when None) go into the job's job.json: the stages read the upload
    under the limits it was accepted under. ``motion``: a BVH clip animating the job instead of
    its prompt.

    Raises `repository.IdempotencyConflict` when the key was used for a different request.
    """
    from pipeline.stages import prepare_job_dir

    settings = settings or get_settings()

    def prepare(workdir: Path) -> str:
        prepare_job_dir(workdir, Path(upload), kind, prompt, options, mask=Path(mask) if mask else None,
                        limits=limits or settings.input_limits(),
                        motion=Path(motion) if motion else None)
        return kind

    return _create(prepare, settings=settings, owner_id=owner_id, prompt=prompt, options=options,
                   idempotency_key=idempotency_key, request_checksum=request_checksum,
                   enqueue=enqueue)


def submit_derived_job(*, source_id: uuid.UUID, mode: str, prompt: str, options: AnimateOptions,
                       owner_id: uuid.UUID | None, mask: Path | None = None, joints: Path | None = None,
                       idempotency_key: str | None = None, request_checksum: str | None = None,
                       settings: Settings | None = None, enqueue: bool = True,
                       limits: InputLimits | None = None) -> tuple[Job, bool]:
    """Create a job from a succeeded job's folder (the caller checked that it is the owner's):
    ``mode`` "remix" animates its rig again, "correction" rigs its drawing again from the
    corrected ``mask`` and/or ``joints``. Returns (job, created) like `submit_job`."""
    from pipeline.stages import prepare_correction_dir, prepare_remix_dir

    settings = settings or get_settings()
    source_dir = store_from_settings(settings).job_dir(source_id)
    job_limits = limits or settings.input_limits()

    def prepare(workdir: Path) -> str:
        if mode == "remix":
            return prepare_remix_dir(workdir, source_dir / "rig.glb", prompt, options, source_dir=source_dir,
                                     source_job=str(source_id), limits=job_limits)
        return prepare_correction_dir(workdir, source_dir, prompt, options, mask=mask, joints=joints,
                                      source_job=str(source_id), limits=job_limits)

    return _create(prepare, settings=settings, owner_id=owner_id, prompt=prompt, options=options,
                   idempotency_key=idempotency_key, request_checksum=request_checksum,
                   enqueue=enqueue, source_job_id=source_id, mode=mode)


def _create(prepare: Callable[[Path], str], *, settings: Settings, owner_id: uuid.UUID | None,
            prompt: str, options: AnimateOptions, idempotency_key: str | None,
            request_checksum: str | None, enqueue: bool, source_job_id: uuid.UUID | None = None,
            mode: str = "new") -> tuple[Job, bool]:
    """Write a new job's directory (``prepare(workdir)`` → its input kind), then its row; no
    directory is left without a row. Enqueues when asked."""
    if idempotency_key is not None:
        with session_scope(settings.database_url) as session:
            existing = repo.find_job_by_idempotency_key(session, owner_id=owner_id,
                                                        idempotency_key=idempotency_key)
            if existing is not None:
                if existing.request_checksum != request_checksum:
                    raise repo.IdempotencyConflict(existing)
                return existing, False
    store = store_from_settings(settings)
    job_id = uuid.uuid4()
    try:
        with store.workdir(job_id) as workdir:
            kind = prepare(workdir)
            job_file = _upload_in(workdir)
            has_mask = (workdir / "input" / "mask.img").exists()
    except BaseException as exc:
        store.delete(job_id)  # no half-written directory without a row
        if is_disk_full(exc):
            raise StorageFull("the artifact disk has no room for the upload") from exc
        raise
    try:
        with session_scope(settings.database_url) as session:
            job, created = repo.create_job(
                session, job_id=job_id, owner_id=owner_id, prompt=prompt,
                options=options.model_dump(mode="json"), input_kind=kind,
                input_name=f"input/{job_file.name}", input_checksum=sha256_file(job_file),
                mask_name="input/mask.img" if has_mask else None, idempotency_key=idempotency_key,
                request_checksum=request_checksum, source_job_id=source_job_id, mode=mode)
    except BaseException:
        store.delete(job_id)
        raise
    if not created:  # lost an idempotency race to an identical request
        store.delete(job_id)
        return job, False
    if enqueue:
        try_enqueue(job.id, settings=settings)
    return job, True


def _upload_in(workdir: Path) -> Path:
    uploads = sorted((workdir / "input").glob("upload.*"))
    if len(uploads) != 1:
        raise RuntimeError(f"expected one upload in {workdir / 'input'}, found {len(uploads)}")
    return uploads[0]


def try_enqueue(job_id: uuid.UUID | str, *, settings: Settings | None = None) -> bool:
    """Enqueue; a broker failure is logged, not raised (the sweeper retries the queued row)."""
    from worker.tasks import enqueue_job

    try:
        enqueue_job(job_id, settings=settings)
        return True
    except Exception:
        log.warning("enqueue of job %s failed; the sweeper will retry", job_id, exc_info=True)
        return False


def cancel(*, job_id: uuid.UUID | str, owner_id=repo.ANY_OWNER,
           settings: Settings | None = None) -> tuple[Job | None, bool]:
    """Cancel a job the caller owns; returns (job, changed) with job None when it is not theirs."""
    from worker.tasks import revoke_job_tasks

    settings = settings or get_settings()
    with session_scope(settings.database_url) as session:
        job, changed = repo.cancel_job(session, job_id=job_id, owner_id=owner_id)
    if changed and job is not None:
        try:
            revoke_job_tasks(list(job.task_ids or []))
        except Exception:  # the row already says canceled; every task checks it first
            log.warning("revoke of job %s tasks failed", job_id, exc_info=True)
    return job, changed
