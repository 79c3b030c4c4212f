"""Notebook parameter schemas and strict validation.

Every notebook of the reproduction starts with a code cell tagged
``parameters`` that contains only parameter assignments (papermill injects an
``injected-parameters`` cell right after it), followed by a cell that does::

    from supercav.runner.nbparams import validate_parameters
    params = validate_parameters(globals(), "04_case1")

Call it before defining any other variable: every non-module, non-callable
name in the namespace must be a parameter of the spec.

Papermill only *warns* about parameters the notebook does not declare; here an
unknown name (for example a misspelt ``n_trails``) is an error, and so is a
value of the wrong type or outside its allowed range.

Schemas are lists of :class:`ParamSpec` kept in :data:`NOTEBOOK_SPECS` and
filled by :func:`register_spec` (normally from ``supercav.runner.registry``, which is
imported on demand when a spec is looked up and not yet registered, so a
notebook kernel finds the specs without importing anything itself).

Every spec implicitly accepts ``out_dir`` (:data:`OUT_DIR_SPEC`): the output
root under which a notebook writes ``tables/``, ``figures/`` and ``data/``.
A relative ``out_dir`` is resolved against the repository root. Its default is
the git-ignored :data:`SCRATCH_DIR`, so that a notebook run by hand never
changes the committed ``reports/``; ``python -m supercav reproduce`` passes
``reports`` (or its ``--out``) explicitly.
"""

from __future__ import annotations

import ast
import builtins
import functools
import importlib
import json
import math
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Callable, Iterable, Mapping, Sequence

from pydantic_core import PydanticCustomError

from supercav.validation import (NON_FINITE, BeforeValidator, Bound, Number, OneLineError,
                                 ValidationError, adapter, errors, is_finite, model)

from supercav.paths import ROOT_ENV, RepositoryNotFoundError, is_repository_root, repo_root

__all__ = [
    "ALLOWED_TYPES",
    "NOTEBOOK_SPECS",
    "OUT_DIR_SPEC",
    "REGISTRY_MODULE",
    "NotebookParameterError",
    "ParamSpec",
    "ROOT_ENV",
    "RepositoryNotFoundError",
    "SCRATCH_DIR",
    "check_overrides",
    "get_spec",
    "in_range",
    "is_repository_root",
    "load_registry",
    "notebook_parameter_names",
    "notebook_parameter_values",
    "one_of",
    "parameter_cell_names",
    "path_exists",
    "positive",
    "register_spec",
    "render_parameters_cell",
    "repo_root",
    "validate_parameters",
]

#: Parameter types a :class:`ParamSpec` may declare.
ALLOWED_TYPES: tuple[type, ...] = (int, float, str, bool, list)

#: Module imported on demand to register the real notebooks' specs.
REGISTRY_MODULE = "supercav.runner.registry"

#: Names an IPython kernel puts into a notebook's globals.
_IPYTHON_NAMES = frozenset({"In", "Out", "get_ipython", "exit", "quit", "open"})

Check = Callable[[Any], "str | None"]


#: Item types a ``list`` parameter may declare.
_ITEM_TYPES: tuple[type, ...] = (int, float, str, bool)
#: The pydantic types of the parameter types (strict: no bool for an int, an int for a float).
_TYPES = {bool: bool, int: int, float: Number, str: str}


def _finite_list(value: Any) -> Any:
    """A tuple is accepted for a list; a non-finite number anywhere in it is refused first."""
    if isinstance(value, tuple):
        value = list(value)
    if isinstance(value, list) and not is_finite(value):
        raise PydanticCustomError(NON_FINITE, "Input should be a finite number")
    return value


def _numbers(value: list) -> list:
    return [v for v in value if isinstance(v, (int, float)) and not isinstance(v, bool)]


