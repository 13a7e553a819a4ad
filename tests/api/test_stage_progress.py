"""The stage list is `pipeline.stages.STAGE_INFO`: the worker's progress, the API's per-stage
progress and the web page all follow it (the page hard-codes no stage)."""

from __future__ import annotations

import re

import pytest

from api.serialize import stage_progress
from pipeline.stages import STAGE_INFO, STAGES, job_fraction, stage_fraction
from tests.api.conftest import REPO
from tests.api.test_jobs import post_job


def _states(progress) -> list[tuple[str, str, float]]:
    return [(s.stage, s.state, round(s.fraction, 6)) for s in progress]


def test_weights_fill_the_bar_and_invert():
    assert sum(info.weight for info in STAGE_INFO) == pytest.approx(1.0)
    assert STAGES == ("init", "optimize", "secondary", "render")
    assert job_fraction("optimize", 0.5) == pytest.approx(0.25 + 0.45 / 2)
    for stage in STAGES:
        for fraction in (0.0, 0.3, 1.0):
            assert stage_fraction(stage, job_fraction(stage, fraction)) == pytest.approx(fraction)


def test_a_running_job_shows_done_running_and_pending_stages():
    progress = stage_progress("running", "optimize", 0.25 + 0.45 * 0.4, {"init": "succeeded"})
    assert _states(progress) == [("init", "done", 1.0), ("optimize", "running", 0.4),
                                 ("secondary", "pending", 0.0), ("render", "pending", 0.0)]
    assert [s.label for s in progress] == [info.label for info in STAGE_INFO]


def test_a_stopped_job_marks_where_it_stopped():
    failed = stage_progress("failed", "secondary", 0.7, {"init": "succeeded", "optimize": "succeeded",
                                                        "secondary": "failed"})
    assert [s.state for s in failed] == ["done", "done", "failed", "pending"]
    canceled = stage_progress("canceled", "init", 0.1)
    assert [s.state for s in canceled] == ["canceled", "pending", "pending", "pending"]
    # An earlier stage whose last attempt failed is not shown done, even behind the current one.
    retried = stage_progress("running", "optimize", 0.3, {"init": "failed"})
    assert retried[0].state == "pending"
    assert [s.state for s in stage_progress("succeeded", "render", 1.0)] == ["done"] * 4
    assert [s.state for s in stage_progress("queued", None, 0.0)] == ["pending"] * 4


def test_the_job_record_carries_every_stage(client, key):
    job = post_job(client, key).json()
    assert [(s["stage"], s["label"], s["state"]) for s in job["stage_progress"]] == \
        [(info.name, info.label, "pending") for info in STAGE_INFO]


def test_the_web_page_names_no_stage_itself():
    static = REPO / "api" / "static"
    assert "stage_progress" in (static / "jobs.js").read_text(encoding="utf-8")
    script = "\n".join(p.read_text(encoding="utf-8") for p in static.glob("*.js"))
    for word in [info.name for info in STAGE_INFO] + [info.label for info in STAGE_INFO]:
        assert not re.search(rf"['\"`]{word}['\"`:]", script), word  # as a string or a key
