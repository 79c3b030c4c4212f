"""Tests for supercav.runner.nbparams: schemas, strict validation, helpers."""

import math
import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from supercav.runner import nbparams
from supercav.runner.nbparams import (
    NotebookParameterError,
    ParamSpec,
    check_overrides,
    in_range,
    notebook_parameter_names,
    one_of,
    path_exists,
    positive,
    register_spec,
    repo_root,
    validate_parameters,
)

FIXTURES = Path(__file__).parent / "fixtures"
SPEC = "t_case"


@pytest.fixture(autouse=True)
def case_spec():
    register_spec(
        SPEC,
        [
            ParamSpec("n_trials", int, 10, check=positive, doc="trials"),
            ParamSpec("gain", float, 0.5, check=in_range(0.0, 1.0)),
            ParamSpec("variant", str, "paper", check=one_of("paper", "consistent")),
            ParamSpec("plot", bool, True),
            ParamSpec("channels", list, [0, 1]),
        ],
    )
    yield
    nbparams.NOTEBOOK_SPECS.pop(SPEC, None)


def test_defaults_pass_and_out_dir_is_implicit():
    params = validate_parameters({}, SPEC)
    assert params.n_trials == 10 and params.gain == 0.5 and params.variant == "paper"
    assert params.plot is True and params.channels == [0, 1]
    assert params.out_dir == str(repo_root() / nbparams.SCRATCH_DIR)


def test_absolute_out_dir_is_kept(tmp_path):
    assert validate_parameters({"out_dir": str(tmp_path)}, SPEC).out_dir == str(tmp_path)


def test_unknown_name_is_listed_with_allowed_names():
    with pytest.raises(NotebookParameterError) as info:
        validate_parameters({"n_trails": 3}, SPEC)
    message = str(info.value)
    assert message.startswith(f"unknown parameter 'n_trails' for notebook {SPEC}; allowed: ")
    for name in ("channels", "gain", "n_trials", "out_dir", "plot", "variant"):
        assert name in message
    assert isinstance(info.value, ValueError)


def test_several_unknown_names():
    with pytest.raises(NotebookParameterError, match="unknown parameters 'a', 'b'"):
        validate_parameters({"b": 1, "a": 2}, SPEC)


def test_wrong_type_names_parameter_expected_type_and_value():
    with pytest.raises(NotebookParameterError) as info:
        validate_parameters({"n_trials": "abc"}, SPEC)
    assert str(info.value) == (
        f"parameter 'n_trials' for notebook {SPEC}: expected int, got str 'abc'"
    )


def test_out_of_range_names_range_and_value():
    with pytest.raises(NotebookParameterError) as info:
        validate_parameters({"gain": 1.5}, SPEC)
    assert "parameter 'gain'" in str(info.value)
    assert "expected a value in [0.0, 1.0], got 1.5" in str(info.value)


def test_all_problems_are_reported_together():
    with pytest.raises(NotebookParameterError) as info:
        validate_parameters({"n_trials": -1, "variant": "other"}, SPEC)
    message = str(info.value)
    assert "'n_trials'" in message and "expected a positive number, got -1" in message
    assert "'variant'" in message and "expected one of 'paper', 'consistent'" in message


def test_bool_is_not_an_int_and_int_is_not_a_bool():
    with pytest.raises(NotebookParameterError, match="expected int, got bool True"):
        validate_parameters({"n_trials": True}, SPEC)
    with pytest.raises(NotebookParameterError, match="expected bool, got int 1"):
        validate_parameters({"plot": 1}, SPEC)
    with pytest.raises(NotebookParameterError, match=r"expected float \(or int\), got bool"):
        validate_parameters({"gain": False}, SPEC)


def test_int_accepted_for_float_and_tuple_for_list():
    params = validate_parameters({"gain": 1, "channels": (2, 3)}, SPEC)
    assert params.gain == 1.0 and isinstance(params.gain, float)
    assert params.channels == [2, 3]


