"""The one JSON writer: strict JSON, non-finite numbers null and listed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.io.jsonio import dumps, dumps_document, loads_strict


def test_non_finite_numbers_become_null_and_are_listed_by_path():
    doc = {"metrics": {"loop_seam_error": math.nan, "jitter": 0.25},
           "segments": [{"metrics": {"floating": np.float32("inf")}}, {"x": -math.inf}],
           "frames": np.int64(48), "ok": np.bool_(True), "where": Path("a/b")}
    text = dumps_document(doc)
    back = loads_strict(text)
    assert back["metrics"] == {"loop_seam_error": None, "jitter": 0.25}
    assert back["segments"] == [{"metrics": {"floating": None}}, {"x": None}]
    assert (back["frames"], back["ok"], back["where"]) == (48, True, "a/b")
    assert back["non_finite"] == {"$.metrics.loop_seam_error": "NaN",
                                  "$.segments[0].metrics.floating": "Infinity",
                                  "$.segments[1].x": "-Infinity"}


def test_a_finite_document_gets_no_note_and_round_trips():
    doc = {"a": [1, 2.5, None, "x"], "b": {"c": np.arange(3, dtype=np.float64)}}
    back = loads_strict(dumps_document(doc))
    assert back == {"a": [1, 2.5, None, "x"], "b": {"c": [0.0, 1.0, 2.0]}}


def test_dumps_is_strict_and_compact_on_request():
    assert dumps({"p": math.nan, "q": [1, 2]}, compact=True) == '{"p":null,"q":[1,2]}'
    with pytest.raises(TypeError, match=r"\$\.bad"):
        dumps({"bad": object()})


def test_the_strict_parser_refuses_what_python_accepts():
    for text in ('{"x": NaN}', "[Infinity]", '{"y": -Infinity}'):
        assert json.loads(text) is not None  # Python's default reader takes it
        with pytest.raises(ValueError, match="not strict JSON"):
            loads_strict(text)