def _stages(spec: "ParamSpec") -> list[tuple[str, Any]]:
    """The pydantic checks of a parameter, in the order their problems are reported.

    ``type`` (the type, finiteness and the items' type), ``length`` (a list's), ``bounds``
    (``low``/``high`` of the value or of every number of a list).
    """
    bounds = Bound(ge=spec.low, le=spec.high)
    if spec.type is not list:
        stages = [("type", _TYPES[spec.type])]
        if spec.type in (int, float) and (spec.low is not None or spec.high is not None):
            stages.append(("bounds", Annotated[_TYPES[spec.type], bounds]))
        return [(name, adapter(t)) for name, t in stages]
    item = _TYPES.get(spec.items, Any)
    stages = [("type", Annotated[list[item], BeforeValidator(_finite_list)])]
    if spec.min_len is not None or spec.max_len is not None:
        stages.append(("length", Annotated[list, BeforeValidator(list),
                                           Bound(min_length=spec.min_len, max_length=spec.max_len)]))
    if spec.low is not None or spec.high is not None:
        stages.append(("bounds", Annotated[list[Annotated[Number, bounds]],
                                           BeforeValidator(_numbers)]))
    return [(name, adapter(t)) for name, t in stages]


def _problem(spec: "ParamSpec", value: Any) -> tuple[str, str] | None:
    """``(stage, what was expected)`` for a value that ``spec`` refuses (its check aside), or None."""
    for stage, check in spec.stages:
        try:
            check.validate_python(value)
            continue
        except ValidationError as exc:
            issue = min(errors(exc), key=lambda i: i.loc)
        if stage == "bounds":
            low, high = spec.low, spec.high
            what = "list items" if spec.type is list else "a value"
            if low is not None and high is not None:
                return stage, f"expected {what} in [{low}, {high}]"
            return stage, f"expected {what} >= {low}" if low is not None else f"expected {what} <= {high}"
        if stage == "length":
            if issue.type == "too_short":
                return stage, f"expected at least {spec.min_len} item(s), got {len(value)}"
            return stage, f"expected at most {spec.max_len} items, got {len(value)}"
        if issue.type == NON_FINITE:
            return stage, f"expected finite numbers (no nan or inf), got {value!r}"
        if issue.loc:  # an item of a list
            wanted = {float: "a finite float (or int)", int: "an int", bool: "a bool",
                      str: "a str"}[spec.items]
            return "items", (f"expected every item to be {wanted} (item {issue.loc[0]} is "
                             f"{type(issue.input).__name__} {issue.input!r})")
        wanted = "float (or int)" if spec.type is float else spec.type.__name__
        return stage, f"expected {wanted}, got {type(value).__name__} {value!r}"
    return None


class NotebookParameterError(OneLineError):
    """A notebook parameter is unknown, of the wrong type or out of range.

    In a notebook, IPython shows it as its one message line instead of a traceback through
    the validation code (:meth:`_render_traceback_`), so papermill's error ends in that line.
    """