def test_namespace_noise_is_ignored():
    namespace = {
        "os": os,
        "validate_parameters": validate_parameters,
        "Path": Path,
        "In": [""],
        "Out": {},
        "get_ipython": lambda: None,
        "exit": None,
        "quit": None,
        "open": open,
        "print": print,
        "_": 1,
        "_i1": "x = 1",
        "__name__": "__main__",
        "n_trials": 4,
    }
    assert validate_parameters(namespace, SPEC).n_trials == 4


def test_unknown_spec_name():
    with pytest.raises(NotebookParameterError, match="no parameter spec registered for notebook 'nope'"):
        validate_parameters({}, "nope")


def test_check_overrides_returns_only_given_names_converted():
    assert check_overrides(SPEC, {"gain": 1}) == {"gain": 1.0}
    with pytest.raises(NotebookParameterError, match="unknown parameter 'n_trails'"):
        check_overrides(SPEC, {"n_trails": 3})
    with pytest.raises(NotebookParameterError, match="'n_trials'.*got 0"):
        check_overrides(SPEC, {"n_trials": 0})


def test_register_spec_rejects_bad_schemas():
    with pytest.raises(ValueError, match="duplicate parameter names"):
        register_spec("bad", [ParamSpec("a", int, 1), ParamSpec("a", int, 2)])
    with pytest.raises(ValueError, match="'out_dir' must have type str"):
        register_spec("bad", [ParamSpec("out_dir", int, 1)])
    with pytest.raises(ValueError, match="ParamSpec 'a': default expected int, got str"):
        ParamSpec("a", int, "1")
    with pytest.raises(ValueError, match="type must be one of"):
        ParamSpec("a", dict, {})
    assert "bad" not in nbparams.NOTEBOOK_SPECS


def test_path_exists_is_relative_to_repo_root():
    assert path_exists("supercav/runner/nbparams.py") is None
    assert "not found" in path_exists("no/such/file.toml")


def test_in_range_rejects_inverted_bounds():
    with pytest.raises(ValueError, match="exceeds upper bound"):
        in_range(2, 1)


def test_notebook_parameter_names_reads_the_parameters_cell(tmp_path):
    assert notebook_parameter_names(FIXTURES / "nb_ok_a.ipynb") == [
        "out_dir",
        "n_points",
        "scale",
        "label",
    ]
    bad = tmp_path / "bad.ipynb"
    bad.write_text(
        '{"cells": [{"cell_type": "code", "metadata": {"tags": ["parameters"]},'
        ' "source": "import os\\nx = 1"}]}'
    )
    with pytest.raises(NotebookParameterError, match="line 1: expected only assignments"):
        notebook_parameter_names(bad)
    bad.write_text('{"cells": []}')
    with pytest.raises(NotebookParameterError, match="no code cell tagged 'parameters'"):
        notebook_parameter_names(bad)


@given(st.integers(min_value=1))
def test_any_positive_int_passes(n):
    assert validate_parameters({"n_trials": n}, SPEC).n_trials == n


@given(st.floats(allow_nan=False, min_value=0.0, max_value=1.0))
def test_any_float_in_range_passes(x):
    assert math.isclose(validate_parameters({"gain": x}, SPEC).gain, x)


@given(st.booleans())
def test_bools_never_pass_as_int(b):
    with pytest.raises(NotebookParameterError):
        validate_parameters({"n_trials": b}, SPEC)


def test_validation_errors_show_as_one_line_in_a_notebook():
    # IPython calls _render_traceback_ instead of printing a traceback through the checks
    from supercav.runner.limits import LimitError
    from supercav.vehicle.params import ParameterError
    for cls in (NotebookParameterError, LimitError, ParameterError):
        assert cls("parameter 'x': expected int, got str 'a'")._render_traceback_() == [
            f"{cls.__name__}: parameter 'x': expected int, got str 'a'"]


def test_a_list_given_as_a_string_gets_the_papermill_hint():
    with pytest.raises(NotebookParameterError, match=r"-y 'variants: \[\.\.\.\]', not -p"):
        validate_parameters({"variants": "paper"}, "04_case1", defined=["variants"])
