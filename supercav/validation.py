"""The one validation layer: pydantic v2 models for the repository's input files and parameters.

The vehicle and scenario files (:mod:`supercav.vehicle.params`), the sweep files
(:mod:`supercav.runner.sweep`) and the notebook parameters (:mod:`supercav.studies.notebook_params`) are
each validated by a pydantic model built from their declarations (``params.Field``,
``sweep_tasks.SweepParam``, the notebooks' models in ``studies.notebook_params``)
with :data:`STRICT`: unknown keys forbidden, strict types (no ``"1"`` for 1, no ``True`` for 1,
an int accepted for a float and converted), no NaN or infinity, ``Field`` bounds and ``Literal``
choices. The conditions pydantic does not know (physical ranges with their reasons, a sign, a
non-empty string) are :class:`Check` objects of one vocabulary here (:func:`interval`,
:func:`integer_in`, :func:`plausible`, :func:`one_of`, :data:`positive`, ...), run by
:func:`checked` as after-validators; ``Check.type()`` makes one an ``Annotated`` type whose
description is its reason (:data:`PositiveNumber`, :data:`Fraction`, :data:`Text`). Units and
sources, cross-field checks and derived-value consistency stay with the modules.

Pydantic reports every problem of a document; the repository reports one, the first in the
file (:func:`file_order`), in one line naming the file, the key, what was expected and what was
got. :func:`errors` turns a :class:`pydantic.ValidationError` into plain :class:`Issue` records;
:func:`one_line` words the line for every input (``KEY: expected X, got Y``, the type named for a
wrong type; ``KEY: unknown key; expected the keys: ...``), and :func:`problem` does all of it for
a file: the first issue, its place ``FILE [section].key`` (:func:`place`) and the keys of its table
(:func:`keys_at`). The inline entry ``{ value, unit, source, note }`` of the vehicle, scenario and
plant files is :func:`entry`, a section :func:`table`; what each key expects is its annotated type's
text (a :class:`Check`, a ``Literal`` unit, :data:`SOURCE`), so the files' modules format nothing.

Every input file is read through :func:`read_regular_file` (a regular file, opened without
blocking, at most a size bound: a FIFO, a device such as ``/dev/zero``, a folder or a socket is
refused before a byte is read) and TOML or JSON through :func:`load_toml` and :func:`load_json`,
whose nesting is bounded (:data:`MAX_NESTING`) before the parser recurses.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from dataclasses import dataclass
from typing import Annotated, Any, Callable, Literal, get_args, get_origin

from pydantic import (AfterValidator, BeforeValidator, ConfigDict, TypeAdapter, ValidationError,
                      create_model)
from pydantic import Field as Bound
from pydantic_core import PydanticCustomError

__all__ = ["STRICT", "Issue", "OneLineError", "Number", "checked", "errors", "model", "adapter", "Check",
           "interval", "greater_than", "at_least", "less_than", "non_zero", "one_of", "non_empty", "distinct",
           "each", "expected", "got", "one_line", "plausible", "integer_in", "positive", "non_negative",
           "PositiveNumber", "Fraction", "Text", "SOURCE", "table", "entry", "file_order", "keys_at", "place",
           "problem",
           "ValidationError", "Bound", "NON_FINITE", "CHECK", "InputFileError", "MAX_INPUT_BYTES",
           "MAX_NESTING", "file_kind", "read_regular_file", "load_toml", "load_json", "nesting_depth", "text_nesting"]

class OneLineError(ValueError):
    """Bad input whose message names the file, key or parameter: shown as that one line.

    IPython calls :meth:`_render_traceback_` for exceptions that format themselves, so in a
    notebook (and in papermill's error) the failure is this line, not a traceback through the
    checks.
    """

    def _render_traceback_(self) -> list[str]:
        return [f"{type(self).__name__}: {self}"]


#: Model configuration of every input: unknown keys are errors, types strict, floats finite.
STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

#: Error types of the custom validators below.
CHECK = "check"
NON_FINITE = "finite_number"  # pydantic's own type for NaN / inf, reused for nested values


def _plain_number(value: Any) -> Any:
    # strict floats would still take numpy integers (anything with __index__); the files'
    # numbers are Python ints and floats only
    if not isinstance(value, (int, float)):
        raise PydanticCustomError("float_type", "Input should be a valid number")
    return value


#: A finite float; an int (not a bool) is accepted and converted.
Number = Annotated[float, BeforeValidator(_plain_number)]


def checked(check: Callable[[Any], str | None], catch: bool = False) -> AfterValidator:
    """After-validator running ``check(value) -> str | None`` (what was expected, or None).

    The error (type :data:`CHECK`) carries ``expected`` and the validated ``value``. With
    ``catch``, a check that raises is a bad value too (``raised`` holds the exception).
    """

    def run(value: Any) -> Any:
        try:
            expected = check(value)
        except Exception as exc:  # noqa: BLE001  (a check that cannot handle the value)
            if not catch:
                raise
            raise PydanticCustomError(CHECK, "{expected}", {"expected": "", "value": value,
                                                            "raised": exc}) from None
        if expected:
            raise PydanticCustomError(CHECK, "{expected}", {"expected": expected, "value": value})
        return value

    return AfterValidator(run)


class Check:
    """A condition on a value and, in words, what it expects: ``check(value)`` is None when the
    value meets it, else that text (the "expected ..." of the one-line message).

    ``first``: a check run before (its text wins, e.g. the sign before a plausible range);
    ``detail(value)``: appended to the text (a list check naming the bad item). A check is
    what :func:`checked` runs, what a ``params.Field`` or ``sweep_tasks.SweepParam`` declares, and
    :meth:`type` makes it a pydantic ``Annotated`` type whose description is its reason.
    """

    def __init__(self, ok: Callable[[Any], bool], expected: str, first: "Check | None" = None,
                 detail: Callable[[Any], str] | None = None) -> None:
        self.ok, self.expected, self.first, self.detail = ok, expected, first, detail

    def __call__(self, value: Any) -> str | None:
        if self.first is not None and (problem := self.first(value)):
            return problem
        if self.ok(value):
            return None
        return self.expected + (self.detail(value) if self.detail else "")

    @property
    def description(self) -> str:
        """What a value must be (the reason), for a field's description and the docs."""
        return (f"{self.first.description}; " if self.first is not None else "") + self.expected

    def type(self, base: Any = None) -> Any:
        """``Annotated[base, checked(self), Field(description=...)]`` (``base`` default :data:`Number`)."""
        return Annotated[Number if base is None else base, checked(self), Bound(description=self.description)]


def _reason(why: str) -> str:
    return f" ({why})" if why else ""


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def interval(lo: float, hi: float, brackets: str = "[]", *, what: str = "a value", unit: str | None = None,
             why: str = "", magnitude: bool = False, first: Check | None = None) -> Check:
    """``lo <= value <= hi``, each end open with ``(`` or ``)`` in ``brackets`` (of ``|value|``
    with ``magnitude``): "a value in (0, 1]", "a plausible value in [950, 1100] kg/m^3 (water)"."""
    left, right = brackets
    unit_text = "" if unit in (None, "-") else f" {unit}"

    def ok(v: Any) -> bool:
        x = abs(v) if magnitude else v
        return (lo < x if left == "(" else lo <= x) and (x < hi if right == ")" else x <= hi)

    return Check(ok, f"{what} in {left}{_num(lo)}, {_num(hi)}{right}{unit_text}{_reason(why)}", first)


def greater_than(lo: float, why: str = "") -> Check:
    return Check(lambda v: v > lo, f"a value > {lo:g}{_reason(why)}")


def at_least(lo: float, why: str = "", what: str = "a value") -> Check:
    return Check(lambda v: v >= lo, f"{what} >= {_num(lo)}{_reason(why)}")


def less_than(hi: float, why: str = "") -> Check:
    return Check(lambda v: v < hi, f"a value < {hi:g}{_reason(why)}")


def non_zero(why: str = "", what: str = "value") -> Check:
    return Check(lambda v: v != 0, f"a non-zero {what}{_reason(why)}")


def one_of(*allowed: Any) -> Check:
    return Check(lambda v: v in allowed, "one of " + ", ".join(repr(a) for a in allowed))


def non_empty(what: str = "a non-empty string") -> Check:
    return Check(lambda v: bool(v.strip()), what)


def distinct(what: str = "distinct values") -> Check:
    return Check(lambda v: len(set(v)) == len(v), what)


def each(check: Check, expected: str | None = None, *, name_bad: bool = False, first: Check | None = None) -> Check:
    """Every item of a list meets ``check``; ``expected`` (default ``check``'s text) says so, and
    with ``name_bad`` the line adds the first item that does not ("; 5000.0 is not")."""
    detail = (lambda vs: f"; {next(x for x in vs if check(x))!r} is not") if name_bad else None
    return Check(lambda vs: not any(check(x) for x in vs), expected or check.expected, first, detail)


def plausible(lo: float, hi: float, unit: str | None, why: str, first: Check | None = None,
              magnitude: bool = False) -> Check:
    """A physically plausible range with its reason, after ``first`` (a sign, say): "a plausible
    value in [0.3, 15] m (a torpedo-sized body ...)" (``|value|`` with ``magnitude``)."""
    return interval(lo, hi, what="a plausible |value|" if magnitude else "a plausible value", unit=unit,
                    why=why, magnitude=magnitude, first=first)


def integer_in(lo: int, hi: int | None = None, why: str = "") -> Check:
    """An integer >= ``lo`` (and <= ``hi``, with its reason): "an integer in [1, 5000] (...)"."""
    low = at_least(lo, what="an integer")
    return low if hi is None else interval(lo, hi, what="an integer", why=why, first=low)


#: A value > 0 (sample times, horizons, weights, masses).
positive = greater_than(0)
#: A value >= 0 (LQR weights, noise levels).
non_negative = at_least(0)
#: The reusable annotated types: a finite number with its condition, the reason in the description.
PositiveNumber = positive.type()
Fraction = interval(0, 1, "()").type()  # a value in (0, 1): a share, a step-size fraction
Text = non_empty().type(str)
#: What an entry's ``source`` must be (vehicle, scenario and plant files).
SOURCE = non_empty("a non-empty string (a citation, 'derived: how' or 'chosen: why')")


def table(model_type: Any, what: str = "a table") -> Any:
    """``model_type`` refusing a value that is not a table with "expected ``what``" (a section,
    an inline entry, the whole document) instead of pydantic's "a valid dictionary"."""
    def shape(value: Any) -> Any:
        if not isinstance(value, dict):
            raise PydanticCustomError("table_type", "{expected}", {"expected": what})  # got: the type, the value
        return value

    return Annotated[model_type, BeforeValidator(shape)]


def entry(unit: str, value: Any, name: str = "entry") -> Any:
    """The inline table ``{ value, unit, source, note }`` of a value in ``unit`` ("-": dimensionless)."""
    return table(model(name, {"value": value, "unit": Literal[unit], "source": SOURCE.type(str), "note": (str, "")}),
                 f'an inline table {{ value = ..., unit = "{unit}", source = "..." }}')


def model(name: str, fields: dict[str, Any]) -> type:
    """A strict model: ``fields`` maps each key to ``type`` (required) or ``(type, default)``."""
    spec = {key: (value if isinstance(value, tuple) else (value, ...)) for key, value in fields.items()}
    return create_model(name, __config__=STRICT, **spec)


def adapter(annotation: Any) -> TypeAdapter:
    """A strict :class:`pydantic.TypeAdapter` of one value."""
    return TypeAdapter(annotation, config=STRICT)


@dataclass(frozen=True)
class Issue:
    """One problem pydantic found: where (``loc``), its error ``type``, the input, the context, its message."""

    loc: tuple
    type: str
    input: Any
    ctx: dict
    msg: str = ""

    @property
    def extra(self) -> bool:
        """An unknown key (``loc[-1]`` is its name)."""
        return self.type == "extra_forbidden"

    @property
    def missing(self) -> bool:
        return self.type == "missing"

    @property
    def wrong_type(self) -> bool:
        """The value is of the wrong type (the message then names the type got)."""
        return self.type.endswith(("_type", "_parsing")) or self.type in ("is_instance_of", "dict_attributes_type")


def errors(exc: ValidationError) -> list[Issue]:
    """The problems of a validation error, in pydantic's order."""
    return [Issue(tuple(e["loc"]), e["type"], e.get("input"), dict(e.get("ctx") or {}), e["msg"])
            for e in exc.errors(include_url=False)]


_PYDANTIC_WORDS = (("Value error, ", ""), ("Input should be ", ""), ("String should match ", "a string matching "),
                   ("String should have ", "a string with "), ("List should have ", "a list with "),
                   ("Dictionary should have ", "a table with "))


def expected(issue: Issue) -> str:
    """What the value should have been, in the repository's words: a check's text, a bound's
    context, or pydantic's message reworded ("Input should be a valid integer" -> "a valid integer")."""
    if issue.type == CHECK:
        return issue.ctx["expected"]
    if "expected" in issue.ctx and issue.type != "literal_error":
        return str(issue.ctx["expected"])
    text = issue.msg
    for prefix, word in _PYDANTIC_WORDS:
        if text.startswith(prefix):
            text = word + text[len(prefix):]
    text = text.removeprefix("expected ")  # a validator's ValueError("expected ...")
    return text.split(" after validation, not ")[0]


#: Longest value quoted as the "got" of a message (characters; longer ones end in "...").
MAX_GOT = 100


def got(issue: Issue) -> str:
    """The value got: its type and value for a wrong type, the length for a wrong length, else the value."""
    if "actual_length" in issue.ctx:
        return str(issue.ctx["actual_length"])
    text = repr(issue.ctx["value"] if issue.type == CHECK else issue.input)
    text = text if len(text) <= MAX_GOT else text[:MAX_GOT - 3] + "..."  # a whole table got for a number, say
    return f"{type(issue.input).__name__} {text}" if issue.wrong_type else text


def one_line(issue: Issue, key: str, keys: Any = None, what: str = "key") -> str:
    """The one message of every input: ``KEY: expected X, got Y``; an unknown or missing ``what``
    (key, section, parameter) as ``KEY: unknown key; expected the keys: A, B`` (``keys`` given).

    ``key`` names the file and the key (or the notebook and the parameter); a file's own message
    (a validator that loaded a file, type ``value_error`` without "expected") is kept as it is.
    """
    listed = f"; expected the {what}s: {', '.join(keys)}" if keys is not None else ""
    if issue.extra or issue.missing:
        return f"{key}: {'unknown' if issue.extra else 'missing'} {what}{listed}"
    if issue.type == "value_error" and not issue.msg.startswith("Value error, expected"):
        return f"{key}: {issue.msg.removeprefix('Value error, ')}"
    return f"{key}: expected {expected(issue)}, got {got(issue)}"


def file_order(raw: Any) -> Callable[[Issue], list]:
    """Sort key of an issue: where the file ``raw`` (a parsed document) has it, section by section and
    key by key (list items by index); a missing key after the keys its table has."""
    def position(issue: Issue) -> list:
        pos, node = [], raw
        for part in issue.loc:
            keys = list(node) if isinstance(node, dict) else range(len(node)) if isinstance(node, list) else ()
            if part not in keys:
                return pos + [math.inf]
            pos.append(keys.index(part))
            node = node[part]
        return pos

    return position


def keys_at(top: Any, loc: tuple) -> list[str] | None:
    """The keys of the model (in ``top``, a model or an annotated one) whose key ``loc[-1]`` is."""
    node = top
    try:
        for part in loc[:-1]:
            node = get_args(node)[0] if get_origin(node) is Annotated else node
            node = node.model_fields[part].annotation
        node = get_args(node)[0] if get_origin(node) is Annotated else node
        return list(node.model_fields)
    except (AttributeError, KeyError, TypeError, IndexError):
        return None


def place(where: str, issue: Issue, prefix: tuple = ()) -> str:
    """``FILE [section].key`` of an issue at ``prefix + issue.loc``: keys dotted, list items ``[i]``;
    an entry's ``value`` is named by its key (``[vehicle].speed``, ``[vehicle].speed.unit``), unless
    that key itself is missing or unknown (``[vehicle].speed.value: missing key``)."""
    loc = prefix + issue.loc
    if len(loc) > 2 and loc[2] == "value" and not (len(loc) == 3 and (issue.missing or issue.extra)):
        loc = loc[:2] + loc[3:]
    if not loc:
        return where
    return f"{where} [{loc[0]}]" + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc[1:])