@dataclass(frozen=True)
class ParamSpec:
    """Schema of one notebook parameter.

    Parameters
    ----------
    name : str
        Parameter name, a valid Python identifier.
    type : type
        One of ``int``, ``float``, ``str``, ``bool``, ``list``. ``float``
        parameters also accept ints (converted to float); ``int`` parameters
        do not accept bools.
    default : object
        Value used when the notebook namespace does not define the name.
    check : callable, optional
        ``check(value) -> str | None``; returns a description of what was
        expected (for example ``"expected a positive number"``) when the value
        is not acceptable, ``None`` when it is.
    doc : str
        One-line description (the help text papermill shows; no ``=`` or
        ``#``, which papermill's parameter parser cannot read in a comment).
    low, high : int or float, optional
        Inclusive bounds of the value, or of every item of a ``list``
        parameter. Checked before ``check``; shown in :meth:`help_text`.
    items : type, optional
        Type of every item of a ``list`` parameter (``int``, ``float``,
        ``str`` or ``bool``); shown in the annotation (``list[int]``).
    min_len, max_len : int, optional
        Inclusive bounds of the length of a ``list`` parameter.

    Notes
    -----
    The notebook's ``parameters`` cell repeats the default, the type and the
    help as ``name: type = default  # help`` (:func:`render_parameters_cell`
    writes it), so that ``papermill --help-notebook`` can show them;
    ``tests/test_notebook_parameters.py`` checks that the two agree.
    """

    name: str
    type: type
    default: Any
    check: Check | None = None
    doc: str = ""
    low: int | float | None = None
    high: int | float | None = None
    items: type | None = None
    min_len: int | None = None
    max_len: int | None = None

    @property
    def annotation(self) -> str:
        """Type annotation of the parameters cell, e.g. ``int`` or ``list[float]``."""
        if self.type is list and self.items is not None:
            return f"list[{self.items.__name__}]"
        return self.type.__name__

    @property
    def bounds_text(self) -> str:
        """The bounds in words (``"in [1, 100000]"``, ``"each at least 0, non-empty"``), or ``""``.

        Words, not ``>=``: papermill's parser skips a parameter line with a second ``=``.
        """
        parts = []
        if self.low is not None and self.high is not None:
            parts.append(f"in [{self.low}, {self.high}]")
        elif self.low is not None:
            parts.append(f"at least {self.low}")
        elif self.high is not None:
            parts.append(f"at most {self.high}")
        if self.type is list and parts:
            parts[0] = f"each {parts[0]}"
        if self.min_len is not None and self.max_len is not None:
            parts.append(f"{self.min_len} to {self.max_len} items")
        elif self.min_len == 1:
            parts.append("non-empty")
        elif self.min_len is not None:
            parts.append(f"at least {self.min_len} items")
        elif self.max_len is not None:
            parts.append(f"at most {self.max_len} items")
        return ", ".join(parts)

    def help_text(self) -> str:
        """One line of help: ``doc``, the bounds and what ``check`` accepts (its ``help``)."""
        check_help = getattr(self.check, "help", "")
        return "; ".join(part for part in (self.doc, self.bounds_text, check_help) if part)

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise ValueError(f"ParamSpec name must be a Python identifier, got {self.name!r}")
        if self.type not in ALLOWED_TYPES:
            allowed = ", ".join(t.__name__ for t in ALLOWED_TYPES)
            raise ValueError(
                f"ParamSpec {self.name!r}: type must be one of {allowed}, got {self.type!r}"
            )
        if self.check is not None and not callable(self.check):
            raise ValueError(f"ParamSpec {self.name!r}: check must be callable, got {self.check!r}")
        if not isinstance(self.doc, str) or any(c in self.doc for c in "=#\n"):
            raise ValueError(
                f"ParamSpec {self.name!r}: doc must be one line without '=' or '#' (papermill "
                f"reads it from a comment of the parameters cell), got {self.doc!r}"
            )
        if self.items is not None and (self.type is not list or self.items not in _ITEM_TYPES):
            raise ValueError(
                f"ParamSpec {self.name!r}: items must be one of int, float, str, bool and "
                f"only for a list parameter, got items={self.items!r} for type {self.type.__name__}"
            )
        for bound in ("low", "high"):
            value = getattr(self, bound)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value)):
                raise ValueError(f"ParamSpec {self.name!r}: {bound} must be a finite number, got {value!r}")
        if self.low is not None and self.high is not None and self.low > self.high:
            raise ValueError(f"ParamSpec {self.name!r}: low {self.low!r} exceeds high {self.high!r}")
        for bound in ("min_len", "max_len"):
            value = getattr(self, bound)
            if value is not None and (self.type is not list or not isinstance(value, int)
                                      or isinstance(value, bool) or value < 0):
                raise ValueError(
                    f"ParamSpec {self.name!r}: {bound} must be an integer >= 0, for a list parameter"
                )
        if self.min_len is not None and self.max_len is not None and self.min_len > self.max_len:
            raise ValueError(f"ParamSpec {self.name!r}: min_len exceeds max_len")
        problem = _problem(self, self.default)
        if problem is not None:
            raise ValueError(f"ParamSpec {self.name!r}: default {problem[1]}")

    @functools.cached_property
    def stages(self) -> list[tuple[str, Any]]:
        """The pydantic checks of the value (:func:`_stages`)."""
        return _stages(self)


#: Default output root of a notebook run by hand (git-ignored), relative to the repository root.
#: Only ``python -m supercav reproduce`` (or an explicit ``out_dir``) writes ``reports/``.
SCRATCH_DIR = "scratch"

#: The implicit standard parameter of every spec.
OUT_DIR_SPEC = ParamSpec(
    "out_dir",
    str,
    SCRATCH_DIR,
    doc="output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)",
)

#: Registered schemas, keyed by spec name (usually the notebook name).
NOTEBOOK_SPECS: dict[str, list[ParamSpec]] = {}


# --------------------------------------------------------------------------- helpers


#: Environment variable naming the repository root (see :func:`repo_root`).
def positive(value: Any) -> str | None:
    """Check that a number is strictly positive.

    Parameters
    ----------
    value : int or float
        Value to check.

    Returns
    -------
    str or None
        ``"expected a positive number"`` if ``value <= 0``, else ``None``.
    """
    return None if value > 0 else "expected a positive number"


