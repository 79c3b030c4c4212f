"""Run ``supercav.runner.reproduce`` with a stand-in notebook executor, as a separate process.

Used by tests/test_reliability.py for the permission cases: run under an unprivileged uid
(``setpriv``) when the tests run as root, since chmod does not restrict root. Usage::

    python tests/fault_run.py '{"out": "/path/to/OUT"}'
    python tests/fault_run.py '{"out": "/path/to/OUT", "outputs": ["tables/x.csv"]}'

Exit code: that of :func:`supercav.runner.reproduce.reproduce`; its error lines go to stderr.
"""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))

import fixture_specs  # noqa: E402,F401  (registers the fixture specs)

from supercav.runner import reproduce as rp  # noqa: E402

OUTPUTS = ("tables/fx_a.csv", "figures/fx_a.png")
NOTEBOOK = rp.NotebookSpec("nb_ok_a", ROOT / "tests" / "fixtures" / "nb_ok_a.ipynb", "fixture_ok",
                           {}, OUTPUTS, "fixture A")


def fake_execute(source, executed, parameters, repo, **kwargs):
    """Write what the notebook would write (``new <path>`` in every expected output)."""
    import nbformat

    out = Path(parameters["out_dir"])
    for rel in NOTEBOOK.expected_outputs:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(f"new {rel}\n")
    nbformat.write(nbformat.v4.new_notebook(), str(executed))


def main() -> int:
    global NOTEBOOK
    args = json.loads(sys.argv[1])
    if "outputs" in args:  # another set of expected outputs (relative paths)
        NOTEBOOK = rp.NotebookSpec(NOTEBOOK.name, NOTEBOOK.path, NOTEBOOK.spec_name, {},
                                   args["outputs"], NOTEBOOK.description)
    rp._execute_notebook = fake_execute
    return rp.reproduce(args["out"], notebooks=[NOTEBOOK], log=lambda line: None,
                        error_log=lambda line: print(line, file=sys.stderr))


if __name__ == "__main__":
    sys.exit(main())
