"""The job body says what the prompt was read as: the motion program in words, the prompt's
single-action class, the program's main verb and the words no rule read."""

from __future__ import annotations

from tests.api.conftest import SMALL_OPTIONS, drawing_png, job_files


def _post(client, key, prompt: str) -> dict:
    files, data = job_files(drawing_png(), prompt=prompt, options=SMALL_OPTIONS)
    response = client.post("/v1/jobs", files=files, data=data, headers=key.headers)
    assert response.status_code == 202, response.text
    return response.json()


def test_job_body_carries_the_interpretation(client, key):
    body = _post(client, key, "a girl walks to the door and then jumps while waving her left hand")
    got = client.get(f"/v1/jobs/{body['id']}", headers=key.headers).json()
    for b in (body, got):
        it = b["interpretation"]
        assert it["text"] == "walk forward, then jump + left hand: wave"
        assert it["main_action"] == "walk" and it["main_verb"] == "walk" and it["understood"] is True
        assert it["unused_words"] == ["door"]
    listed = client.get("/v1/jobs", headers=key.headers).json()["data"]
    assert any(j["id"] == body["id"] and j["interpretation"]["main_action"] == "walk" for j in listed)


def test_the_main_verb_is_the_programs_and_the_class_stays(client, key):
    it = _post(client, key, "the kid sits down slowly")["interpretation"]
    assert (it["text"], it["main_action"], it["main_verb"]) == ("sit slowly", "idle", "sit")


def test_a_prompt_the_rules_cannot_read_says_so(client, key):
    it = _post(client, key, "xyzzy plugh")["interpretation"]
    assert it["understood"] is False and it["text"] == "" and it["unused_words"] == ["xyzzy", "plugh"]
