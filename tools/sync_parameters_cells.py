"""Rewrite each notebook's ``parameters`` cell from its model in ``supercav/studies/notebook_params.py``.

Usage (from the repository root)::

    python tools/sync_parameters_cells.py [NAME ...]

For every notebook of :data:`supercav.studies.notebook_params.NOTEBOOKS` (or only those named, e.g.
``04_case1``) the body of the cell ``# %% tags=["parameters"]`` of the jupytext source
``notebooks/NN_name.py`` is replaced by :func:`supercav.studies.notebook_params.parameters_cell`
(``name: type = default  # help`` lines), then ``jupytext --sync`` updates the paired ``.ipynb``.
Only that cell changes. Run it after changing a default, a type, a help text or a bound;
``tests/test_notebook_parameters.py`` fails until the cells agree with the models.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from jupytext.cli import jupytext as jupytext_cli

from supercav.studies.notebook_params import NOTEBOOKS, parameters_cell

PARAMETERS_MARKER = re.compile(r'^# %% tags=\["parameters"\]\s*$', re.M)
NEXT_CELL = re.compile(r"^# %%", re.M)


def replace_parameters_cell(text: str, cell: str, path: Path) -> str:
    """Return ``text`` (a py:percent source) with the parameters cell body replaced by ``cell``."""
    match = PARAMETERS_MARKER.search(text)
    if match is None:
        raise SystemExit(f"{path}: no cell '# %% tags=[\"parameters\"]'")
    following = NEXT_CELL.search(text, match.end())
    end = following.start() if following else len(text)
    return text[: match.end()] + "\n" + cell + "\n\n" + text[end:]


def main(argv: list[str]) -> int:
    """Rewrite the cells of the notebooks named in ``argv`` (all if empty); 2 for an unknown name."""
    root = Path.cwd()
    unknown = sorted(set(argv) - {nb.name for nb in NOTEBOOKS})
    if unknown:
        print(f"unknown notebook(s) {unknown}; known: {[nb.name for nb in NOTEBOOKS]}", file=sys.stderr)
        return 2
    for nb in (nb for nb in NOTEBOOKS if not argv or nb.name in argv):
        source = (root / nb.path).with_suffix(".py")
        text = source.read_text(encoding="utf-8")
        new = replace_parameters_cell(text, parameters_cell(nb.params), source)
        if new != text:
            source.write_text(new, encoding="utf-8")
            print(f"rewrote the parameters cell of {source.relative_to(root)}")
        jupytext_cli(["--sync", "--quiet", str(source)])
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
