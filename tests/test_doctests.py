"""The docstring examples of supercav/ run with the README's test command (issue 34, item 4).

pyproject.toml's pytest options collect ``supercav/`` with ``--doctest-modules``; here: that they
do, that no example is skipped, and that the README quotes the number of ``>>>`` lines run.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import re
import tomllib
from pathlib import Path

import supercav

ROOT = Path(__file__).resolve().parents[1]


def examples() -> list[tuple[str, doctest.Example]]:
    """(module, example) of every docstring example of the package (``__main__`` aside, as pytest does)."""
    names = ["supercav"] + [m.name for m in pkgutil.walk_packages(supercav.__path__, "supercav.")
                            if m.name != "supercav.__main__"]
    finder = doctest.DocTestFinder()
    return [(name, ex) for name in names for test in finder.find(importlib.import_module(name), name)
            for ex in test.examples]


def test_the_test_command_collects_the_package_s_doctests():
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "supercav" in options["testpaths"] and "tests" in options["testpaths"]
    assert "--doctest-modules" in options["addopts"].split()


def test_no_example_is_skipped_and_the_readme_counts_them():
    found = examples()
    skipped = [name for name, ex in found if ex.options.get(doctest.SKIP)]
    assert skipped == [], f"skipped docstring examples in {sorted(set(skipped))}"
    quoted = re.search(r"--doctest-modules` on `supercav/`: ([\d,]+) `>>>` lines", (ROOT / "README.md").read_text())
    assert quoted, "the README's test command paragraph quotes the number of docstring examples"
    assert int(quoted.group(1).replace(",", "")) == len(found)
    assert len(found) >= 200  # the finder sees the package (234 when written)
