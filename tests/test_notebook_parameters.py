"""The notebooks' parameters cells against their specs, and re-running a notebook in one kernel.

* every registered notebook's ``parameters`` cell, read by papermill's own inspector (what
  ``papermill --help-notebook`` prints), has exactly the spec's names, in order, with the
  spec's type annotation, default and help text;
* the validation cell checks only the names of the parameters cell and papermill's injected
  cell, so running all cells a second time in the same kernel works, while a misspelt
  injected or hand-edited name is still an error;
* the same, end to end: a notebook's cells executed twice in one kernel with nbclient.
"""

import ast
import json
import os
import sys
from pathlib import Path

import pytest

from supercav.runner import nbparams
from supercav.runner.nbparams import (
    NotebookParameterError,
    ParamSpec,
    get_spec,
    load_registry,
    parameter_cell_names,
    register_spec,
    render_parameters_cell,
    validate_parameters,
)
from supercav.runner.reproduce import NOTEBOOKS

ROOT = Path(__file__).resolve().parents[1]
load_registry()
NAMES = [nb.name for nb in NOTEBOOKS]


def _notebook(name):
    return next(nb for nb in NOTEBOOKS if nb.name == name)


@pytest.mark.parametrize("name", NAMES)
def test_parameters_cell_agrees_with_spec_as_papermill_reads_it(name):
    from papermill.inspection import inspect_notebook

    nb = _notebook(name)
    found = inspect_notebook(str(nb.source_path(ROOT)))
    specs = get_spec(nb.spec_name)
    hint = (f"rewrite the cell with `python tools/sync_parameters_cells.py {name}`; expected:\n"
            + render_parameters_cell(nb.spec_name))
    assert list(found) == [s.name for s in specs], hint
    for spec in specs:
        param = found[spec.name]
        assert param["inferred_type_name"] == spec.annotation, hint
        default = ast.literal_eval(param["default"])
        assert default == spec.default and type(default) is type(spec.default), hint
        assert param["help"] == spec.help_text() and param["help"], hint


@pytest.mark.parametrize("name", NAMES)
def test_parameters_cell_is_exactly_the_rendered_spec(name):
    """The cell holds nothing but the rendered lines (no stray second definition)."""
    import nbformat

    nb = nbformat.read(_notebook(name).source_path(ROOT), as_version=4)
    cell = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    assert cell.source.strip() == render_parameters_cell(_notebook(name).spec_name)


def test_every_spec_parameter_has_help_and_papermill_parsable_text():
    for nb in NOTEBOOKS:
        for spec in get_spec(nb.spec_name):
            assert spec.help_text() and "=" not in spec.help_text(), (nb.name, spec.name)


def test_doc_with_equals_sign_is_refused():
    with pytest.raises(ValueError, match="without '=' or '#'"):
        ParamSpec("n", int, 1, doc="trials for ||Delta|| = 1.2")


# --------------------------------------------------------------------------- bounds in the spec


@pytest.fixture
def bounded_spec():
    register_spec("t_bounds", [
        ParamSpec("n_trials", int, 10, doc="trials", low=1, high=1000),
        ParamSpec("sizes", list, [10, 20], doc="sizes", items=int, low=10, high=5000, min_len=1,
                  max_len=4),
        ParamSpec("gain", float, 0.5, doc="gain", low=0.0),
    ])
    yield "t_bounds"
    nbparams.NOTEBOOK_SPECS.pop("t_bounds", None)


def test_bounds_are_checked_and_named(bounded_spec):
    ok = validate_parameters({"n_trials": 1000, "sizes": [10, 5000], "gain": 0}, bounded_spec)
    assert ok.n_trials == 1000 and ok.gain == 0.0
    cases = [
        ({"n_trials": 1001}, "parameter 'n_trials' for notebook t_bounds: expected a value in [1, 1000], got 1001"),
        ({"n_trials": 0}, "expected a value in [1, 1000], got 0"),
        ({"gain": -0.1}, "expected a value >= 0.0, got -0.1"),
        ({"sizes": [10, 5001]}, "expected list items in [10, 5000], got [10, 5001]"),
        ({"sizes": []}, "expected at least 1 item(s), got 0"),
        ({"sizes": [10] * 5}, "expected at most 4 items, got 5"),
        ({"sizes": [10, 20.5]}, "expected every item to be an int (item 1 is float 20.5), got [10, 20.5]"),
    ]
    for given, message in cases:
        with pytest.raises(NotebookParameterError) as info:
            validate_parameters(given, bounded_spec)
        assert message in str(info.value), (given, str(info.value))


def test_bounds_in_help_and_annotation(bounded_spec):
    specs = {s.name: s for s in get_spec(bounded_spec)}
    assert specs["sizes"].annotation == "list[int]"
    assert specs["sizes"].help_text() == "sizes; each in [10, 5000], 1 to 4 items"
    assert specs["n_trials"].help_text() == "trials; in [1, 1000]"
    assert specs["gain"].help_text() == "gain; at least 0.0"
    assert render_parameters_cell(bounded_spec).splitlines()[1] == (
        "sizes: list[int] = [10, 20]  # sizes; each in [10, 5000], 1 to 4 items")


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="low 2 exceeds high 1"):
        ParamSpec("n", int, 1, low=2, high=1)
    with pytest.raises(ValueError, match="default expected a value in"):
        ParamSpec("n", int, 0, low=1, high=3)
    with pytest.raises(ValueError, match="items must be one of"):
        ParamSpec("n", int, 1, items=int)
    with pytest.raises(ValueError, match="min_len must be an integer"):
        ParamSpec("n", int, 1, min_len=1)


