"""The example results the web page plays on a first visit (api/static/examples, made by
tools/make_web_examples.py): valid glTF, small, animated and skinned, and in step with their list."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.e2e.test_web import glb_json
from tools.make_web_examples import EXAMPLES, MANIFEST, MAX_BYTES, OPTIONS

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE_DIR = MANIFEST.parent


def _manifest() -> dict:
    return json.loads(MANIFEST.read_text())


def test_the_list_names_every_bundled_example_and_nothing_else():
    manifest = _manifest()
    assert manifest["options"] == OPTIONS
    assert [e["name"] for e in manifest["examples"]] == [name for name, _, _ in EXAMPLES]
    assert {e["file"] for e in manifest["examples"]} == {p.name for p in EXAMPLE_DIR.glob("*.glb")}
    for entry, (_, drawing, prompt) in zip(manifest["examples"], EXAMPLES):
        assert entry["drawing"] == drawing and (ROOT / "examples" / "drawings" / drawing).is_file()
        assert entry["prompt"] == prompt and entry["read_as"]
    # Three different kinds of body.
    assert len({e["morphology"] for e in manifest["examples"]}) == 3


@pytest.mark.parametrize("entry", _manifest()["examples"], ids=lambda e: e["name"])
def test_each_example_is_small_valid_skinned_and_animated(entry, gltf_validator):
    path = EXAMPLE_DIR / entry["file"]
    assert 10_000 < path.stat().st_size <= MAX_BYTES
    gltf_validator(path)
    gltf = glb_json(path.read_bytes())
    assert len(gltf["skins"]) == 1 and len(gltf["skins"][0]["joints"]) >= 5
    [animation] = gltf["animations"]
    # The clip lasts what the list says: the largest keyframe time of its samplers.
    end = max(gltf["accessors"][s["input"]]["max"][0] for s in animation["samplers"])
    frames, fps = OPTIONS["frames"], OPTIONS["fps"]
    assert end == pytest.approx((frames - 1) / fps, abs=1e-4)
    assert entry["duration_s"] == pytest.approx(end, abs=2e-3)
