"""The comments of the data files name modules, functions and files that exist (issue 34, item 7).

Every dotted ``supercav.x.y`` name in a TOML file under ``data/`` must import (its longest
importable prefix a module, the rest attributes of it), and every ``path/to/file.py`` must be a
file of the repository.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAME = re.compile(r"supercav(?:\.[A-Za-z_][A-Za-z0-9_]*)+|[A-Za-z0-9_/]+\.py\b")
FILES = sorted(p.relative_to(ROOT / "data").as_posix() for p in (ROOT / "data").rglob("*.toml"))


def resolves(name: str) -> bool:
    """Whether ``name`` is a repository file (``*.py``) or an importable dotted name."""
    if name.endswith(".py"):
        return (ROOT / name).is_file()
    parts = name.split(".")
    for k in range(len(parts), 1, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_the_resolver_can_fail():
    assert resolves("supercav.ilc.trials.run_trials") and resolves("supercav/ilc/trials.py")
    assert not resolves("supercav.params.load_scenario") and not resolves("supercav/model.py")
    assert not resolves("supercav.ilc.trials.no_such_function")


@pytest.mark.parametrize("name", FILES)
def test_every_module_path_in_a_data_comment_exists(name):
    text = (ROOT / "data" / name).read_text()
    missing = [m for m in NAME.findall(text) if not resolves(m.rstrip("."))]
    assert missing == [], f"data/{name} names {missing}"
