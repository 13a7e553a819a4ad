"""The project's one JSON writer: strict JSON (RFC 8259) only.

Python's `json` writes NaN and Infinity by default, which no strict parser (browsers' `JSON.parse`,
Go, Rust, `jq`) accepts. Every JSON the project writes — stage artifacts, CLI output, server-sent
events — goes through `dumps`: values are first made plain (numpy scalars and arrays, paths), a
number that is not finite becomes ``null``, and `json.dumps(allow_nan=False)` then guarantees the
result. `dumps_document` also says which values were replaced (``non_finite``: JSON path → what
the value was), so a reader can tell "does not apply" (a jump has no loop seam) from "missing".
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

NON_FINITE_KEY = "non_finite"


def _describe(x: float) -> str:
    return "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")


def plain(value: Any, path: str = "$", replaced: dict[str, str] | None = None) -> Any:
    """``value`` as plain JSON types: numpy → Python, paths → str, tuples → lists, and every
    non-finite float → None (recorded in ``replaced`` under its JSON path, e.g.
    ``$.metrics.loop_seam_error``)."""
    if isinstance(value, dict):
        return {str(k): plain(v, f"{path}.{k}", replaced) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v, f"{path}[{i}]", replaced) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return plain(value.tolist(), path, replaced)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isfinite(x):
            return x
        if replaced is not None:
            replaced[path] = _describe(x)
        return None
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (str, int)):
        return value
    raise TypeError(f"not JSON serialisable at {path}: {type(value).__name__}")


def dumps(value: Any, *, indent: int | None = None, sort_keys: bool = False,
          compact: bool = False) -> str:
    """Strict JSON text of ``value`` (non-finite numbers written as null)."""
    separators = (",", ":") if compact else None
    return json.dumps(plain(value), indent=indent, sort_keys=sort_keys, separators=separators,
                      allow_nan=False)


def dumps_document(doc: dict, *, indent: int | None = 2, sort_keys: bool = True) -> str:
    """Strict JSON of a document (a dict); the values that were not finite are listed under
    ``non_finite`` (only when there are any)."""
    replaced: dict[str, str] = {}
    clean = plain(doc, "$", replaced)
    if replaced:
        clean[NON_FINITE_KEY] = {**(clean.get(NON_FINITE_KEY) or {}), **replaced}
    return json.dumps(clean, indent=indent, sort_keys=sort_keys, allow_nan=False)


def _refuse_constant(name: str):
    raise ValueError(f"not strict JSON: {name}")


def loads_strict(text: str | bytes) -> Any:
    """Parse JSON, refusing NaN, Infinity and -Infinity (which `json.loads` accepts)."""
    return json.loads(text, parse_constant=_refuse_constant)