def in_range(lo: float, hi: float) -> Check:
    """Make a check accepting numbers in the closed interval ``[lo, hi]``.

    Parameters
    ----------
    lo, hi : float
        Inclusive bounds, ``lo <= hi``.

    Returns
    -------
    callable
        The check.
    """
    if lo > hi:
        raise ValueError(f"in_range: lower bound {lo!r} exceeds upper bound {hi!r}")

    def check(value: Any) -> str | None:
        return None if lo <= value <= hi else f"expected a value in [{lo}, {hi}]"

    check.help = f"in [{lo}, {hi}]"
    return check


def one_of(*values: Any) -> Check:
    """Make a check accepting only the given values.

    Parameters
    ----------
    *values
        The allowed values.

    Returns
    -------
    callable
        The check.
    """
    if not values:
        raise ValueError("one_of: give at least one allowed value")
    allowed = ", ".join(repr(v) for v in values)

    def check(value: Any) -> str | None:
        return None if value in values else f"expected one of {allowed}"

    check.help = f"one of {allowed}"
    return check


def path_exists(value: str) -> str | None:
    """Check that a path (relative paths: to the repository root) exists.

    Parameters
    ----------
    value : str
        Path to check.

    Returns
    -------
    str or None
        A description of the expectation if the path does not exist.
    """
    path = Path(value)
    if not path.is_absolute():
        path = repo_root() / path
    if path.exists():
        return None
    return f"expected an existing path (relative to the repository root; {path} not found)"


# --------------------------------------------------------------------------- registry


def load_registry(module: str = REGISTRY_MODULE) -> bool:
    """Import the module that registers the real notebooks, if it exists.

    Parameters
    ----------
    module : str
        Dotted module name.

    Returns
    -------
    bool
        ``True`` if the module was imported, ``False`` if it does not exist.
        Errors raised while importing an existing module propagate.
    """
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        return False
    return True


def register_spec(name: str, specs: Iterable[ParamSpec]) -> list[ParamSpec]:
    """Register the parameter schema of a notebook.

    ``out_dir`` is added (as :data:`OUT_DIR_SPEC`) unless the schema declares
    it itself, in which case it must be a ``str``. Registering a name again
    replaces the earlier schema.

    Parameters
    ----------
    name : str
        Spec name used in ``validate_parameters(globals(), name)``.
    specs : iterable of ParamSpec
        The parameters.

    Returns
    -------
    list of ParamSpec
        The registered schema, including ``out_dir``.
    """
    specs = list(specs)
    for spec in specs:
        if not isinstance(spec, ParamSpec):
            raise TypeError(f"register_spec({name!r}): expected ParamSpec items, got {spec!r}")
    names = [spec.name for spec in specs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"register_spec({name!r}): duplicate parameter names {duplicates}")
    declared = {spec.name: spec for spec in specs}
    if "out_dir" in declared and declared["out_dir"].type is not str:
        raise ValueError(f"register_spec({name!r}): parameter 'out_dir' must have type str")
    if "out_dir" not in declared:
        specs.append(OUT_DIR_SPEC)
    NOTEBOOK_SPECS[name] = specs
    return specs


def get_spec(spec_name: str) -> list[ParamSpec]:
    """Return a registered schema, importing ``supercav.runner.registry`` if needed.

    Parameters
    ----------
    spec_name : str
        The spec name.

    Returns
    -------
    list of ParamSpec

    Raises
    ------
    NotebookParameterError
        If no schema of that name is registered.
    """
    if spec_name not in NOTEBOOK_SPECS:
        load_registry()
    if spec_name not in NOTEBOOK_SPECS:
        known = ", ".join(sorted(NOTEBOOK_SPECS)) or "(none registered)"
        raise NotebookParameterError(
            f"no parameter spec registered for notebook {spec_name!r}; registered: {known}"
        )
    return NOTEBOOK_SPECS[spec_name]


# --------------------------------------------------------------------------- validation


def _coerce(expected: type, value: Any) -> Any:
    """Convert an accepted value to the canonical form of its parameter type."""
    if expected is float:
        return float(value)
    if expected is list:
        return list(value)
    return value


