"""The notebooks' parameters cells against their models, and re-running a notebook in one kernel.

* every notebook's ``parameters`` cell is exactly ``parameters_cell(model)``, and papermill's own
  inspector (what ``papermill --help-notebook`` prints) reads every field with its type, default
  and help; the validation cell is the same in all nine;
* the validation cell checks only the names of the parameters cell and papermill's injected cell,
  so running all cells a second time in the same kernel works, while a misspelt injected or
  hand-edited name is still an error;
* the same, end to end: a fixture notebook's cells executed twice in one kernel with nbclient.
"""

import ast
import sys
from pathlib import Path

import nbformat
import pytest

from supercav.studies.notebook_params import (NOTEBOOKS, NotebookParameterError, notebook, parameter_names_in_cell,
                                      parameters_cell, validate_parameters)

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
NAMES = [nb.name for nb in NOTEBOOKS]


def _code_cells(name):
    return [c.source for c in nbformat.read(ROOT / notebook(name).path, as_version=4).cells if c.cell_type == "code"]


@pytest.mark.parametrize("name", NAMES)
def test_parameters_cell_is_generated_from_the_model(name):
    parameters, validation = _code_cells(name)[:2]
    hint = f"rewrite the cell with `python tools/sync_parameters_cells.py {name}`"
    assert parameters.strip() == parameters_cell(notebook(name).params), hint
    assert validation == ("from supercav.studies.notebook_params import validate_parameters\n"
                          f'params = validate_parameters(globals(), "{name}")')


@pytest.mark.parametrize("name", NAMES)
def test_papermill_reads_every_field_with_its_default_and_help(name):
    from papermill import inspect_notebook

    model = notebook(name).params
    found = inspect_notebook(str(ROOT / notebook(name).path))
    assert parameter_names_in_cell(ROOT / notebook(name).path) == list(found)
    assert sorted(found) == sorted(model.model_fields)
    for field_name, field in model.model_fields.items():
        param = found[field_name]
        default = ast.literal_eval(param["default"])
        assert default == field.default and type(default) is type(field.default), field_name
        assert param["help"].startswith(field.description) and "=" not in param["help"], field_name
        assert param["inferred_type_name"] in ("int", "float", "str", "list[int]", "list[float]", "list[str]")


def test_help_states_the_bounds_in_words():
    cell = parameters_cell(notebook("04_case1").params).splitlines()
    assert "n_trials: int = 0  # ILC trials (0: the scenario's [ilc] n_trials); in [0, 5000]" in cell
    assert ('figure2_trials: list[int] = [0, 1, 2, 5, 20, 200]  # trials drawn in Figure 2 (one beyond n_trials is named, not drawn); each in [0, 5000], '
            '1 to 20 items') in cell
    assert "qd_equivalence_factors: list[float] = [2.0, 3.0]  # factors c in Q_d -> c Q_d; each above 0, 1 to 10 items" \
        in cell
    assert cell[0].endswith("; one of 'auto', 'literal'") and cell[-1].startswith('out_dir: str = "scratch"  # ')
    assert 'variants: list[str] = ["paper", "consistent"]  # model variants to run; 1 to 2 items; each one of ' \
           "'paper', 'consistent'" in cell


def test_names_in_a_cell_papermill_cannot_read(tmp_path):
    with pytest.raises(NotebookParameterError, match="cannot read its parameters cell"):
        parameter_names_in_cell(tmp_path / "missing.ipynb")
    assert parameter_names_in_cell(FIXTURES / "nb_ok_a.ipynb") == ["out_dir", "n_points", "scale", "label"]


# --------------------------------------------------------------------------- run all twice


def _kernel_globals(history, **names):
    """A notebook's globals as IPython has them: its input history ``In`` ('' first), the running cell last."""
    return {"In": [""] + list(history), "Out": {}, "get_ipython": lambda: None, **names}


@pytest.mark.parametrize("name", NAMES)
def test_validation_cell_twice_against_globals_with_later_names(name):
    """Run All, then Run All again: the second validation sees params, ctx, ... too."""
    code = _code_cells(name)
    parameters, validation = code[:2]
    namespace = {}
    exec(parameters, namespace)
    values = {k: v for k, v in namespace.items() if not k.startswith("__")}
    g = _kernel_globals([parameters, validation], **values)
    params = validate_parameters(g, name)
    g.update(params=params, ctx=object(), OUT={"root": Path("x")}, claims=[1], n_trails_like=3)
    g["In"] += code[2:] + [parameters, validation]
    assert validate_parameters(g, name) == params