# --------------------------------------------------------------------------- run all twice


def _history_of_run_all(cells):
    """IPython's ``In`` after Run All: '' first, then each cell's source."""
    return [""] + list(cells)


def _fake_kernel_globals(history, **names):
    return {"In": history, "Out": {}, "get_ipython": lambda: None, **names}


@pytest.mark.parametrize("name", NAMES)
def test_validation_cell_twice_against_globals_with_later_names(name):
    """Run All, then Run All again: the second validation sees OUT, ROOT, params, ... too."""
    import nbformat

    nb = nbformat.read(_notebook(name).source_path(ROOT), as_version=4)
    code = [c.source for c in nb.cells if c.cell_type == "code"]
    parameters, validation = code[0], code[1]
    assert "validate_parameters(globals()" in validation
    namespace = {}
    exec(parameters, namespace)
    values = {k: v for k, v in namespace.items() if not k.startswith("__")}
    first = _history_of_run_all([parameters, validation])
    g = _fake_kernel_globals(first, **values)
    params = validate_parameters(g, _notebook(name).spec_name)
    # later cells define more names; then Run All again
    g.update(params=params, OUT={"root": Path("x")}, ROOT=Path("/x"), claims=[1], n_trails_like=3)
    second = first + code[2:] + [parameters, validation]
    g["In"] = second
    again = validate_parameters(g, _notebook(name).spec_name)
    assert vars(again) == vars(params)


def test_injected_and_hand_edited_unknown_names_are_still_errors():
    parameters = render_parameters_cell("04_case1")
    injected = '# Parameters\nn_trails = 5\nout_dir = "/tmp/x"\n'
    history = ["", parameters, injected, "params = validate_parameters(globals(), '04_case1')"]
    g = _fake_kernel_globals(history, n_trails=5, n_trials=200, out_dir="/tmp/x")
    with pytest.raises(NotebookParameterError, match="unknown parameter 'n_trails' for notebook 04_case1"):
        validate_parameters(g, "04_case1")
    edited = parameters + "\nn_trails = 5"
    history = ["", "OUT = 1", edited, "params = validate_parameters(globals(), '04_case1')"]
    with pytest.raises(NotebookParameterError, match="unknown parameter 'n_trails'"):
        validate_parameters(_fake_kernel_globals(history, n_trails=5, OUT=1), "04_case1")
    # the injected cell's values are validated too
    injected = "# Parameters\nn_trials = -3\n"
    history = ["", parameters, injected, "validate"]
    with pytest.raises(NotebookParameterError, match="'n_trials'.*got -3"):
        validate_parameters(_fake_kernel_globals(history, n_trials=-3), "04_case1")


def test_parameter_cell_names_from_history():
    spec = ["a", "b"]
    assert parameter_cell_names(["", "a = 1\nb = 2", "v"], spec) == ["a", "b"]
    assert parameter_cell_names(["", "a: int = 1", "# Parameters\nc = 3\n", "v"], spec) == ["a", "c"]
    assert parameter_cell_names(["", "# Parameters\nc = 3\n", "v"], spec) == ["c"]
    # an unrelated assignment cell before the validation cell is not the parameters cell
    assert parameter_cell_names(["", "x = 1", "v"], spec) is None
    assert parameter_cell_names(["", "print(1)", "v"], spec) is None
    assert parameter_cell_names(["v"], spec) is None


def test_cells_run_out_of_order_check_only_spec_names():
    history = ["", "x = compute()", "params = validate_parameters(globals(), '07_claims')"]
    g = _fake_kernel_globals(history, x=3, OUT={}, out_dir="/tmp/elsewhere")
    assert validate_parameters(g, "07_claims").out_dir == "/tmp/elsewhere"


def test_plain_dict_without_history_checks_every_name():
    with pytest.raises(NotebookParameterError, match="unknown parameter 'OUT'"):
        validate_parameters({"OUT": {}, "out_dir": "x"}, "07_claims")


@pytest.mark.notebook
def test_notebook_run_all_twice_in_one_kernel(tmp_path, monkeypatch):
    """Notebook 07 (papermill-parameterised) executed twice, cell by cell, in one kernel."""
    import nbformat
    from nbclient import NotebookClient
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook

    out = tmp_path / "out"
    nb = load_notebook_node(str(ROOT / "notebooks" / "07_claims.ipynb"))
    nb = parameterize_notebook(nb, {"out_dir": str(out)})
    client = NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT)}})
    with client.setup_kernel():
        for _ in range(2):
            for index, cell in enumerate(nb.cells):
                if cell.cell_type == "code":
                    client.execute_cell(cell, index)  # raises CellExecutionError on failure
    assert (out / "tables" / "claims.csv").is_file()
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
