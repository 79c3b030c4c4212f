"""Plants from the ILC literature as TOML files (``data/plants/*.toml``), posed as lifted ILC problems.

A plant file gives a SISO transfer function, continuous (sampled here with a zero-order hold, so
its sampling zeros appear) or discrete, with every value as ``{ value, unit, source }`` like the
vehicle files (:mod:`supercav.vehicle.params`)::

    [meta]      name, description, source, provenance, domain = "continuous" | "discrete"
    [plant]     numerator, denominator (coefficients, highest power first); optional
                allow_unstable = { value = true, reason = "..." } for a plant meant to be unstable
    [sampling]  dt (s), horizon (s)
    [reference] amplitude: r(t) = amplitude sin^2(pi t / horizon)
    [ilc]       w (eq. (43)), qd (Q_d = qd I, eq. (52)), mu_fraction (of the bound (56))

:func:`load_plant` validates a file completely (pydantic, :mod:`supercav.validation`): a bad file
raises :class:`PlantError`, one line naming the file, the key, what was expected and what was got.
``provenance`` says how far the model was checked, one of :data:`PROVENANCE_KINDS` followed by
a colon and the short citation: ``primary`` (the source itself was read), ``secondary`` (read only
as cited elsewhere), ``unverified`` (recalled or from an uncited copy) or ``constructed`` (numbers
chosen here). The file is read as a regular file of bounded size and nesting (:func:`supercav.validation.load_toml`),
and the transfer function is checked numerically before anything is computed from it
(:func:`_check_polynomials`): finite coefficients bounded against the denominator's leading one
(:data:`MAX_COEFFICIENT_RATIO`), a leading coefficient that is not negligible, an order of at most
:data:`MAX_PLANT_ORDER`, proper, and stable (no pole of the sampled plant outside the unit circle;
poles on it, an integrator, are allowed) unless ``allow_unstable`` states why, and even then the
growth of the Markov parameters over the horizon bounded (:data:`MAX_UNSTABLE_GROWTH`).
:func:`plant_problem` builds the lifted problem e = r - H u (eq. (37)) from it.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np

from supercav.validation import (SOURCE, Bound, Check, Fraction, InputFileError, Number, OneLineError, PositiveNumber,
                                 Text, ValidationError, entry, load_toml, model, non_zero, problem, table)

__all__ = ["PlantError", "PlantSpec", "PROVENANCE_KINDS", "MAX_PLANT_SAMPLES", "MAX_PLANT_ORDER",
           "MAX_COEFFICIENT_RATIO", "MAX_UNSTABLE_GROWTH", "load_plant", "plant_poles", "plant_system", "plant_problem"]

#: The first word of ``[meta].provenance``: how far the model's numbers were checked (module docstring).
PROVENANCE_KINDS = ("primary", "secondary", "unverified", "constructed")
#: Largest N = horizon / dt of a plant file: the lifted models are dense N x N matrices.
MAX_PLANT_SAMPLES = 1000
#: Largest order (denominator degree): the roots of a high-degree polynomial, and its zero-order
#: hold, are ill-conditioned in double precision (the literature's plants are of order 2 to 4).
MAX_PLANT_ORDER = 10
#: Largest |coefficient| / |leading denominator coefficient| (and its inverse for that lead
#: against the largest denominator coefficient): beyond it the Markov parameters overflow or
#: lose every digit.
MAX_COEFFICIENT_RATIO = 1e12
#: Largest growth max|z|^N of the Markov parameters of an unstable plant (``allow_unstable``):
#: lifted entries beyond it leave nothing of H's small entries in double precision.
MAX_UNSTABLE_GROWTH = 1e8
#: Poles with |z| up to 1 + this are on the unit circle (an integrator is marginally stable).
UNIT_CIRCLE_TOLERANCE = 1e-9


class PlantError(OneLineError):
    """A plant file is missing, unreadable or invalid; the message names the file and the key."""


_Coefficients = Annotated[list[Number], Bound(min_length=1, max_length=20)]
_NAME = Check(lambda v: re.fullmatch(r"[a-z0-9_]+", v) is not None, "lowercase letters, digits and underscores")
_PROVENANCE = Check(lambda v: re.match(rf"({'|'.join(PROVENANCE_KINDS)}): \S", v) is not None,
                    f"one of {', '.join(PROVENANCE_KINDS)}, a colon and the short citation")


def _section(name: str, fields: dict) -> Any:
    return table(model(name, fields), "a table of parameters")


_ALLOW_UNSTABLE = table(model("allow_unstable", {"value": Literal[True], "reason": Text}),
                        'a table { value = true, reason = "..." }')
_DOCUMENT = model("plant_file", {
    "meta": _section("meta", {"name": _NAME.type(str), "description": Text, "source": SOURCE.type(str),
                              "provenance": _PROVENANCE.type(str), "domain": Literal["continuous", "discrete"]}),
    "plant": _section("plant", {"numerator": entry("-", _Coefficients), "denominator": entry("-", _Coefficients),
                                "allow_unstable": (_ALLOW_UNSTABLE, None)}),
    "sampling": _section("sampling", {"dt": entry("s", PositiveNumber), "horizon": entry("s", PositiveNumber)}),
    "reference": _section("reference", {
        "amplitude": entry("-", non_zero("a zero reference leaves nothing to learn").type())}),
    "ilc": _section("ilc", {"w": entry("-", PositiveNumber),
                            "qd": entry("-", non_zero("Q_d = qd I must be sign-definite", "number").type()),
                            "mu_fraction": entry("-", Fraction)}),
})


@dataclass(frozen=True)
class PlantSpec:
    """A validated plant file (the keys of the module docstring); ``sources``: ``section.key`` -> source."""

    name: str
    description: str
    source: str
    provenance: str
    domain: str
    numerator: tuple[float, ...]
    denominator: tuple[float, ...]
    dt: float
    horizon: float
    amplitude: float
    w: float
    qd: float
    mu_fraction: float
    allow_unstable: str = ""  # the file's reason for an unstable plant ("": it must be stable)
    sources: dict = field(default_factory=dict, compare=False, repr=False)
    path: str = field(default="", compare=False)


def plant_poles(spec: PlantSpec) -> np.ndarray:
    """|z| of the poles of the sampled plant: the roots of the denominator (discrete), or
    exp(Re(s) dt) of its roots (continuous: the zero-order hold maps s to z = exp(s dt))."""
    roots = np.roots(np.array(spec.denominator, dtype=float))
    return np.abs(roots) if spec.domain == "discrete" else np.exp(roots.real * spec.dt)


def _check_polynomials(spec: PlantSpec, where: str) -> None:
    """The numerical checks of the module docstring, in the order listed there."""
    num, den = np.trim_zeros(np.array(spec.numerator), "f"), np.array(spec.denominator)
    if den[0] == 0:
        raise PlantError(f"{where} [plant].denominator: expected a non-zero leading coefficient, got {float(den[0])!r}")
    if abs(den[0]) * MAX_COEFFICIENT_RATIO < np.max(np.abs(den)):  # the same bound, read from the lead
        raise PlantError(f"{where} [plant].denominator: expected a leading coefficient that is not negligible "
                         f"(at least 1/{MAX_COEFFICIENT_RATIO:g} of the largest, {float(np.max(np.abs(den)))!r}), "
                         f"got {float(den[0])!r}")
    for key, poly in (("numerator", num), ("denominator", den)):
        ratio = float(np.max(np.abs(poly)) / abs(den[0])) if poly.size else 0.0
        if not ratio <= MAX_COEFFICIENT_RATIO:  # also an overflow to inf
            raise PlantError(f"{where} [plant].{key}: expected coefficients at most {MAX_COEFFICIENT_RATIO:g} "
                             f"times the denominator's leading one ({float(den[0])!r}) in magnitude, got "
                             f"{float(np.max(np.abs(poly)))!r}")
    if den.size - 1 > MAX_PLANT_ORDER:
        raise PlantError(f"{where} [plant].denominator: expected an order of at most {MAX_PLANT_ORDER} "
                         f"(ill-conditioned roots and zero-order hold above), got order {den.size - 1}")
    if num.size == 0:
        raise PlantError(f"{where} [plant].numerator: expected a non-zero polynomial, got all zeros")
    if num.size > den.size:
        raise PlantError(f"{where} [plant].numerator: expected a proper transfer function (degree at most "
                         f"{den.size - 1}, the denominator's), got degree {num.size - 1}")
    m = spec.horizon / spec.dt  # samples 0 .. M of a trial
    if abs(m - round(m)) > 1e-9 * m or not 5 <= round(m) <= MAX_PLANT_SAMPLES:
        raise PlantError(f"{where} [sampling].horizon: expected a whole number of samples dt in [5, "
                         f"{MAX_PLANT_SAMPLES}] (dense N x N lifted matrices), got horizon / dt = {m:.12g}")
    largest = float(np.max(plant_poles(spec), initial=0.0))
    if largest > 1 + UNIT_CIRCLE_TOLERANCE and not spec.allow_unstable:
        raise PlantError(f"{where} [plant].denominator: expected a stable plant (no pole of the sampled plant "
                         f"outside the unit circle), got a pole with |z| = {largest:.6g}; add allow_unstable = "
                         "{ value = true, reason = \"...\" } to [plant] if it is meant to be unstable")
    growth = round(m) * math.log10(largest) if largest > 1 else 0.0
    if growth > math.log10(MAX_UNSTABLE_GROWTH):
        raise PlantError(f"{where} [plant].denominator: expected Markov parameters that grow at most "
                         f"{MAX_UNSTABLE_GROWTH:g}-fold over the horizon ({round(m)} samples), got |z|^N = "
                         f"1e{growth:.3g} for the pole with |z| = {largest:.6g}")


def load_plant(path: str | Path) -> PlantSpec:
    """Load and validate a plant file (see the module docstring for its keys).

    Raises
    ------
    PlantError
        For a missing file, bad TOML or any invalid entry; the message names file and key.
    """
    where = str(path)
    try:  # a regular file of bounded size and nesting: a FIFO or /dev/zero is refused, not read
        raw = load_toml(path)
    except FileNotFoundError:
        raise PlantError(f"{where}: plant file not found") from None
    except InputFileError as exc:
        raise PlantError(str(exc)) from None
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError, RecursionError) as exc:
        raise PlantError(f"{where}: not a readable TOML file ({exc})") from None
    try:
        doc = _DOCUMENT.model_validate(raw)
    except ValidationError as exc:
        raise PlantError(problem(exc, where, _DOCUMENT, raw)) from None
    values, sources = {}, {}
    for section in ("plant", "sampling", "reference", "ilc"):
        for key, entry in getattr(doc, section):
            if key == "allow_unstable":
                values[key] = entry.reason if entry is not None else ""
                continue
            values[key] = tuple(entry.value) if isinstance(entry.value, list) else entry.value
            sources[f"{section}.{key}"] = entry.source
    spec = PlantSpec(**doc.meta.model_dump(), **values, sources=sources, path=where)
    _check_polynomials(spec, where)
    return spec


def plant_system(spec: PlantSpec):
    """The discrete transfer function of the plant (ZOH at ``dt`` for a continuous one)."""
    import control

    if spec.domain == "discrete":
        return control.tf(list(spec.numerator), list(spec.denominator), spec.dt)
    return control.c2d(control.tf(list(spec.numerator), list(spec.denominator)), spec.dt, method="zoh")


def plant_problem(spec: PlantSpec, horizon: float | None = None):
    """The lifted problem e = r - H u of the plant (eq. (37)), zero initial state.

    Parameters
    ----------
    spec : PlantSpec
    horizon : float, optional
        Trial length in s (default the file's); rounded to whole samples.

    Returns
    -------
    supercav.ilc.lifted.ILCProblem
        ``r(t) = amplitude sin^2(pi t / horizon)`` on samples 0 .. M; ``H`` from the Markov
        parameters, ``l`` the relative degree.
    """
    from supercav.ilc.lifted import ILCProblem

    T = spec.horizon if horizon is None else float(horizon)
    t = np.arange(int(round(T / spec.dt)) + 1) * spec.dt
    r_full = spec.amplitude * np.sin(np.pi * t / t[-1]) ** 2
    return ILCProblem.from_systems(None, plant_system(spec), r_full)
