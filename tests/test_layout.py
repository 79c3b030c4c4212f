"""The package's layout: wings with one direction of import (issue 18).

runner -> studies -> (vehicle -> ilc, report) -> base. Checked twice: by reading every import
statement (lazy ones inside functions included; ``if TYPE_CHECKING:`` blocks excluded), and by
importing each wing in a fresh interpreter in which the wings it may not use cannot be imported.
"""

from __future__ import annotations

import importlib.util
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
graph_tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(graph_tool)

WINGS = graph_tool.WINGS
#: The measured depth of the import graph (lazy imports included); issue 18 asked for 6, which
#: this layout does not reach (docs/layout.md). A guard against the graph growing deeper. Issue 34's
#: split of ilc/algorithms.py and ilc/lifted.py by concern added one level (markov -> lifted -> base ->
#: the update laws, where lifted -> fast -> algorithms were three): 10 before it.
MAX_LEVELS = 11
#: Levels inside the ilc wing: markov, lifted, base, the laws (poilc, peers, constrained, trials), and
#: the back-compatibility re-export algorithms on top.
MAX_ILC_LEVELS = 5


@pytest.fixture(scope="module")
def graph():
    return graph_tool.imports()


def test_every_module_belongs_to_a_wing_or_the_base():
    base = {m for m in graph_tool.modules() if graph_tool.wing(m) == "base"}
    assert base == {"supercav", "supercav.paths", "supercav.validation"}, "a new top-level module: put it in a wing"
    for wing in WINGS:
        assert (ROOT / "supercav" / wing / "__init__.py").is_file()


def test_no_upward_import(graph):
    assert graph_tool.upward(graph) == []


def test_no_import_cycle(graph):
    assert graph_tool.cycles(graph) == []


def test_import_graph_depth_does_not_grow(graph):
    levels = graph_tool.levels(graph)
    assert max(levels.values()) <= MAX_LEVELS
    assert graph_tool.wing_levels(graph, "ilc") <= MAX_ILC_LEVELS


def test_the_former_algorithms_module_is_only_a_re_export(graph):
    """No module of the package imports supercav.ilc.algorithms (it re-exports the names of the
    family modules for code written against it), and its names are those modules' objects."""
    from supercav.ilc import algorithms

    assert [m for m, targets in graph.items() if "supercav.ilc.algorithms" in targets] == []
    for name in algorithms.__all__:
        obj = getattr(algorithms, name)
        home = importlib.import_module(getattr(obj, "__module__", "") or "supercav.ilc.algorithms")
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert home.__name__ != "supercav.ilc.algorithms" and getattr(home, name) is obj, name


def test_the_checker_finds_a_planted_upward_import_and_cycle(graph):
    """The checks above can fail: a study importing the runner, and a two-module cycle."""
    planted = {m: set(t) for m, t in graph.items()}
    planted["supercav.studies.claims"].add("supercav.runner.reproduce")
    planted["supercav.ilc.gi"].add("supercav.vehicle.model")
    assert ("supercav.studies.claims", "supercav.runner.reproduce") in graph_tool.upward(planted)
    assert ("supercav.ilc.gi", "supercav.vehicle.model") in graph_tool.upward(planted)
    planted["supercav.ilc.lifted"].add("supercav.ilc.algorithms")
    assert any("supercav.ilc.lifted" in c for c in graph_tool.cycles(planted))


def test_the_reader_sees_lazy_and_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "supercav"
    (pkg / "ilc").mkdir(parents=True)
    (pkg / "runner").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ilc" / "__init__.py").write_text("")
    (pkg / "runner" / "__init__.py").write_text("")
    (pkg / "runner" / "cli.py").write_text("")
    (pkg / "ilc" / "gi.py").write_text("def f():\n    from ..runner import cli\n")
    (pkg / "ilc" / "fast.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from supercav.runner import cli\n")
    monkeypatch.setattr(graph_tool, "ROOT", tmp_path)
    monkeypatch.setattr(graph_tool, "PACKAGE", pkg)
    found = graph_tool.imports()
    assert found["supercav.ilc.gi"] == {"supercav.runner.cli"}
    assert found["supercav.ilc.fast"] == set()  # annotations only


def test_the_notebooks_machinery_imports_no_study_but_the_parameters(graph):
    """Running, publishing and the summary import no study module but the notebooks' parameter models
    (supercav.studies.notebook_params, which a notebook calls without calling back into the runner), and
    those import no other study: a kernel validating its parameters loads no study's computation."""
    for machinery in ("reproduce", "publish", "executed", "outputs_check", "summary"):
        studies = {t for t in graph[f"supercav.runner.{machinery}"] if t.startswith("supercav.studies.")}
        assert studies <= {"supercav.studies.notebook_params"}, machinery
    assert {t for t in graph["supercav.studies.notebook_params"] if t.startswith(("supercav.studies.", "supercav.runner"))} == set()


