"""Strictly validated TOML parameter files.

Every physical value in ``data/*.toml`` is written as an inline table that carries its
unit and its source::

    speed = { value = 75.0, unit = "m/s", source = "Dzielski & Kurdila (2003) benchmark" }

The loaders here check every file completely: a missing key, an unknown key, a wrong type, a
wrong unit, a non-finite value or a non-physical value (a non-positive mass, length, speed or
inertia, say) raise :class:`ParameterError`, whose message names the file, the key and what
was expected. Nothing downstream ever sees a half-valid parameter set. Keys, types, units,
finiteness and the plausible ranges with their reasons are checked by pydantic models built from
the :class:`Field` declarations and worded by :func:`supercav.validation.problem` (the first problem
in the file); the cross-checks and the derived values are checked here.

Two kinds of file exist:

* vehicle files (``data/vehicles/*.toml``), loaded by :func:`load_vehicle`;
* scenario files (``data/scenarios/*.toml``), loaded by :func:`load_scenario`, which hold
  the design choices the paper leaves open (sample time, horizon, command, weights ...).
"""

from __future__ import annotations

import functools
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable

from pydantic import TypeAdapter

from supercav.validation import (Bound, Check, InputFileError, Number, OneLineError, ValidationError, adapter,
                                 checked, each, entry, integer_in, interval, less_than, load_toml, model, non_empty,
                                 non_negative, non_zero, one_of, plausible, positive, problem, table)

__all__ = [
    "ParameterError",
    "Field",
    "VehicleParams",
    "ScenarioParams",
    "VEHICLE_FIELDS",
    "SCENARIO_FIELDS",
    "load_vehicle",
    "load_scenario",
    "vehicle_from_dict",
    "scenario_from_dict",
    "override_scenario",
]


class ParameterError(OneLineError):
    """A parameter file is missing, unreadable or invalid. The message names file and key."""


# --------------------------------------------------------------------------------------
# generic schema machinery
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Field:
    """Schema of one parameter.

    Parameters
    ----------
    name : str
        Key in the file.
    unit : str
        The unit the file must state ("-" for dimensionless). ``None`` for plain values
        (strings, lists, integers) that are written without a value/unit/source table.
    kind : {"float", "int", "str", "float_list", "bool"}
        Expected type of the value.
    check : callable, optional
        ``check(value) -> str | None``; returns what was expected when the value is bad.
    doc : str
        One-line meaning, used in generated documentation.
    """

    name: str
    unit: str | None
    kind: str = "float"
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


_VALUE_TYPES = {"float": Number, "int": int, "str": str, "bool": bool,
                "float_list": Annotated[list[Number], Bound(min_length=1)]}


def _read_toml(path: Path) -> dict:
    path = Path(path)
    if not os.path.lexists(path):
        raise ParameterError(f"{path}: parameter file not found")
    try:  # a regular file of bounded size and nesting (a FIFO or /dev/zero is refused)
        return load_toml(path)
    except InputFileError as exc:
        raise ParameterError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ParameterError(f"{path}: not valid TOML (nested too deeply to parse)") from None
    except FileNotFoundError:
        raise ParameterError(f"{path}: parameter file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot be read ({exc})") from None


# --------------------------------------------------------------------------------------
# the pydantic models of the files (supercav.validation), built from the fields
# --------------------------------------------------------------------------------------
def _value_type(f: Field) -> Any:
    """Annotation of a field's value: its kind (strict, finite), then its check."""
    kind = _VALUE_TYPES[f.kind]
    return Annotated[kind, checked(f.check)] if f.check is not None else kind


@functools.cache
def _value_adapter(f: Field):
    return adapter(_value_type(f))


@functools.cache
def _document_model(sections: tuple[tuple[str, tuple[Field, ...]], ...]) -> type:
    """The file: its sections (tables of parameters), each key a plain value or an :func:`entry`."""
    return model("document", {section: table(model(section, {
        f.name: _value_type(f) if f.unit is None else entry(f.unit, _value_type(f), f"{f.name}_entry")
        for f in fields}), "a table of parameters") for section, fields in sections})


@functools.cache
def _document_adapter(document: type):
    return TypeAdapter(table(document, "a TOML document"))  # the model's own config (STRICT)


