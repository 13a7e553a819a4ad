"""The web page's option fields agree with `AnimateOptions`: the bounds, the shown defaults and the
choices of every field come from the same rule the API validates with."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import pytest

from pipeline.config import AnimateOptions

PAGE = Path(__file__).resolve().parents[2] / "api" / "static" / "index.html"


class _Fields(HTMLParser):
    """Every element with a ``data-option``, with its attributes and, for a select, its values."""

    def __init__(self):
        super().__init__()
        self.fields: dict[str, dict] = {}
        self._select: str | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "data-option" in attrs:
            self.fields[attrs["data-option"]] = {"tag": tag, **attrs, "choices": []}
            self._select = attrs["data-option"] if tag == "select" else None
        elif tag == "option" and self._select is not None:
            self.fields[self._select]["choices"].append(attrs.get("value", ""))

    def handle_endtag(self, tag):
        if tag == "select":
            self._select = None


def _property(path: str) -> dict:
    """The JSON-schema property of an option path like ``render.size``."""
    schema = AnimateOptions.model_json_schema()
    node = schema
    for part in path.split("."):
        node = node["properties"][part]
        if "$ref" in node:
            node = {**schema["$defs"][node["$ref"].rsplit("/", 1)[1]], "default": node.get("default")}
    return node


def _page_fields() -> dict[str, dict]:
    parser = _Fields()
    parser.feed(PAGE.read_text())
    return parser.fields


FIELDS = _page_fields()


def test_the_page_has_option_fields():
    assert {"frames", "fps", "seed", "optimize.iterations", "render.size", "render.supersample",
            "guidance.backend", "morphology", "no_physics"} <= set(FIELDS)


@pytest.mark.parametrize("path", [p for p, f in FIELDS.items() if f.get("data-type") == "int"])
def test_number_fields_show_the_models_bounds_and_default(path):
    field, prop = FIELDS[path], _property(path)
    assert int(field["min"]) == prop["minimum"]
    assert ("max" in field) == ("maximum" in prop)
    if "maximum" in prop:
        assert int(field["max"]) == prop["maximum"]
    assert int(field["placeholder"]) == prop["default"]


@pytest.mark.parametrize("path", [p for p, f in FIELDS.items() if f["tag"] == "select"])
def test_choice_fields_offer_exactly_the_models_values(path):
    prop = _property(path)
    values = next((a["enum"] for a in prop.get("anyOf", [prop]) if "enum" in a), None)
    assert values is not None
    assert FIELDS[path]["choices"] == ["", *values]  # "" leaves the service's default


@pytest.mark.parametrize("path", [p for p, f in FIELDS.items() if f.get("data-type") == "bool"])
def test_switches_are_boolean_options_off_by_default(path):
    prop = _property(path)
    assert prop["type"] == "boolean" and prop["default"] is False
