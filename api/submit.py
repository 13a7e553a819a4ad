"""Creating a job from an upload: the form's checks, cost, storage and routing checks,
idempotency, the active-job limit, then the worker.

`check_form` (cheap: the form's shape, prompt, options, sniffed formats) runs before the files are
decoded by `check_contents` (in a thread); both are `pipeline.io.inputs` under the settings'
`InputLimits`, so the API refuses exactly what the pipeline would.

Before anything is stored: options whose estimated work (`pipeline.cost`) is over
``max_job_cost_s`` are refused (422 ``job_too_costly``, naming the limit); an artifact disk with
less than ``min_free_bytes`` free after the upload answers 507 ``storage_full`` (as does one that
fills up while the job directory is written, which is then removed); a job needing the GPU queue
(MoSDS guidance) when no GPU worker has sent a heartbeat for ``registry_stale_s`` answers 503
``guidance_unavailable``.

`worker.jobs.submit_job` writes the job directory and commits the row; the API enqueues after
that through ``app.state.enqueue`` (a lost enqueue leaves a queued row that the worker's sweeper
re-enqueues). The active-job count and the insert happen under a per-key Redis lock, so two
parallel submissions cannot both squeeze under the limit.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import logging
import shutil
import time
import uuid
from dataclasses import dataclass
from typing import Protocol

from fastapi.concurrency import run_in_threadpool
from redis.exceptions import RedisError
from sqlalchemy.orm import Session

from api.config import ApiSettings
from api.database import Database
from api.errors import ApiError
from api.ratelimit import SubmitLock, active_jobs_exceeded, unavailable
from api.uploads import FILE_FIELDS, JobForm, UploadedFile
from pipeline.clips import parse_clips
from pipeline.config import AnimateOptions
from pipeline.cost import estimate_seconds
from pipeline.errors import InputError
from pipeline.io import inputs
from pipeline.io.limits import InputLimits
from store import repository
from store.models import ApiKey
from worker import jobs, registry
from worker.tasks import wants_gpu

log = logging.getLogger(__name__)


@dataclass
class CheckedUpload:
    """A request that passed every check: what the worker needs to create the job."""

    kind: str  # "sketch" | "mesh"
    upload: UploadedFile
    mask: UploadedFile | None
    prompt: str
    options: AnimateOptions
    options_json: dict
    limits: InputLimits
    motion: UploadedFile | None = None   # a BVH clip animating the job instead of the prompt

    def fingerprint(self) -> str:
        """Hash of everything that defines the job: the same job → the same fingerprint. The
        options are hashed as parsed (defaults filled in), so `{"seed": 0}` written out is the
        same request as leaving the seed out."""
        digest = hashlib.sha256()
        options = self.options.model_dump(mode="json")
        for part in (self.kind, self.upload.sha256, self.mask.sha256 if self.mask else "",
                     self.motion.sha256 if self.motion else "", self.prompt,
                     json.dumps(options, sort_keys=True)):
            digest.update(part.encode() + b"\0")
        return digest.hexdigest()

    @property
    def needed_bytes(self) -> int:
        """What the new job's directory needs on the artifact disk, about."""
        return self.upload.size + sum(f.size for f in (self.mask, self.motion) if f is not None)

    def create(self, settings: ApiSettings, owner: ApiKey, idempotency_key: str | None,
               fingerprint: str) -> tuple:
        """Write the job's directory and row (`worker.jobs`); returns (job, created)."""
        return jobs.submit_job(
            upload=self.upload.path, kind=self.kind, prompt=self.prompt, options=self.options,
            owner_id=owner.id, limits=self.limits, mask=self.mask.path if self.mask else None,
            motion=self.motion.path if self.motion else None, idempotency_key=idempotency_key,
            request_checksum=fingerprint, settings=settings, enqueue=False)