def _value_problem(spec: ParamSpec, value: Any) -> str | None:
    """Return the type or check problem of ``value`` for ``spec``, or None."""
    problem = _problem(spec, value)
    if problem is not None and problem[0] == "type" and spec.type is list and isinstance(value, str):
        # papermill's -p passes a list as a string; lists go through -y as YAML
        return f"{problem[1]}; pass a list with papermill's -y, e.g. -y '{spec.name}: [...]', not -p"
    if problem is not None:
        return problem[1] if problem[0] == "type" else f"{problem[1]}, got {value!r}"
    if spec.check is not None:
        try:
            expectation = spec.check(_coerce(spec.type, value))
        except Exception as exc:  # a check that cannot handle the value: still a bad value
            expectation = f"a value its check accepts (the check raised {type(exc).__name__}: {exc})"
        if expectation:
            return f"{expectation}, got {value!r}"
    return None


def _is_parameter_like(name: str, value: Any) -> bool:
    """Whether a namespace entry could be a notebook parameter (and must be known)."""
    if name.startswith("_") or name in _IPYTHON_NAMES:
        return False
    if isinstance(value, types.ModuleType) or callable(value):
        return False
    if hasattr(builtins, name) and getattr(builtins, name) is value:
        return False
    return True


def _finalise(values: dict[str, Any]) -> dict[str, Any]:
    """Resolve a relative ``out_dir`` against the repository root."""
    out_dir = Path(values["out_dir"])
    if not out_dir.is_absolute():
        values["out_dir"] = str(repo_root() / out_dir)
    return values


