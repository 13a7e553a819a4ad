"""Jobs made from another job of the same key (`from_job`): a *remix* animates its rig again with
a new prompt (no rigging), a *correction* rigs its drawing again from a corrected `mask` and/or
corrected `joints` (its joints.json, edited) and/or another `options.crop`.

The source must be the caller's (another key's job answers 404, exactly like a missing one) and
must have succeeded (409 ``conflict`` otherwise: its rig and review files are complete only
then). Corrections are read by `pipeline.rigging.corrections` before anything is stored, so a
joint outside the silhouette or a cycle is a 422 naming the joint, never a failed job.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from dataclasses import dataclass

from sqlalchemy.orm import Session

from api.config import ApiSettings
from api.errors import ApiError
from api.submit import _require_format, clips_and_prompt
from api.uploads import JobForm, UploadedFile
from pipeline.config import AnimateOptions
from pipeline.errors import InputError
from pipeline.io import inputs
from pipeline.io.limits import InputLimits
from store import repository
from store.artifacts import store_from_settings
from store.models import ApiKey, JobStatus
from worker import jobs

FIELD = "from_job"


@dataclass
class CheckedDerived:
    """A remix or correction request whose form passed its checks (`check_derived_form`); the
    source is checked by `check_source`, the corrections' contents by `check_corrections`."""

    source_id: uuid.UUID
    prompt: str
    options: AnimateOptions            # the source's until `check_source`, unless given
    options_given: bool
    mask: UploadedFile | None
    joints: UploadedFile | None
    limits: InputLimits
    recrop: bool = False               # another crop than the source's: set by `check_source`

    @property
    def mode(self) -> str:
        corrected = self.mask is not None or self.joints is not None or self.recrop
        return "correction" if corrected else "remix"

    def fingerprint(self) -> str:
        """Hash of what defines the job (the source, the prompt, the options as parsed, the files)."""
        digest = hashlib.sha256()
        options = json.dumps(self.options.model_dump(mode="json"), sort_keys=True)
        for part in (self.mode, str(self.source_id), self.mask.sha256 if self.mask else "",
                     self.joints.sha256 if self.joints else "", self.prompt, options):
            digest.update(part.encode() + b"\0")
        return digest.hexdigest()

    @property
    def needed_bytes(self) -> int:
        # The copied upload and rig are counted by the disk check's margin; the new files here.
        return (self.mask.size if self.mask else 0) + (self.joints.size if self.joints else 0)

    def create(self, settings: ApiSettings, owner: ApiKey, idempotency_key: str | None,
               fingerprint: str) -> tuple:
        return jobs.submit_derived_job(
            source_id=self.source_id, mode=self.mode, prompt=self.prompt, options=self.options,
            owner_id=owner.id, mask=self.mask.path if self.mask else None,
            joints=self.joints.path if self.joints else None, idempotency_key=idempotency_key,
            request_checksum=fingerprint, settings=settings, enqueue=False, limits=self.limits)


def is_derived(form: JobForm) -> bool:
    return FIELD in form.texts


def check_derived_form(form: JobForm, limits: InputLimits) -> CheckedDerived:
    """The form's shape: a job id, no new upload, a prompt, optional options, mask and joints."""
    for name in ("sketch", "mesh"):
        if name in form.files:
            raise ApiError(422, "invalid_request", f"`{FIELD}` reuses that job's drawing or mesh; "
                           f"send no `{name}` with it", field=name)
    if "motion" in form.files:
        raise ApiError(422, "invalid_request", f"`motion` animates a new upload; `{FIELD}` jobs take "
                       "a prompt", field="motion")
    try:
        source_id = uuid.UUID(form.texts[FIELD].strip())
    except ValueError:
        raise ApiError(422, "invalid_request", f"`{FIELD}` is not a job id", field=FIELD) from None
    given = form.texts.get("options") is not None
    options = inputs.read_options(form.texts.get("options"))[0] if given else AnimateOptions()
    options, prompt = clips_and_prompt(form, options, limits)   # a remix may have clips too
    mask, joints = form.files.get("mask"), form.files.get("joints")
    if mask is not None:
        _require_format(mask)
    if joints is not None and joints.size == 0:
        raise ApiError(422, "empty_upload", "the joints file is empty", field="joints")
    return CheckedDerived(source_id, prompt, options, given, mask, joints, limits)


def check_source(session: Session, owner: ApiKey, checked: CheckedDerived) -> None:
    """404 unless the caller owns the source; 409 unless it succeeded; 422 for corrections of
    a mesh. Takes the source's options when the request gave none."""
    source = repository.get_job(session, job_id=checked.source_id, owner_id=owner.id)
    if source is None:
        raise ApiError(404, "not_found", "job not found", field=FIELD)  # as `api.errors.not_found`
    if source.status != JobStatus.succeeded.value:
        raise ApiError(409, "conflict", f"job {source.id} is {source.status}; only a succeeded job "
                       "can be remixed or corrected", field=FIELD)
    if checked.mode == "correction" and source.input_kind != "sketch":
        field = "joints" if checked.joints is not None else "mask"
        raise ApiError(422, "invalid_request", "corrections re-rig a drawing; this job's input "
                       "is a mesh", field=field)
    source_options = AnimateOptions.model_validate(source.options or {})
    if not checked.options_given:   # the source's options, with this request's clips (or none)
        checked.options = source_options.with_updates(
            clips=None if checked.options.clips is None else [c.model_dump() for c in checked.options.clips])
    # A new crop changes the silhouette: the drawing is rigged again, not only re-animated.
    checked.recrop = source.input_kind == "sketch" and checked.options.crop != source_options.crop


def check_corrections(checked: CheckedDerived, settings: ApiSettings) -> None:
    """Read the corrected mask and joints against the source's drawing (blocking: a thread)."""
    if checked.mode != "correction":
        return
    from pipeline.rigging.corrections import check_correction_files  # noqa: PLC0415

    source_dir = store_from_settings(settings).job_dir(checked.source_id)
    try:
        check_correction_files(source_dir, mask=checked.mask.path if checked.mask else None,
                               joints=checked.joints.path if checked.joints else None,
                               options=checked.options, limits=checked.limits)
    except InputError as exc:
        if exc.field in (None, "file"):
            exc.field = "joints" if checked.joints is not None else "mask"
        raise
