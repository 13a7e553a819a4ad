"""The package layering (tools/import_graph.py): the library imports none of the service
packages, and the service packages point one way: api → worker → store."""

from __future__ import annotations

import importlib.util
import sys

from tests.conftest import REPO


def _tool():
    spec = importlib.util.spec_from_file_location("import_graph", REPO / "tools" / "import_graph.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("import_graph", module)
    spec.loader.exec_module(module)
    return module


def test_no_import_breaks_the_layering():
    assert _tool().violations() == []


def test_the_package_graph_has_the_expected_edges_and_no_others():
    graph = _tool().build(1)
    edges = {(a, b) for a, b in graph.edges if a != "tools"}
    assert edges == {("api", "worker"), ("api", "store"), ("api", "pipeline"), ("worker", "store"),
                     ("worker", "pipeline"), ("store", "pipeline"), ("migrations", "store")}
    assert not {b for a, b in graph.edges if a == "pipeline"}  # the library imports none of them


def test_lazy_and_relative_imports_are_seen(tmp_path, monkeypatch):
    tool = _tool()
    package = tmp_path / "pipeline" / "sub"
    package.mkdir(parents=True)
    (tmp_path / "pipeline" / "__init__.py").write_text("")
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("def f():\n    from store import repository\n    from . import b\n"
                                  "    from ..other import thing\n")
    (package / "b.py").write_text("")
    monkeypatch.setattr(tool, "ROOT", tmp_path)
    known = {"pipeline", "pipeline.sub", "pipeline.sub.a", "pipeline.sub.b", "pipeline.other",
             "store", "store.repository"}
    assert tool.imported_modules(package / "a.py", known) == {"store.repository", "pipeline.sub.b",
                                                             "pipeline.other"}
