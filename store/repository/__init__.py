"""Every query the API and the tasks run against the job store, one module per aggregate:
`keys` (API keys), `jobs` (job and artifact rows), `attempts` (stage attempts and the job's
lease), `sweeps` (what the sweeper looks for) and `reads` (the API's read models).

Functions take an explicit `Session` and keyword-only arguments; they flush but never commit (the
caller's `session_scope` decides). State changes that can race (lease, progress, cancel, sweeper)
are single conditional UPDATEs, so two processes can never both win.
"""

from store.repository._common import ANY_OWNER, is_waiting
from store.repository.attempts import (
    acquire_lease,
    close_unfinished_attempts,
    fence_attempt,
    finish_running_stage,
    finish_stage,
    finished_stages,
    later_stage_started,
    release_lease,
    renew_attempt_lease,
    renew_lease,
    set_attempt_lease,
    stage_attempts,
    stage_history,
    start_stage,
    unfinished_attempts,
    write_progress,
)
from store.repository.jobs import (
    IdempotencyConflict,
    JobPage,
    cancel_job,
    count_active_jobs,
    count_jobs_by_status,
    create_job,
    decode_cursor,
    delete_job,
    existing_job_ids,
    find_job_by_idempotency_key,
    get_artifact,
    get_job,
    jobs_created_before,
    list_artifacts,
    list_jobs,
    mark_enqueued,
    mark_failed,
    mark_succeeded,
    queue_position,
    record_artifacts,
    release_idempotency_key,
)
from store.repository.keys import (
    TOKEN_PREFIX,
    authenticate_api_key,
    create_api_key,
    get_active_key,
    get_api_key,
    hash_token,
    list_api_keys,
    revoke_api_key,
)
from store.repository.reads import (
    ArtifactRecord,
    JobRecord,
    StageRunRecord,
    finished_stage_seconds,
    get_job_details,
    ping,
    read_owned_job,
)
from store.repository.sweeps import (
    LostAttempt,
    claim_stale_queued,
    claim_stalled_running,
    lapsed_attempts,
    mark_attempt_lost,
    overdue_running_jobs,
    running_jobs_needing,
    running_jobs_started_before,
    stale_queued_jobs,
    stalled_running_jobs,
)

__all__ = [
    "ANY_OWNER", "TOKEN_PREFIX", "hash_token", "create_api_key", "authenticate_api_key", "get_active_key",
    "get_api_key", "list_api_keys", "revoke_api_key", "IdempotencyConflict", "create_job",
    "find_job_by_idempotency_key", "get_job", "JobPage", "decode_cursor", "list_jobs",
    "count_active_jobs", "count_jobs_by_status", "queue_position", "list_artifacts", "get_artifact",
    "cancel_job", "mark_enqueued", "record_artifacts", "mark_succeeded", "mark_failed",
    "jobs_created_before", "delete_job", "existing_job_ids", "stage_history", "finished_stages",
    "acquire_lease", "renew_lease", "release_lease", "stage_attempts", "unfinished_attempts",
    "close_unfinished_attempts", "later_stage_started", "start_stage", "finish_stage", "write_progress",
    "claim_stale_queued", "stale_queued_jobs", "stalled_running_jobs", "claim_stalled_running",
    "overdue_running_jobs", "ping", "finished_stage_seconds", "ArtifactRecord", "StageRunRecord",
    "JobRecord", "read_owned_job", "get_job_details", "set_attempt_lease", "renew_attempt_lease",
    "fence_attempt", "finish_running_stage", "LostAttempt", "lapsed_attempts", "mark_attempt_lost",
    "running_jobs_needing", "running_jobs_started_before", "release_idempotency_key", "is_waiting",
]