class JobRequest(Protocol):
    """A checked request for a new job: an upload (`CheckedUpload`) or a job made from another
    (`api.derived.CheckedDerived`)."""

    options: AnimateOptions

    def fingerprint(self) -> str: ...

    @property
    def needed_bytes(self) -> int: ...

    def create(self, settings: ApiSettings, owner: ApiKey, idempotency_key: str | None,
               fingerprint: str) -> tuple: ...


@dataclass
class Submitted:
    job_id: uuid.UUID
    created: bool


def _require_format(upload: UploadedFile) -> str:
    """The upload's sniffed format; 415 when its field does not accept it."""
    if upload.size == 0:
        raise ApiError(422, "empty_upload", f"the {upload.field} file is empty", field=upload.field)
    try:
        upload.format = inputs.require_format(upload.head, upload.field)
    except InputError as exc:
        raise ApiError(415, "unsupported_media_type", exc.message, field=upload.field) from None
    return upload.format


def check_form(form: JobForm, limits: InputLimits) -> CheckedUpload:
    """Cheap checks of the form's shape, in the order a client would fix them."""
    sketch, mesh, mask, joints, motion = (form.files.get(name) for name in FILE_FIELDS)
    if joints is not None:
        raise ApiError(422, "invalid_request", "`joints` corrects a finished job's rig: send it "
                       "with `from_job`", field="joints")
    if sketch is not None and mesh is not None:
        raise ApiError(422, "invalid_request", "send either `sketch` or `mesh`, not both",
                       field="mesh")
    if mask is not None and mesh is not None:
        raise ApiError(422, "invalid_request", "`mask` goes with a `sketch`, not a mesh",
                       field="mask")
    upload = sketch or mesh
    if upload is None:
        raise ApiError(422, "missing_upload", "send a drawing as `sketch` or a mesh as `mesh`",
                       field="sketch")
    options, options_json = inputs.read_options(form.texts.get("options"))
    options, prompt = clips_and_prompt(form, options, limits, with_motion=motion is not None)
    _require_format(upload)
    for extra in (mask, motion):
        if extra is not None:
            _require_format(extra)
    return CheckedUpload("sketch" if sketch is not None else "mesh", upload, mask, prompt,
                         options, options_json, limits, motion=motion)


def clips_and_prompt(form: JobForm, options: AnimateOptions, limits: InputLimits,
                      with_motion: bool = False) -> tuple[AnimateOptions, str]:
    """A job has a `prompt` (one clip; optional with a `motion` upload) or `clips` (a JSON
    array, or ``options.clips``), never both. Returns the options with the clips checked under
    ``limits`` and the job's prompt (the first clip's)."""
    clips_text = form.texts.get("clips")
    if clips_text is not None and options.clips is not None:
        raise ApiError(422, "invalid_request", "send the clips as `clips` or as `options.clips`, "
                       "not both", field="clips")
    if clips_text is None and options.clips is None:
        text = form.texts.get("prompt")
        # a motion capture clip needs no words; a prompt sent with one is kept for the record
        if with_motion and not (text or "").strip():
            return options, ""
        return options, inputs.check_prompt(text, limits)
    if form.texts.get("prompt") is not None:
        raise ApiError(422, "invalid_request", "send either a `prompt` or `clips`, not both",
                       field="prompt")
    if clips_text is not None:
        try:
            raw = json.loads(clips_text)
        except (ValueError, RecursionError):
            raise InputError("invalid_clip", "clips must be a JSON array of {name, prompt} objects",
                             field="clips") from None
    else:
        raw = [c.model_dump(exclude_defaults=True) for c in options.clips or []]
    clips = _with_upload_motion(parse_clips(raw, limits), with_motion)
    options = options.with_updates(clips=[c.model_dump() for c in clips])
    return options, clips[0].prompt


UPLOADED_MOTION = "input/motion.bvh"   # where `pipeline.stages.prepare_job_dir` puts the upload


