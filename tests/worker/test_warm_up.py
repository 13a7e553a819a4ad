"""A worker's pool child pays the pipeline's one-off costs at start, not in its first job."""

from worker import celery_app, execution


class _Runner:
    STAGES = ("init",)

    def __init__(self):
        self.warmed = 0

    def warm_up(self):
        self.warmed += 1
        return {"step": 0.0}


class _StandIn:
    STAGES = ("init",)


def test_the_child_warms_up_its_stage_runner_and_skips_a_stand_in_without_warm_up(monkeypatch):
    runner = _Runner()
    monkeypatch.setattr(execution, "_process_stages", runner)
    celery_app._warm_up_stages()
    assert runner.warmed == 1
    monkeypatch.setattr(execution, "_process_stages", _StandIn())
    celery_app._warm_up_stages()                       # nothing to call, nothing raised
    assert execution.process_stages().__class__ is _StandIn


def test_pipeline_warm_up_loads_the_sentence_model_and_its_prototypes(monkeypatch):
    from pipeline import stages
    from pipeline.motion import prompt

    prompt.embedding_model.cache_clear()
    prompt._prototype_matrix.cache_clear()
    seconds = stages.warm_up()
    assert set(seconds) == {"imports", "sentence model", "opengl"}
    assert all(s >= 0 for s in seconds.values())
    assert prompt.embedding_model.cache_info().currsize == 1
    names, protos = prompt._prototype_matrix()
    assert prompt._prototype_matrix.cache_info().hits >= 1       # computed by the warm-up, not now
    assert protos.shape == (len(names), 384)


def test_celery_waits_long_enough_for_a_warming_child():
    from store.settings import Settings

    assert celery_app.celery_config(Settings())["worker_proc_alive_timeout"] >= 60