def _validate_sections(raw: Any, sections: dict[str, tuple[Field, ...]], where: str) -> dict[str, dict]:
    """Validate a whole document: exactly the given sections, each against its fields.

    Returns {section: {name: value}}, values converted (ints of float fields to float); the first
    problem in file order is a :class:`ParameterError` (:func:`supercav.validation.problem`).
    """
    document = _document_model(tuple(sections.items()))
    try:
        doc = _document_adapter(document).validate_python(raw)
    except ValidationError as exc:
        raise ParameterError(problem(exc, where, document, raw)) from None
    out = {}
    for name, fields in sections.items():
        section = getattr(doc, name)
        out[name] = {f.name: getattr(section, f.name) if f.unit is None
                     else getattr(section, f.name).value for f in fields}
    return out


# --------------------------------------------------------------------------------------
# vehicle
# --------------------------------------------------------------------------------------
META_FIELDS = (
    Field("name", None, "str", doc="short name of the parameter set"),
    Field("description", None, "str", doc="what the set is and where it comes from"),
)

# Plausible ranges of the physical parameters, each with its reason. They are wide (they
# admit every supercavitating vehicle of the literature) but exclude values for which the
# model of the paper means nothing (and which make the trim, the LQR or the lifted operator
# overflow or fail with a LinAlgError deep inside a notebook).
VEHICLE_FIELDS = (
    Field("water_density", "kg/m^3",
          check=plausible(950.0, 1100.0, "kg/m^3", "liquid water, fresh to sea water",
                           positive),
          doc="rho, liquid density"),
    Field("speed", "m/s",
          check=plausible(20.0, 300.0, "m/s", "supercavitation: below ~20 m/s no cavity "
                           "envelops the body even with ventilation; the incompressible force "
                           "model of eqs. (18)-(22) is not meant for more than a fraction of "
                           "the speed of sound in water (~1480 m/s)", positive),
          doc="u, forward speed (constant, u_dot = 0)"),
    Field("vehicle_length", "m",
          check=plausible(0.3, 15.0, "m", "a torpedo-sized body: tunnel models ~0.3 m, "
                           "Shkval ~8 m", positive),
          doc="L, body length"),
    Field("vehicle_radius", "m",
          check=plausible(0.005, 1.0, "m", "a torpedo-sized body; see also the slenderness "
                           "check", positive),
          doc="R, radius of the cylindrical body"),
    Field("cavitator_radius", "m",
          check=plausible(0.001, 0.5, "m", "a disk cavitator of a torpedo-sized body; see "
                           "also the check against vehicle_radius", positive),
          doc="R_n, disk cavitator radius (d_c = 2 R_n)"),
    Field("mass", "kg", check=positive,
          doc="m, vehicle mass; its mean density over the cone-cylinder volume is checked"),
    Field("pitch_inertia", "kg m^2", check=positive,
          doc="I_yy about the centre of gravity; checked against m L^2 and, if derived, "
              "against the geometry"),
    Field("cavitator_arm", "m", check=positive,
          doc="l_c (the paper's I_c), distance CG -> cavitator, cavitator ahead of the CG"),
    Field("fin_position", "m", check=less_than(0, "signed body coordinate, negative aft of the CG"),
          doc="x_fin, signed body x coordinate of the fins (negative: aft of the CG)"),
    Field("cavity_number", "-",
          check=plausible(0.01, 0.2, "-", "a supercavity forms for sigma below ~0.1 (natural) "
                           "to ~0.2 (ventilated); the cavitator fit of eq. (21) is for small "
                           "sigma", positive),
          doc="sigma, eq. (1)"),
    Field("k1", "-",
          check=plausible(0.5, 1.2, "-", "drag coefficient of a disk cavitator, "
                           "C_x0 (1 + sigma) with C_x0 ~ 0.82", positive),
          doc="C_D = k1 - k2 alpha_c^2, eq. (21)"),
    Field("k2", "1/rad^2",
          check=plausible(0.0, 5.0, "1/rad^2", "drag loss with the cavitator angle; the "
                           "paper's 0.66 halves the drag only at 50 deg", non_negative),
          doc="eq. (21)"),
    Field("k3", "1/rad",
          check=plausible(0.1, 2.0, "1/rad", "lift slope of a disk cavitator, of the order "
                           "of its drag coefficient (paper: 0.72)", positive),
          doc="C_L = -k3 alpha_c, eq. (21)"),
    Field("fin_effectiveness", "-",
          check=plausible(0.05, 5.0, "-", "fin normal-force slope relative to the "
                           "cavitator's; Dzielski-Kurdila use n = 0.5", positive),
          doc="n: fin normal-force slope as a multiple of the cavitator's (k1 qbar A_c)"),
)