def _with_upload_motion(clips: list, with_motion: bool) -> list:
    """Clips are made from prompts, and one of them (``"source": "bvh"``) may be made from the
    `motion` upload; a client never names a file of the job folder itself."""
    for i, clip in enumerate(clips):
        if clip.source not in ("prompt", "bvh"):
            raise InputError("invalid_clip", f"clip sources are \"prompt\" and \"bvh\", got "
                             f"{clip.source!r}", field=f"clips[{i}].source")
        if clip.motion is not None:
            raise InputError("invalid_clip", "a clip's `motion` is the uploaded file: send the "
                             "BVH as `motion` and give its clip \"source\": \"bvh\"",
                             field=f"clips[{i}].motion")
    bvh = [i for i, c in enumerate(clips) if c.source == "bvh"]
    if len(bvh) > 1 or (bvh and not with_motion):
        raise InputError("invalid_clip", "one clip may be made from the `motion` upload (\"source\": "
                         f"\"bvh\"); {len(bvh)} ask for it and {'one was' if with_motion else 'none was'} sent",
                         field=f"clips[{bvh[-1]}].source")
    if with_motion and not bvh:
        raise ApiError(422, "invalid_request", "a `motion` upload with `clips` needs the clip it "
                       "animates: give that clip \"source\": \"bvh\"", field="clips")
    return [c.model_copy(update={"motion": UPLOADED_MOTION}) if c.source == "bvh" else c
            for c in clips]


def check_contents(checked: CheckedUpload) -> None:
    """Decode the files (`pipeline.io.inputs.check_upload`; blocking: run it in a thread).

    The bytes are the client's, so any failure to read them is answered as unreadable input
    (422), never as a server error; an exception that is not an `InputError` is still logged,
    because it points at a parser bug worth fixing.
    """
    field = checked.kind
    try:
        inputs.check_upload(checked.upload.path, checked.kind, checked.limits,
                            mask=checked.mask.path if checked.mask else None, crop=checked.options.crop)
        if checked.motion is not None:
            field = "motion"
            _frames_from_motion(checked)
    except InputError as exc:
        if exc.field in (None, "file"):  # the pipeline does not know the form's field names
            exc.field = checked.kind
        raise
    except Exception as exc:  # noqa: BLE001 (RecursionError, MemoryError, parser bugs: see above)
        log.warning("reading a %s upload failed unexpectedly", field, exc_info=True)
        code = {"mesh": "invalid_mesh", "motion": "invalid_motion"}.get(field, "invalid_image")
        raise InputError(code, f"the {field} file cannot be read "
                         f"({type(exc).__name__})", field=field) from None


def _frames_from_motion(checked: CheckedUpload) -> None:
    """Read the BVH clip; without ``frames`` in the options the job plays the clip's length."""
    assert checked.motion is not None
    clip = inputs.load_motion(checked.motion.path, checked.limits)
    options = checked.options
    if options.clips:             # the clip made from it plays its length unless told otherwise
        clips = [c.model_copy(update={"frames": inputs.motion_frames(clip.duration, c.fps or options.fps)})
                 if c.source == "bvh" and c.frames is None else c for c in options.clips]
        checked.options = options.with_updates(clips=[c.model_dump() for c in clips])
    elif "frames" not in checked.options_json:
        frames = inputs.motion_frames(clip.duration, options.fps)
        checked.options = AnimateOptions.parse({**options.model_dump(mode="json"), "frames": frames})


def _conflict(key: str) -> ApiError:
    return ApiError(409, "idempotency_conflict", f"Idempotency-Key {key[:60]!r} was already "
                    "used with a different request body", field="Idempotency-Key")


def check_cost(checked: JobRequest, settings: ApiSettings) -> None:
    """422 ``job_too_costly`` for options estimated above ``max_job_cost_s`` of worker time."""
    limit = settings.max_job_cost_s
    if limit <= 0:
        return
    seconds = estimate_seconds(checked.options)
    if seconds > limit:
        raise ApiError(422, "job_too_costly", f"these options need about {seconds:.0f} s of worker "
                       f"time; the limit is {limit:.0f} s (use fewer frames or iterations, or a "
                       "smaller render size or supersample)", field="options")


