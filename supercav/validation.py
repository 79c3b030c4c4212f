"""The one validation layer: pydantic v2 models for the repository's input files and parameters.

The vehicle and scenario files (:mod:`supercav.vehicle.params`), the sweep files
(:mod:`supercav.runner.sweep`) and the notebook parameters (:mod:`supercav.runner.nbparams`) are
each validated by a pydantic model built from their declarations (``params.Field``,
``sweep_tasks.SweepParam``, the notebooks' models in ``nbparams``)
with :data:`STRICT`: unknown keys forbidden, strict types (no ``"1"`` for 1, no ``True`` for 1,
an int accepted for a float and converted), no NaN or infinity, ``Field`` bounds and ``Literal``
choices. What pydantic does not know stays with the modules: units and sources, physical ranges
with their reasons (the ``check`` callables, run by :func:`checked` as after-validators),
cross-field checks and derived-value consistency.

Pydantic reports every problem of a document; the repository reports one, the first in the
order the files are read, in one line naming the file, the key, what was expected and what was
got. :func:`errors` turns a :class:`pydantic.ValidationError` into plain :class:`Issue` records;
each module picks the first in its reading order (a sort key) and words the line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Callable

from pydantic import (AfterValidator, BeforeValidator, ConfigDict, TypeAdapter, ValidationError,
                      create_model)
from pydantic import Field as Bound
from pydantic_core import PydanticCustomError

__all__ = ["STRICT", "Issue", "OneLineError", "Number", "checked", "errors", "model", "adapter",
           "ValidationError", "Bound", "NON_FINITE", "CHECK"]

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


def model(name: str, fields: dict[str, Any]) -> type:
    """A strict model: ``fields`` maps each key to ``type`` (required) or ``(type, default)``."""
    spec = {key: (value if isinstance(value, tuple) else (value, ...)) for key, value in fields.items()}
    return create_model(name, __config__=STRICT, **spec)


def adapter(annotation: Any) -> TypeAdapter:
    """A strict :class:`pydantic.TypeAdapter` of one value."""
    return TypeAdapter(annotation, config=STRICT)


@dataclass(frozen=True)
class Issue:
    """One problem pydantic found: where (``loc``), its error ``type``, the input, the context."""

    loc: tuple
    type: str
    input: Any
    ctx: dict

    @property
    def extra(self) -> bool:
        """An unknown key (``loc[-1]`` is its name)."""
        return self.type == "extra_forbidden"

    @property
    def missing(self) -> bool:
        return self.type == "missing"


def errors(exc: ValidationError) -> list[Issue]:
    """The problems of a validation error, in pydantic's order."""
    return [Issue(tuple(e["loc"]), e["type"], e.get("input"), dict(e.get("ctx") or {}))
            for e in exc.errors(include_url=False)]