#: Mean body density m / V (V = 7/9 pi R^2 L, the cone-cylinder body of supercav.vehicle.geometry):
#: a supercavitating body is heavier than water (it is carried by the cavitator and the fins,
#: not by buoyancy) and not denser than steel.
BODY_DENSITY_RANGE = (1000.0, 8000.0)
#: Slenderness L / R of the body: the slender-body model (one cavity enveloping a cylinder).
SLENDERNESS_RANGE = (5.0, 100.0)
#: R_n / R: a cavitator much smaller than the body cannot open a cavity around it.
CAVITATOR_RATIO_RANGE = (0.1, 0.9)
#: I_yy / (m L^2): 1/12 for a uniform rod, 1/4 with all the mass at both ends (its maximum
#: for a body of length L); below 1/100 the mass would sit in a point.
INERTIA_RATIO_RANGE = (0.01, 0.25)
#: Relative tolerance of entries whose source says "derived:" against supercav.vehicle.geometry.
DERIVED_TOLERANCE = 1e-6
#: Entries derived from the geometry: their source starts with "derived:" (then they are
#: checked against the geometry within DERIVED_TOLERANCE) or with "override:" (a value taken
#: from elsewhere, deliberately not the uniform body's: only the ranges are checked).
DERIVED_KEYS = ("pitch_inertia", "cavitator_arm", "fin_position")


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of a supercavitating vehicle (SI units, angles in rad).

    Attributes mirror :data:`VEHICLE_FIELDS`; ``sources`` maps each key to its source text and
    ``path`` records the file it came from.
    """

    name: str
    description: str
    water_density: float
    speed: float
    vehicle_length: float
    vehicle_radius: float
    cavitator_radius: float
    mass: float
    pitch_inertia: float
    cavitator_arm: float
    fin_position: float
    cavity_number: float
    k1: float
    k2: float
    k3: float
    fin_effectiveness: float
    sources: dict = field(default_factory=dict, compare=False, repr=False)
    path: str = field(default="", compare=False)

    @property
    def cavitator_area(self) -> float:
        """A_c = pi d_c^2 / 4 in m^2, eq. (18)."""
        return math.pi * (2.0 * self.cavitator_radius) ** 2 / 4.0

    @property
    def dynamic_pressure(self) -> float:
        """qbar_c = rho u^2 / 2 in Pa, eq. (20)."""
        return 0.5 * self.water_density * self.speed ** 2

    @property
    def fin_lift_term(self) -> float:
        """rho c_La S_fin in kg/m (the coefficient in eqs. (7)-(8)).

        Chosen so that the fin's normal-force slope, rho c_La S_fin u^2 in N/rad, is
        ``fin_effectiveness`` times the cavitator's drag-based slope k1 qbar A_c (the
        Dzielski-Kurdila convention "fin effectiveness n relative to the cavitator").
        """
        return self.fin_effectiveness * self.k1 * self.dynamic_pressure * self.cavitator_area \
            / self.speed ** 2


def _check_vehicle_consistency(veh: dict, sources: dict, where: str) -> None:
    """Cross-checks of a vehicle: geometry ratios, derived values against supercav.vehicle.geometry."""
    from supercav.vehicle.geometry import cone_cylinder_mass_properties

    key = f"{where} [vehicle]"
    if veh["cavitator_radius"] >= veh["vehicle_radius"]:
        raise ParameterError(f"{key}.cavitator_radius: expected a value smaller than "
                             f"vehicle_radius ({veh['vehicle_radius']}), got {veh['cavitator_radius']}")
    if veh["cavitator_arm"] + abs(veh["fin_position"]) > veh["vehicle_length"] * (1 + 1e-9):
        raise ParameterError(f"{key}.cavitator_arm: cavitator_arm + |fin_position| "
                             f"must not exceed vehicle_length ({veh['vehicle_length']} m)")
    length, radius = veh["vehicle_length"], veh["vehicle_radius"]

    def within(name, value, bounds, what, why):
        lo, hi = bounds
        if not lo <= value <= hi:
            raise ParameterError(f"{key}.{name}: expected {what} in [{lo:g}, {hi:g}] ({why}), "
                                 f"got {value:.6g}")

    within("vehicle_radius", length / radius, SLENDERNESS_RANGE,
           "a slenderness vehicle_length / vehicle_radius", "a slender body")
    within("cavitator_radius", veh["cavitator_radius"] / radius, CAVITATOR_RATIO_RANGE,
           "cavitator_radius / vehicle_radius", "a cavitator much smaller than the body "
           "cannot open a cavity around it")
    volume = 7.0 / 9.0 * math.pi * radius ** 2 * length
    density = veh["mass"] / volume
    within("mass", density, BODY_DENSITY_RANGE,
           "a mean body density mass / (7/9 pi R^2 L) in kg/m^3",
           "heavier than water, not denser than steel")
    within("pitch_inertia", veh["pitch_inertia"] / (veh["mass"] * length ** 2),
           INERTIA_RATIO_RANGE, "pitch_inertia / (mass vehicle_length^2)",
           "1/12 for a uniform rod, at most 1/4 for a body of that length")
    derived = cone_cylinder_mass_properties(radius, length, density)
    expected = {"pitch_inertia": derived.pitch_inertia, "cavitator_arm": derived.cg_from_nose,
                "fin_position": -(length - derived.cg_from_nose)}
    for name in DERIVED_KEYS:
        source = sources[name].strip()
        if source.startswith("override:"):
            continue
        if not source.startswith("derived:"):
            raise ParameterError(
                f"{key}.{name}: its source must start with 'derived:' (then the value is "
                "checked against the cone-cylinder body of supercav.vehicle.geometry) or 'override:' "
                f"(a value deliberately not the uniform body's), got {source[:40]!r}")
        if not math.isclose(veh[name], expected[name], rel_tol=DERIVED_TOLERANCE):
            raise ParameterError(
                f"{key}.{name}: the source says 'derived:', so expected {expected[name]:.10g} "
                f"(the uniform cone-cylinder body of this length, radius and mass, within a "
                f"relative {DERIVED_TOLERANCE:g}), got {veh[name]:.10g}; fix the value or mark "
                "the source 'override: why'")


def vehicle_from_dict(raw: dict, where: str = "<dict>") -> VehicleParams:
    """Build validated :class:`VehicleParams` from a parsed TOML mapping.

    Besides each entry's type, unit and plausible range (:data:`VEHICLE_FIELDS`), the
    geometry must be consistent: slenderness, cavitator size, a mean body density in
    :data:`BODY_DENSITY_RANGE`, an inertia ratio in :data:`INERTIA_RATIO_RANGE`, and the
    entries of :data:`DERIVED_KEYS` marked ``derived:`` equal to what supercav.vehicle.geometry gives
    (within :data:`DERIVED_TOLERANCE`) unless marked ``override:``.
    """
    sections = _validate_sections(raw, {"meta": META_FIELDS, "vehicle": VEHICLE_FIELDS}, where)
    meta, veh = sections["meta"], sections["vehicle"]
    sources = {k: raw["vehicle"][k]["source"] for k in veh}
    _check_vehicle_consistency(veh, sources, where)
    return VehicleParams(**meta, **veh, sources=sources, path=str(where))


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and validate a vehicle parameter file.

    Parameters
    ----------
    path : str or Path
        TOML file with sections ``[meta]`` and ``[vehicle]``.

    Returns
    -------
    VehicleParams

    Raises
    ------
    ParameterError
        For a missing file, bad TOML, or any invalid entry; the message names file and key.

    Examples
    --------
    >>> from supercav.paths import repo_root
    >>> v = load_vehicle(repo_root() / "data" / "vehicles" / "dzielski_kurdila.toml")
    >>> round(v.mass, 2)
    22.7
    """
    path = Path(path)
    return vehicle_from_dict(_read_toml(path), where=str(path))