def storage_full(free_bytes: int, settings: ApiSettings) -> ApiError:
    return ApiError(507, "storage_full", f"the artifact disk is full ({free_bytes} bytes free; "
                    f"{settings.min_free_bytes} are kept free); try again later",
                    headers={"Retry-After": "60"})


def free_bytes(settings: ApiSettings) -> int:
    """Free bytes on the artifact disk (its root is created if missing)."""
    settings.artifact_root.mkdir(parents=True, exist_ok=True)
    return shutil.disk_usage(settings.artifact_root).free


def check_storage(checked: JobRequest, settings: ApiSettings) -> None:
    """507 ``storage_full`` unless the upload fits with ``min_free_bytes`` to spare."""
    needed = checked.needed_bytes
    free = free_bytes(settings)
    if free - needed < settings.min_free_bytes:
        raise storage_full(free, settings)


async def check_routing(checked: JobRequest, settings: ApiSettings, redis) -> None:
    """503 ``guidance_unavailable`` for a MoSDS job while no GPU worker is registered."""
    options = checked.options.model_dump(mode="json")
    if not wants_gpu(options):
        return
    try:
        newest = await redis.zrevrange(registry.consumers_key(settings.queue("gpu")), 0, 0,
                                       withscores=True)
    except (RedisError, OSError):
        raise unavailable("the worker registry") from None
    if not newest or time.time() - float(newest[0][1]) > settings.registry_stale_s:
        raise ApiError(503, "guidance_unavailable", "MoSDS guidance needs a GPU worker and none is "
                       "running; submit with guidance.backend \"none\" or try again later",
                       field="options.guidance.backend", headers={"Retry-After": "60"})


def find_replay(session: Session, settings: ApiSettings, owner: ApiKey, idempotency_key: str,
                fingerprint: str) -> uuid.UUID | None:
    """The job an earlier identical request made under this key (409 if the body differs).

    A key older than ``idempotency_ttl_s`` is forgotten: the request makes a new job."""
    job = repository.find_job_by_idempotency_key(session, owner_id=owner.id,
                                                 idempotency_key=idempotency_key)
    if job is None:
        return None
    age = dt.datetime.now(dt.timezone.utc) - job.created_at
    if age.total_seconds() > settings.idempotency_ttl_s:
        repository.release_idempotency_key(session, job_id=job.id)
        return None
    if job.request_checksum != fingerprint:
        raise _conflict(idempotency_key)
    return job.id


def _active_jobs(session: Session, owner: ApiKey) -> int:
    return repository.count_active_jobs(session, owner_id=owner.id)


def _create(settings: ApiSettings, owner: ApiKey, checked: JobRequest,
            idempotency_key: str | None, fingerprint: str) -> Submitted:
    try:
        job, created = checked.create(settings, owner, idempotency_key, fingerprint)
    except repository.IdempotencyConflict:
        raise _conflict(idempotency_key or "") from None
    except jobs.StorageFull:
        raise storage_full(free_bytes(settings), settings) from None
    return Submitted(job.id, created)


async def submit(db: Database, settings: ApiSettings, lock: SubmitLock, enqueue, owner: ApiKey,
                 checked: JobRequest, idempotency_key: str | None, redis=None) -> Submitted:
    fingerprint = checked.fingerprint()
    if idempotency_key is not None:
        replay = await db.session(find_replay, settings, owner, idempotency_key, fingerprint)
        if replay is not None:
            return Submitted(replay, False)
    check_cost(checked, settings)
    if redis is not None:
        await check_routing(checked, settings, redis)
    await run_in_threadpool(check_storage, checked, settings)
    async with lock.hold(str(owner.id)):
        if settings.max_active_jobs > 0:
            active = await db.session(_active_jobs, owner)
            if active >= settings.max_active_jobs:
                raise active_jobs_exceeded(active, settings.max_active_jobs)
        result = await db.call(_create, settings, owner, checked, idempotency_key, fingerprint)
    if result.created:
        await db.call(enqueue, result.job_id)  # records the task ids on the row
    return result