def problem(exc: ValidationError, where: str, top: Any = None, raw: Any = None, prefix: tuple = ()) -> str:
    """The one line of the first problem of ``exc`` reading the file ``where`` (parsed: ``raw``) in file
    order: :func:`one_line` at :func:`place`, an unknown or missing key listing the keys of ``top``'s table
    there (sections at the top)."""
    issues = errors(exc)
    issue = min(issues, key=file_order(raw)) if raw is not None else issues[0]
    loc = prefix + issue.loc
    keys = keys_at(top, loc) if top is not None and (issue.extra or issue.missing) else None
    return one_line(issue, place(where, issue, prefix), keys, "section" if len(loc) == 1 else "key")


# --------------------------------------------------------------------------------------
# reading an input file: a regular file, a size bound, bounded nesting
# --------------------------------------------------------------------------------------
#: Largest input file read (bytes): the repository's TOML files are a few KB.
MAX_INPUT_BYTES = 1 << 20
#: Deepest nesting of arrays and tables in a TOML or JSON input (the files use 3 or 4 levels).
MAX_NESTING = 32


class InputFileError(OneLineError):
    """An input file that is not a regular file within its size bound, not UTF-8, or nested too deeply."""


def file_kind(mode: int) -> str:
    """What a file of ``mode`` (``st_mode``) is, for a message: "a FIFO", "a folder", ..."""
    return ("a FIFO" if stat.S_ISFIFO(mode) else "a character device" if stat.S_ISCHR(mode)
            else "a block device" if stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "a folder" if stat.S_ISDIR(mode) else "a symbolic link" if stat.S_ISLNK(mode)
            else "a special file")