# --------------------------------------------------------------------------------------
# scenario (design choices the paper leaves open)
# --------------------------------------------------------------------------------------
#: Largest number of samples horizon / dt a scenario may ask for (dense N x N lifted matrices).
MAX_SAMPLES = 20_000
#: Upper bounds of the size-like scenario entries: each keeps a notebook within minutes at the
#: default horizon (a trial costs ~10 ms at N = 300; notebook 04 runs ~20 trial sequences).
#: papermill's per-notebook wall-clock budget (supercav.studies.notebook_params) bounds the rest.
MAX_TRIALS = 5_000
MAX_DRAWS = 1_000
_TRIALS_WHY = "a trial costs ~10 ms at N = 300 and Case 1 runs ~20 sequences of them"

_QD_WHY = ("Q_d = qd I scales the compensation of eq. (52); the paper uses |qd| = 1, and far from it the GI "
           "iterates over- or underflow")
_LQR_WHY = "LQR weights beyond 1e6 of each other make control.dlqr ill-conditioned"

SCENARIO_SECTIONS: dict[str, tuple[Field, ...]] = {
    "meta": META_FIELDS + (Field("vehicle_file", None, "str", check=non_empty(),
                                 doc="vehicle parameter file, relative to the repository root"),),
    "sampling": (
        Field("dt", "s", check=plausible(1e-4, 0.5, "s", "the ~1.7 Hz pitch mode needs more "
                                           "than one sample per period; below 0.1 ms N explodes",
                                           positive),
              doc="sample time of the ZOH discretisation"),
        Field("horizon", "s", check=plausible(0.0, 60.0, "s", "a manoeuvre of at most a minute; "
                                                "longer trials make the N x N lifted model huge",
                                                positive),
              doc="trial length T, eq. (29)"),
    ),
    "command": (
        Field("shape", None, "str", check=one_of("smooth_pulse", "smooth_step"),
              doc="pitch-rate command profile"),
        Field("amplitude", "rad/s",
              check=plausible(0.0, 1.0, "rad/s", "the model is linearised about a zero trim: a "
                               "pitch rate beyond ~1 rad/s (57 deg/s) leaves its small-angle range",
                               non_zero(), magnitude=True),
              doc="peak commanded pitch rate (non-zero: a zero command leaves nothing to learn)"),
        Field("rise_time", "s", check=plausible(0.0, 60.0, "s", "within the longest horizon",
                                                  positive),
              doc="duration of each smooth transition"),
        Field("hold_time", "s", check=plausible(0.0, 60.0, "s", "within the longest horizon",
                                                  non_negative),
              doc="time held at the peak"),
        Field("start_time", "s", check=plausible(0.0, 60.0, "s", "within the longest horizon",
                                                   non_negative),
              doc="delay before the manoeuvre"),
    ),
    "fin_lqr": (
        Field("q_alpha", "1/rad^2", check=plausible(0.0, 1e6, "1/rad^2", _LQR_WHY, non_negative),
              doc="LQR state weight on alpha"),
        Field("q_pitch_rate", "s^2/rad^2",
              check=plausible(0.0, 1e6, "s^2/rad^2", _LQR_WHY, non_negative),
              doc="LQR state weight on q"),
        Field("r_fin", "1/rad^2", check=plausible(1e-6, 1e6, "1/rad^2", _LQR_WHY, positive),
              doc="LQR weight on the fin deflection"),
    ),
    "ilc": (
        Field("w", "-", check=plausible(1e-12, 1e6, "-", "the gain penalty of eq. (43) against "
                                          "||H e||^2 ~ 1e-2; outside, the gain is 0 or 1/w "
                                          "round-off", positive),
              doc="gain penalty w in eq. (43)"),
        Field("qd", "-", check=plausible(1e-3, 1e3, "-", _QD_WHY, non_zero("Q_d = qd I must be sign-definite",
                                                                        "number"), magnitude=True),
              doc="Q_d = qd * I in eq. (52); its sign fixes the sign convention"),
        Field("qd_scales", "-", "float_list",
              check=each(interval(1e-3, 1e3, what="values", why="multiples of Q_d, within the range of qd"),
                         name_bad=True, first=each(positive, "a list of values that are all > 0")),
              doc="multiples of Q_d compared in Figure 4"),
        Field("mu_fraction", "-", check=interval(0, 1, "()"),
              doc="GI step size as a fraction of the bound (56)"),
        Field("p0", None, "str", check=one_of("zero", "identity"),
              doc="initial compensation matrix P_0"),
        Field("n_trials", None, "int", check=integer_in(1, MAX_TRIALS, _TRIALS_WHY),
              doc="trials in Case 1"),
    ),
    "uncertainty": (
        Field("relative_spread", "-", check=interval(0, 1, "()"),
              doc="entries of A, B, C perturbed uniformly within +- this fraction (< 1: no "
                  "entry may change sign or vanish)"),
        Field("n_draws", None, "int",
              check=integer_in(1, MAX_DRAWS, "each draw builds and runs a perturbed plant"),
              doc="random draws"),
        Field("seed", None, "int",
              check=Check(lambda v: v < 2 ** 63, "a seed < 2**63", first=non_negative),
              doc="seed of numpy's default_rng"),
        Field("bound_small", "-", check=plausible(0.0, 10.0, "-", "a norm of the relative "
                                                    "uncertainty Delta", positive),
              doc="||Delta|| bound of Figure 6 (0.2)"),
        Field("bound_large", "-", check=plausible(0.0, 10.0, "-", "a norm of the relative "
                                                    "uncertainty Delta", positive),
              doc="||Delta|| of Figure 7 (1.2)"),
        Field("n_trials_small", None, "int", check=integer_in(1, MAX_TRIALS, _TRIALS_WHY),
              doc="trials in Figure 6"),
        Field("n_trials_large", None, "int", check=integer_in(1, MAX_TRIALS, _TRIALS_WHY),
              doc="trials in Figure 7"),
    ),
    "validity": (
        Field("small_angle_bound", "rad", check=positive,
              doc="largest |alpha|, |delta_f|, |delta_c| for which a trial counts as inside the "
                  "linearisation about the zero trim; trials beyond it are flagged"),
    ),
    # --- nonlinear-vehicle study (notebook 08, supercav.vehicle.nonlinear) ---------------------
    "nonlinear": (
        Field("alpha_bound", "rad", check=positive,
              doc="domain of the nonlinear model: a trial with |alpha| beyond it has diverged"),
        Field("sigma_alpha", "rad", check=non_negative,
              doc="standard deviation of the initial angle-of-attack error, drawn per trial"),
        Field("sigma_q", "rad/s", check=non_negative,
              doc="standard deviation of the initial pitch-rate error, drawn per trial"),
        Field("delta_c_max", "rad", check=positive,
              doc="cavitator deflection limit |delta_c| <= delta_c_max (plant saturation)"),
        Field("delta_c_rate_max", "rad/s", check=positive,
              doc="cavitator rate limit |d delta_c / dt| <= delta_c_rate_max (plant saturation)"),
    ),
}
SCENARIO_FIELDS = SCENARIO_SECTIONS