BLOCKED = {  # wing -> wings it must import without
    "ilc": ("vehicle", "studies", "report", "runner"),
    "report": ("vehicle", "ilc", "studies", "runner"),
    "vehicle": ("studies", "report", "runner"),
    "studies": ("runner",),
}

_BLOCKER = """
import importlib, pkgutil, sys
blocked = tuple("supercav." + w for w in sys.argv[2].split(","))
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name in blocked or name.startswith(tuple(b + "." for b in blocked)):
            raise ImportError(f"{name} may not be imported here")
        return None
sys.meta_path.insert(0, Blocker())
import supercav
wing = "supercav." + sys.argv[1]
package = importlib.import_module(wing)
for info in pkgutil.iter_modules(package.__path__):
    importlib.import_module(f"{wing}.{info.name}")
print("ok")
"""


@pytest.mark.parametrize("wing", sorted(BLOCKED))
def test_a_wing_imports_with_the_wings_above_it_unimportable(wing):
    run = subprocess.run([sys.executable, "-c", _BLOCKER, wing, ",".join(BLOCKED[wing])],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-2000:]


def test_the_blocker_can_fail():
    """Importing the runner with the studies blocked must fail (the runner uses them)."""
    run = subprocess.run([sys.executable, "-c", _BLOCKER, "runner", "studies"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode != 0 and "may not be imported here" in run.stderr


def test_wing_docstrings_say_what_they_hold_and_may_import():
    import supercav

    for wing in WINGS:
        module = importlib.import_module(f"supercav.{wing}")
        doc = inspect.getdoc(module) or ""
        assert "Imports:" in doc, wing
        holds = {p.stem for p in (ROOT / "supercav" / wing).glob("*.py")} - {"__init__"}
        missing = [m for m in sorted(holds) if m not in doc]
        assert not missing, f"supercav.{wing}'s docstring does not name {missing}"
        assert wing in supercav.__doc__


@pytest.mark.parametrize("wing", ["vehicle", "ilc", "report"])
def test_public_names_are_importable_from_the_wing_and_documented(wing):
    module = importlib.import_module(f"supercav.{wing}")
    assert module.__all__, wing
    for name in module.__all__:
        obj = getattr(module, name)
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        doc = inspect.getdoc(obj) or ""
        assert doc.strip(), f"supercav.{wing}.{name} has no docstring"
        summary = doc.splitlines()[0]
        assert summary.strip() and len(summary) <= 100, f"{wing}.{name}: one-line summary"
        if inspect.isfunction(obj) and inspect.signature(obj).parameters:
            assert "Parameters\n----------" in doc, f"supercav.{wing}.{name}: numpydoc Parameters"


def test_the_issue_s_example_import_works():
    from supercav.ilc import AdaptivePOILC, run_trials  # noqa: F401
    from supercav.vehicle import build_vehicle_ilc, load_scenario, load_vehicle  # noqa: F401


def test_line_kinds_split_wc_l_exactly(tmp_path):
    """The size report's kinds partition each file's lines (their sum is ``wc -l``), and a file
    of known content is split as written: docstrings (module, class, function), comments,
    blank lines, code."""
    sample = tmp_path / "sample.py"
    sample.write_text('"""Module\ndocstring."""\n\n# a comment\nX = 1  # trailing comment is code\n\n\n'
                      'class A:\n    """One line."""\n\n    def f(self):\n        """Two\n        lines."""\n'
                      '        return """not a\n        docstring"""\n')
    assert graph_tool.line_kinds(sample) == {"code": 5, "docstring": 5, "comment": 1, "blank": 4}
    for path in graph_tool.modules().values():
        assert sum(graph_tool.line_kinds(path).values()) == len(path.read_text().splitlines()), path
    per_wing = graph_tool.wing_line_kinds()
    assert set(per_wing) == {"base", *WINGS}
    assert sum(sum(k.values()) for k in per_wing.values()) == sum(
        len(p.read_text().splitlines()) for p in graph_tool.modules().values())


def test_wing_levels_count_only_the_wing_s_own_modules():
    graph = {"supercav.report": {"supercav.report.figures"},
             "supercav.report.figures": {"supercav.report.tables", "supercav.ilc.algorithms"},
             "supercav.report.tables": {"supercav.paths"},
             "supercav.ilc.algorithms": {"supercav.ilc.fast"}, "supercav.ilc.fast": set(),
             "supercav.paths": set()}
    assert graph_tool.wing_levels(graph, "report") == 2  # figures -> tables; ilc and base not counted
    assert graph_tool.wing_levels(graph, "ilc") == 2
    graph["supercav.report.tables"].add("supercav.report.plots")
    graph["supercav.report.plots"] = set()
    assert graph_tool.wing_levels(graph, "report") == 3