def read_regular_file(path: str | os.PathLike, *, max_bytes: int = MAX_INPUT_BYTES,
                      follow_links: bool = True) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes`` bytes.

    The file's type is checked before it is opened (``stat``) and again on the open file
    descriptor (``fstat``; it is opened with ``O_NONBLOCK``, so a FIFO swapped in between does not
    block), and at most ``max_bytes + 1`` bytes are read: a FIFO, a device (``/dev/zero``), a
    folder, a socket or a file over the bound never hangs or fills the memory.

    Parameters
    ----------
    path : path-like
    max_bytes : int
        Size bound in bytes.
    follow_links : bool
        False: a symbolic link at ``path`` is refused (``O_NOFOLLOW``).

    Returns
    -------
    bytes

    Raises
    ------
    InputFileError
        Not a regular file, or larger than ``max_bytes``; the message names the path and what it is.
    FileNotFoundError, PermissionError
        As ``open`` raises them (the callers word "not found" themselves).
    """
    where = os.fspath(path)
    expected = f"expected a regular file of at most {max_bytes:,} bytes"
    st = os.stat(path, follow_symlinks=follow_links)
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"{where}: {expected}, got {file_kind(st.st_mode)}")
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | (0 if follow_links else os.O_NOFOLLOW)
    fd = os.open(path, flags)
    with os.fdopen(fd, "rb") as handle:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(f"{where}: {expected}, got {file_kind(st.st_mode)}")
        if st.st_size > max_bytes:
            raise InputFileError(f"{where}: {expected}, got {st.st_size:,} bytes")
        data = handle.read(max_bytes + 1)
    if len(data) > max_bytes:  # it grew while read
        raise InputFileError(f"{where}: {expected}, got more")
    return data


def text_nesting(text: str, syntax: str = "toml") -> int:
    """Deepest nesting of ``[ ]`` and ``{ }`` in TOML or JSON ``text``, strings and comments skipped.

    A linear scan (no recursion), run before the parser, whose recursion a deep document
    would otherwise exhaust (``RecursionError``).
    """
    depth = deepest = i = 0
    n, toml = len(text), syntax == "toml"
    while i < n:
        c = text[i]
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(0, depth - 1)
        elif c == "#" and toml:
            i = text.find("\n", i)
            i = n if i < 0 else i
        elif c == '"' or (c == "'" and toml):
            quote = c * 3 if toml and text.startswith(c * 3, i) else c
            i += len(quote)
            while i < n and not text.startswith(quote, i):
                i += 2 if c == '"' and text[i] == "\\" else 1  # a basic string's escape
            i += len(quote) - 1
        i += 1
    return deepest


def nesting_depth(value: Any) -> int:
    """Depth of nested dicts and lists in a parsed document (iterative; a scalar is 0)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is not None:
            deepest = max(deepest, depth)
            stack.extend((child, depth + 1) for child in children)
    return deepest