@dataclass(frozen=True)
class ScenarioParams:
    """Validated scenario: one mapping per section, plus the file it came from."""

    meta: dict
    sampling: dict
    command: dict
    fin_lqr: dict
    ilc: dict
    uncertainty: dict
    validity: dict = field(default_factory=dict)
    nonlinear: dict = field(default_factory=dict)
    path: str = ""

    def vehicle_path(self, root: str | Path) -> Path:
        """Absolute path of the vehicle file named in ``[meta].vehicle_file``."""
        return Path(root) / self.meta["vehicle_file"]


def scenario_from_dict(raw: dict, where: str = "<dict>") -> ScenarioParams:
    """Build validated :class:`ScenarioParams` from a parsed TOML mapping."""
    out = _validate_sections(raw, SCENARIO_SECTIONS, where)
    _check_scenario_consistency(out, where)
    return ScenarioParams(**out, path=str(where))


def _check_scenario_consistency(out: dict, where: str, command: str = "fit") -> None:
    """Cross-checks between scenario entries (``out``: validated sections).

    ``command``: ``"fit"`` the whole command must fit in the horizon (the file), ``"start"``
    the horizon must end after the command starts, ``"ignore"`` no check of the command
    against the horizon (a set-up whose command is not used, e.g. a step response).
    """
    s = out["sampling"]
    if s["horizon"] < 5 * s["dt"]:
        raise ParameterError(f"{where} [sampling].horizon: expected at least 5 samples "
                             f"(horizon >= 5 dt = {5 * s['dt']} s), got {s['horizon']}")
    ratio = s["horizon"] / s["dt"]
    if ratio > MAX_SAMPLES:
        raise ParameterError(f"{where} [sampling].horizon: expected at most {MAX_SAMPLES} samples "
                             f"(the lifted matrices are N x N), got horizon / dt = {ratio:.6g}")
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ParameterError(f"{where} [sampling].horizon: expected a whole number of samples "
                             f"dt (horizon / dt = {ratio:.12g}; the trial would be cut to "
                             f"{round(ratio)} samples)")
    c = out["command"]
    if command == "start":
        if s["horizon"] <= c["start_time"]:
            raise ParameterError(
                f"{where} [sampling].horizon: expected a horizon longer than the command's "
                f"start_time ({c['start_time']:g} s): a trial that ends before the command "
                f"starts has a zero command and nothing to learn, got {s['horizon']:g}")
    elif command == "fit" and \
            c["start_time"] + 2 * c["rise_time"] + c["hold_time"] > s["horizon"] * (1 + 1e-12):
        raise ParameterError(f"{where} [command]: start_time + 2 rise_time + hold_time must fit "
                             f"in the horizon ({s['horizon']} s)")
    if out["ilc"]["qd"] == 0.0:
        raise ParameterError(f"{where} [ilc].qd: expected a non-zero number (Q_d = qd I must be "
                             "sign-definite), got 0.0")