def _validate(spec_name: str, given: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``given`` against a schema; return all values, defaults filled in."""
    specs = get_spec(spec_name)
    by_name = {spec.name: spec for spec in specs}
    allowed = ", ".join(sorted(by_name))
    try:  # the names (unknown ones refused); the values are _problem's
        model(spec_name, {spec.name: (Any, spec.default) for spec in specs}).model_validate(given)
        unknown = []
    except ValidationError as exc:
        unknown = sorted(issue.loc[0] for issue in errors(exc) if issue.extra)
    if unknown:
        noun = "parameter" if len(unknown) == 1 else "parameters"
        names = ", ".join(repr(n) for n in unknown)
        raise NotebookParameterError(
            f"unknown {noun} {names} for notebook {spec_name}; allowed: {allowed}"
        )
    problems = []
    values: dict[str, Any] = {}
    for spec in specs:
        value = given.get(spec.name, spec.default)
        problem = _value_problem(spec, value)
        if problem is not None:
            problems.append(f"parameter {spec.name!r} for notebook {spec_name}: {problem}")
        else:
            values[spec.name] = _coerce(spec.type, value)
    if problems:
        raise NotebookParameterError("; ".join(problems))
    return _finalise(values)


#: First line of the cell papermill injects after the ``parameters`` cell.
PAPERMILL_INJECTED_HEADER = "# Parameters"


def _assigned_names(source: str) -> list[str] | None:
    """Names assigned by a cell made only of ``name = value`` statements, else None."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return None
    names: list[str] = []
    for node in tree.body:
        if isinstance(node, ast.Assign) and all(isinstance(t, ast.Name) for t in node.targets):
            names.extend(t.id for t in node.targets)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.append(node.target.id)
        else:
            return None
    return names or None


def _is_injected_cell(source: str) -> bool:
    lines = [line.strip() for line in source.splitlines() if line.strip()]
    return bool(lines) and lines[0] == PAPERMILL_INJECTED_HEADER


def parameter_cell_names(history: Sequence[str], spec_names: Iterable[str]) -> list[str] | None:
    """Names defined by the parameters cell and papermill's injected cell, from a kernel's history.

    ``history`` is IPython's input history (``In``): its last entry is the
    running (validation) cell. Walking back from the cell before it, an
    injected cell (first line ``# Parameters``) is taken, then a cell made
    only of assignments that assigns at least one name of the spec (the
    ``parameters`` cell, possibly edited by hand).

    Parameters
    ----------
    history : sequence of str
        Cell sources in execution order, the running cell last.
    spec_names : iterable of str
        Names of the spec's parameters.

    Returns
    -------
    list of str or None
        The names, in order; ``None`` if neither cell is found just before
        the running one (then only the spec's names are checked).
    """
    spec_names = set(spec_names)
    names: list[str] = []
    found = False
    index = len(history) - 2
    if index >= 0 and isinstance(history[index], str) and _is_injected_cell(history[index]):
        names.extend(_assigned_names(history[index]) or [])
        found = True
        index -= 1
    if index >= 0 and isinstance(history[index], str):
        assigned = _assigned_names(history[index])
        if assigned and spec_names.intersection(assigned):
            names = assigned + names
            found = True
    return list(dict.fromkeys(names)) if found else None


def validate_parameters(
    namespace: Mapping[str, Any], spec_name: str, *, defined: Iterable[str] | None = None
) -> types.SimpleNamespace:
    """Validate a notebook's parameters as found in its namespace.

    Only the names that the ``parameters`` cell and papermill's injected cell
    define are checked, so that running the whole notebook again in the same
    kernel (where later cells have defined ``params``, ``OUT``, ...) works.
    Those names are, in order of preference:

    1. ``defined``, if given;
    2. in an IPython kernel (the namespace holds its input history ``In``),
       the names assigned by the injected cell and the parameters cell just
       before the running cell (:func:`parameter_cell_names`); if neither is
       found there (cells run out of order), the spec's names;
    3. otherwise (a plain dict, or the ``.py`` source run as a script, where
       the validation cell runs right after the parameters cell) every
       parameter-like name of the namespace: names starting with ``_``,
       modules, callables (functions, classes), builtins and IPython's
       ``In``/``Out``/``get_ipython``/``exit``/``quit``/``open`` are ignored.

    A checked name that the spec does not declare is an error.

    Parameters
    ----------
    namespace : mapping
        Usually ``globals()`` of the notebook, right after the parameters
        cells.
    spec_name : str
        Registered spec name.
    defined : iterable of str, optional
        The names to check (see above).

    Returns
    -------
    types.SimpleNamespace
        Every parameter of the spec: the namespace's value or the default,
        ints converted to float for float parameters, tuples to lists, and
        ``out_dir`` made absolute.

    Raises
    ------
    NotebookParameterError
        Naming the unknown parameters (and the allowed ones), or the
        parameter, the expected type or range and the value received.

    Examples
    --------
    >>> register_spec("doc_example", [ParamSpec("n_trials", int, 10, doc="trials", low=1)])
    [...]
    >>> ns = {"n_trials": 5, "OUT": {}, "In": ["n_trials: int = 5", "validate(...)"]}
    >>> validate_parameters(ns, "doc_example").n_trials
    5
    """
    spec_names = [spec.name for spec in get_spec(spec_name)]
    if defined is None:
        history = namespace.get("In")
        if isinstance(history, list) and history and "get_ipython" in namespace:
            defined = parameter_cell_names(history, spec_names)
            if defined is None:
                defined = spec_names
        else:
            defined = [k for k, v in namespace.items() if _is_parameter_like(k, v)]
    given = {name: namespace[name] for name in defined if name in namespace}
    values = _validate(spec_name, given)
    _check_limits(spec_name, values)
    return types.SimpleNamespace(**values)


def _check_limits(spec_name: str, values: Mapping[str, Any]) -> None:
    """Scenario overrides and cost bounds of :mod:`supercav.runner.limits` (the runner's checks)."""
    from supercav.runner.limits import LimitError, check_limits

    try:
        check_limits(spec_name, values, repo_root())
    except LimitError as exc:
        raise NotebookParameterError(str(exc)) from exc


def render_parameters_cell(spec_name: str) -> str:
    """Source of the ``parameters`` cell for a registered spec.

    One line per parameter, ``name: type = default  # help``: the form
    papermill's ``--help-notebook`` reads (type, default and help).

    Parameters
    ----------
    spec_name : str
        Registered spec name.

    Returns
    -------
    str
        The cell source (no trailing newline).

    Examples
    --------
    >>> register_spec("doc_cell", [ParamSpec("n_trials", int, 200, doc="trials per run", low=1)])
    [...]
    >>> print(render_parameters_cell("doc_cell"))
    n_trials: int = 200  # trials per run; at least 1
    out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)
    """
    lines = []
    for spec in get_spec(spec_name):
        lines.append(f"{spec.name}: {spec.annotation} = {_literal(spec.default)}  # {spec.help_text()}")
    return "\n".join(lines)


def _literal(value: Any) -> str:
    """Python literal of a parameter value, strings in double quotes."""
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    return repr(value)


def check_overrides(spec_name: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Check parameter overrides before a notebook is executed.

    Parameters
    ----------
    spec_name : str
        Registered spec name.
    overrides : mapping
        Parameters that will be injected into the notebook.

    Returns
    -------
    dict
        The overrides, converted like :func:`validate_parameters` does (only
        the names given, not the defaults).

    Raises
    ------
    NotebookParameterError
        As :func:`validate_parameters`.
    """
    values = _validate(spec_name, dict(overrides))
    return {name: values[name] for name in overrides}


# --------------------------------------------------------------------------- notebook files


def _read_notebook(path: Path) -> dict:
    """Parse an ``.ipynb`` file; NotebookParameterError if it is not a readable notebook."""
    try:
        nb = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise NotebookParameterError(f"{path}: not a readable notebook ({exc})") from exc
    if not isinstance(nb, dict) or not isinstance(nb.get("cells", []), list):
        raise NotebookParameterError(f"{path}: not a notebook (no list of cells)")
    return nb


def _parameters_cell_source(nb: Mapping[str, Any], path: Path) -> str:
    """Return the source of the first code cell tagged ``parameters``."""
    for cell in nb.get("cells", []):
        if not isinstance(cell, dict) or not isinstance(cell.get("metadata", {}), dict):
            continue
        if cell.get("cell_type") == "code" and "parameters" in (
            cell.get("metadata", {}).get("tags") or []
        ):
            source = cell.get("source", "")
            return "".join(source) if isinstance(source, list) else source
    raise NotebookParameterError(f"{path}: no code cell tagged 'parameters'")


def _inspect(path: Path) -> dict[str, dict]:
    """The parameters cell of a notebook, read by :func:`papermill.inspect_notebook`.

    The cell must hold only ``name = value`` assignments (comments and blank lines allowed),
    one per line and without a second ``=`` (papermill's parser skips such lines, and anything
    else, silently): that form is checked here.
    """
    nb = _read_notebook(path)
    source = _parameters_cell_source(nb, path)
    try:
        tree = ast.parse(source)
    except SyntaxError as exc:
        raise NotebookParameterError(f"{path}: parameters cell is not valid Python: {exc}") from exc
    lines: dict[str, int] = {}
    for node in tree.body:
        if not isinstance(node, (ast.Assign, ast.AnnAssign)):
            raise NotebookParameterError(
                f"{path}: parameters cell line {node.lineno}: expected only assignments"
            )
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        if not all(isinstance(t, ast.Name) for t in targets):
            raise NotebookParameterError(
                f"{path}: parameters cell line {node.lineno}: expected 'name = value'"
            )
        lines.update((t.id, node.lineno) for t in targets if t.id not in lines)
    import nbformat
    import papermill
    from papermill.translators import PythonTranslator

    try:
        found = papermill.inspect_notebook(path)
    except ValueError:  # no kernel name or language in the metadata: papermill's Python parser
        cell = nbformat.from_dict({"cell_type": "code", "source": source, "metadata": {}})
        found = {p.name: p._asdict() for p in PythonTranslator.inspect(cell)}
    unread = [name for name in lines if name not in found]
    if unread:
        raise NotebookParameterError(
            f"{path}: parameters cell line {lines[unread[0]]}: papermill cannot read the "
            f"assignment of {unread[0]!r} (expected one 'name = value' per line, no other '=')"
        )
    return found


def notebook_parameter_names(path: str | Path) -> list[str]:
    """List the names assigned in a notebook's ``parameters`` cell.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.ipynb`` file.

    Returns
    -------
    list of str
        Assigned names, in order of first assignment (as :func:`papermill.inspect_notebook`
        reads them).

    Raises
    ------
    NotebookParameterError
        If the notebook has no ``parameters`` cell or the cell contains
        anything other than assignments (comments and blank lines allowed).
    """
    return list(_inspect(Path(path)))


def notebook_parameter_values(path: str | Path) -> dict[str, Any]:
    """Values assigned in a notebook's ``parameters`` cell, where they are literals.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.ipynb`` file.

    Returns
    -------
    dict
        ``name -> value`` for every assignment whose right-hand side (the default
        :func:`papermill.inspect_notebook` reads) is a Python literal
        (:func:`ast.literal_eval`); the last assignment wins. Other assignments are left out.

    Raises
    ------
    NotebookParameterError
        As :func:`notebook_parameter_names`.
    """
    values: dict[str, Any] = {}
    for name, parameter in _inspect(Path(path)).items():
        try:
            values[name] = ast.literal_eval(parameter["default"])
        except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
            continue
    return values