def _decoded(data: bytes, where: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{where}: expected UTF-8 text, got byte {data[exc.start]:#04x} at offset "
                             f"{exc.start}") from None


def _check_nesting(where: str, deepest: int, max_nesting: int) -> None:
    if deepest > max_nesting:
        raise InputFileError(f"{where}: expected arrays and tables nested at most {max_nesting} deep, "
                             f"got {deepest}")


def load_toml(path: str | os.PathLike, *, max_bytes: int = MAX_INPUT_BYTES,
              max_nesting: int = MAX_NESTING, text: str | None = None) -> dict:
    """Parse the TOML file ``path`` (or ``text``, named ``path``) after :func:`read_regular_file`
    and a nesting bound; ``tomllib.TOMLDecodeError`` for bad TOML, InputFileError otherwise."""
    where = os.fspath(path)
    if text is None:
        text = _decoded(read_regular_file(path, max_bytes=max_bytes), where)
    _check_nesting(where, text_nesting(text, "toml"), max_nesting)
    document = tomllib.loads(text)
    _check_nesting(where, nesting_depth(document), max_nesting)  # dotted keys nest without brackets
    return document


def load_json(path: str | os.PathLike, *, max_bytes: int = MAX_INPUT_BYTES,
              max_nesting: int = MAX_NESTING, follow_links: bool = True) -> Any:
    """Parse the JSON file ``path`` after :func:`read_regular_file` and a nesting bound
    (``json.JSONDecodeError`` for bad JSON, InputFileError otherwise)."""
    where = os.fspath(path)
    text = _decoded(read_regular_file(path, max_bytes=max_bytes, follow_links=follow_links), where)
    _check_nesting(where, text_nesting(text, "json"), max_nesting)
    return json.loads(text)