def override_scenario(scenario: ScenarioParams, changes: dict[str, Any], origin: str, *,
                      command: str = "start") -> ScenarioParams:
    """Return ``scenario`` with some entries replaced, validated exactly like the file.

    Parameters
    ----------
    scenario : ScenarioParams
        A validated scenario.
    changes : dict
        ``{"section.key": value}``, e.g. ``{"sampling.horizon": 1.5}``.
    origin : str
        Where the values come from, for messages (e.g. ``"notebook 04_case1's horizon"``).
    command : {"start", "fit", "ignore"}
        ``"start"``: a shorter horizon may cut the command short (the quick runs do), but it
        must end after the command starts; ``"fit"``: the whole command must fit, as in the
        file; ``"ignore"``: for set-ups that do not use the command.

    Returns
    -------
    ScenarioParams

    Raises
    ------
    ParameterError
        Naming the file, the key, the origin and the expected range.

    Examples
    --------
    >>> from supercav.paths import repo_root
    >>> sc = load_scenario(repo_root() / "data" / "scenarios" / "default.toml")
    >>> override_scenario(sc, {"sampling.horizon": 0.04}, "horizon = 0.04")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    supercav.vehicle.params.ParameterError: .../data/scenarios/default.toml (with horizon = 0.04) [sampling].horizon: expected at least 5 samples ...
    """
    where = f"{scenario.path or '<scenario>'} (with {origin})"
    sections = {name: dict(getattr(scenario, name)) for name in SCENARIO_SECTIONS}
    for dotted, value in changes.items():
        section, _, name = dotted.partition(".")
        fields = {f.name: f for f in SCENARIO_SECTIONS.get(section, ())}
        if name not in fields:
            raise ParameterError(f"{where}: no scenario entry {dotted!r} to override")
        try:
            sections[section][name] = _value_adapter(fields[name]).validate_python(value)
        except ValidationError as exc:
            raise ParameterError(problem(exc, where, prefix=(section, name))) from None
    if command not in ("start", "fit", "ignore"):
        raise ValueError(f"command must be 'start', 'fit' or 'ignore', got {command!r}")
    _check_scenario_consistency(sections, where, command=command)
    return ScenarioParams(**sections, path=scenario.path)


def load_scenario(path: str | Path) -> ScenarioParams:
    """Load and validate a scenario file (see :data:`SCENARIO_SECTIONS` for its keys).

    Parameters
    ----------
    path : str or pathlib.Path
        The scenario TOML file (for example ``data/scenarios/default.toml``).

    Returns
    -------
    ScenarioParams

    Raises
    ------
    ParameterError
        For any missing, unknown, mistyped or out-of-range entry; names file and key.
    """
    path = Path(path)
    return scenario_from_dict(_read_toml(path), where=str(path))