def test_injected_and_hand_edited_unknown_names_are_still_errors():
    parameters = parameters_cell(notebook("04_case1").params)
    validation = "params = validate_parameters(globals(), '04_case1')"
    injected = '# Parameters\nn_trails = 5\nout_dir = "/tmp/x"\n'
    g = _kernel_globals([parameters, injected, validation], n_trails=5, n_trials=200, out_dir="/tmp/x")
    with pytest.raises(NotebookParameterError, match="unknown parameter 'n_trails' for notebook 04_case1"):
        validate_parameters(g, "04_case1")
    g = _kernel_globals(["OUT = 1", parameters + "\nn_trails = 5", validation], n_trails=5, OUT=1)
    with pytest.raises(NotebookParameterError, match="unknown parameter 'n_trails'"):
        validate_parameters(g, "04_case1")
    g = _kernel_globals([parameters, "# Parameters\nn_trials = -3\n", validation], n_trials=-3)
    with pytest.raises(NotebookParameterError, match="'n_trials'.*got -3"):
        validate_parameters(g, "04_case1")


def test_cells_run_out_of_order_check_the_fields():
    g = _kernel_globals(["x = compute()", "validate"], x=3, OUT={}, out_dir="/tmp/elsewhere")
    assert validate_parameters(g, "07_claims").out_dir == "/tmp/elsewhere"
    with pytest.raises(NotebookParameterError, match="unknown parameter 'OUT'"):  # a plain dict: every name
        validate_parameters({"OUT": {}, "out_dir": "x"}, "07_claims")


@pytest.mark.notebook
def test_notebook_run_all_twice_in_one_kernel(tmp_path):
    """Notebook 07's set-up cells (papermill-parameterised) and a later cell, run twice in one kernel."""
    from nbclient import NotebookClient
    from papermill.iorw import load_notebook_node
    from papermill.parameterize import parameterize_notebook

    source = nbformat.read(ROOT / notebook("07_claims").path, as_version=4)
    nb = nbformat.v4.new_notebook(metadata=source.metadata, cells=[
        *[c for c in source.cells if c.cell_type == "code"][:2], nbformat.v4.new_code_cell("OUT = {'x': params}")])
    nbformat.write(nb, tmp_path / "nb.ipynb")
    nb = parameterize_notebook(load_notebook_node(str(tmp_path / "nb.ipynb")), {"out_dir": str(tmp_path)})
    client = NotebookClient(nb, timeout=60, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}})
    with client.setup_kernel():
        for _ in range(2):
            for index, cell in enumerate(nb.cells):
                client.execute_cell(cell, index)  # raises CellExecutionError on failure
    assert "# Parameters" in nb.cells[1].source and "validate_parameters" in nb.cells[2].source
    assert not [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]


def test_fixture_models_and_rows():
    sys.path.insert(0, str(FIXTURES))
    try:
        from fixture_specs import FIXTURE_NOTEBOOKS, FixtureB, FixtureFail, FixtureOk
    finally:
        sys.path.remove(str(FIXTURES))
    assert [nb.name for nb in FIXTURE_NOTEBOOKS] == ["nb_ok_a", "nb_ok_b", "nb_fail"]
    assert all((ROOT / nb.path).is_file() for nb in FIXTURE_NOTEBOOKS)
    for nb in FIXTURE_NOTEBOOKS:
        assert set(parameter_names_in_cell(ROOT / nb.path)) <= set(nb.params.model_fields)
    ok = FixtureOk()
    assert (ok.n_points, ok.scale, ok.label, FixtureB().factor, FixtureFail().n) == (5, 1.0, "a", 2.0, 1)
    assert FIXTURE_NOTEBOOKS[0].quick == {"n_points": 3}
    for model, values in ((FixtureOk, {"n_points": 0}), (FixtureOk, {"scale": 11.0}), (FixtureB, {"factor": 0.0}),
                          (FixtureFail, {"n": True})):
        with pytest.raises(NotebookParameterError):
            validate_parameters(values, model)
