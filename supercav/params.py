"""Strictly validated TOML parameter files.

Every physical value in ``data/*.toml`` is written as an inline table that carries its
unit and its source::

    speed = { value = 75.0, unit = "m/s", source = "Dzielski & Kurdila (2003) benchmark" }

The loaders here check every file completely: a missing key, an unknown key, a wrong type, a
wrong unit, a non-finite value or a non-physical value (a non-positive mass, length, speed or
inertia, say) raise :class:`ParameterError`, whose message names the file, the key and what
was expected. Nothing downstream ever sees a half-valid parameter set.

Two kinds of file exist:

* vehicle files (``data/vehicles/*.toml``), loaded by :func:`load_vehicle`;
* scenario files (``data/scenarios/*.toml``), loaded by :func:`load_scenario`, which hold
  the design choices the paper leaves open (sample time, horizon, command, weights ...).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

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
]


class ParameterError(ValueError):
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


def _positive(v):
    return None if v > 0 else "a value > 0"


def _non_negative(v):
    return None if v >= 0 else "a value >= 0"


def _negative(v):
    return None if v < 0 else "a value < 0 (signed body coordinate, negative aft of the CG)"


def _open_unit_interval(v):
    return None if 0 < v < 1 else "a value in (0, 1)"


def _non_zero(v):
    return None if v != 0 else "a non-zero value"


def _non_empty(v):
    return None if v.strip() else "a non-empty string"


def _all_positive(vs):
    return None if all(x > 0 for x in vs) else "a list of values that are all > 0"


def _type_ok(kind: str, v: Any) -> bool:
    if kind == "float":
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "str":
        return isinstance(v, str)
    if kind == "bool":
        return isinstance(v, bool)
    if kind == "float_list":
        return (isinstance(v, list) and len(v) > 0
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v))
    raise AssertionError(f"unknown field kind {kind!r}")


_KIND_TEXT = {"float": "a number", "int": "an integer", "str": "a string",
              "bool": "true or false", "float_list": "a non-empty list of numbers"}


def _read_toml(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: parameter file not found")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ParameterError(f"{path}: not valid TOML (nested too deeply to parse)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot be read ({exc})") from None


def _validate_section(raw: Any, fields: tuple[Field, ...], where: str) -> dict[str, Any]:
    """Validate one TOML table against ``fields``; return {name: value}."""
    if not isinstance(raw, dict):
        raise ParameterError(f"{where}: expected a table of parameters, got {type(raw).__name__}")
    known = {f.name for f in fields}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ParameterError(
            f"{where}: unknown key '{unknown[0]}'"
            + (f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else "")
            + f"; expected one of: {', '.join(sorted(known))}")
    out: dict[str, Any] = {}
    for f in fields:
        key = f"{where}.{f.name}"
        if f.name not in raw:
            raise ParameterError(f"{key}: missing key (expected {_KIND_TEXT[f.kind]}"
                                 + (f" in {f.unit}" if f.unit else "") + ")")
        entry = raw[f.name]
        if f.unit is not None:
            if not isinstance(entry, dict):
                raise ParameterError(
                    f"{key}: expected an inline table {{ value = ..., unit = \"{f.unit}\", "
                    f"source = \"...\" }}, got {type(entry).__name__}")
            extra = sorted(set(entry) - {"value", "unit", "source", "note"})
            if extra:
                raise ParameterError(f"{key}: unknown field '{extra[0]}' "
                                     "(allowed: value, unit, source, note)")
            for sub in ("value", "unit", "source"):
                if sub not in entry:
                    raise ParameterError(f"{key}: missing '{sub}'")
            if entry["unit"] != f.unit:
                raise ParameterError(f"{key}: unit must be \"{f.unit}\", got \"{entry['unit']}\"")
            if not isinstance(entry["source"], str) or not entry["source"].strip():
                raise ParameterError(f"{key}: 'source' must be a non-empty string "
                                     "(a citation, or 'derived: how', or 'chosen: why')")
            if "note" in entry and not isinstance(entry["note"], str):
                raise ParameterError(f"{key}: 'note' must be a string, got "
                                     f"{type(entry['note']).__name__} {entry['note']!r}")
            value = entry["value"]
        else:
            value = entry
        if not _type_ok(f.kind, value):
            raise ParameterError(f"{key}: expected {_KIND_TEXT[f.kind]}, got "
                                 f"{type(value).__name__} {value!r}")
        if f.kind == "float":
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(f"{key}: expected a finite number, got {value!r}")
        if f.kind == "float_list":
            value = [float(x) for x in value]
            if not all(math.isfinite(x) for x in value):
                raise ParameterError(f"{key}: expected finite numbers, got {value!r}")
        if f.check is not None:
            problem = f.check(value)
            if problem:
                raise ParameterError(f"{key}: expected {problem}, got {value!r}")
        out[f.name] = value
    return out


def _validate_sections(raw: Any, sections: dict[str, tuple[Field, ...]], where: str) -> dict[str, dict]:
    """Validate a whole document: exactly the given sections, each against its fields."""
    if not isinstance(raw, dict):
        raise ParameterError(f"{where}: expected a TOML document")
    unknown = sorted(set(raw) - set(sections))
    if unknown:
        raise ParameterError(f"{where}: unknown section [{unknown[0]}]; expected sections: "
                             + ", ".join(f"[{s}]" for s in sections))
    out = {}
    for name, fields in sections.items():
        if name not in raw:
            raise ParameterError(f"{where}: missing section [{name}]")
        out[name] = _validate_section(raw[name], fields, f"{where} [{name}]")
    return out


# --------------------------------------------------------------------------------------
# vehicle
# --------------------------------------------------------------------------------------
META_FIELDS = (
    Field("name", None, "str", doc="short name of the parameter set"),
    Field("description", None, "str", doc="what the set is and where it comes from"),
)

VEHICLE_FIELDS = (
    Field("water_density", "kg/m^3", check=_positive, doc="rho, liquid density"),
    Field("speed", "m/s", check=_positive, doc="u, forward speed (constant, u_dot = 0)"),
    Field("vehicle_length", "m", check=_positive, doc="L, body length"),
    Field("vehicle_radius", "m", check=_positive, doc="R, radius of the cylindrical body"),
    Field("cavitator_radius", "m", check=_positive, doc="R_n, disk cavitator radius (d_c = 2 R_n)"),
    Field("mass", "kg", check=_positive, doc="m, vehicle mass"),
    Field("pitch_inertia", "kg m^2", check=_positive, doc="I_yy about the centre of gravity"),
    Field("cavitator_arm", "m", check=_positive,
          doc="l_c (the paper's I_c), distance CG -> cavitator, cavitator ahead of the CG"),
    Field("fin_position", "m", check=_negative,
          doc="x_fin, signed body x coordinate of the fins (negative: aft of the CG)"),
    Field("cavity_number", "-", check=_positive, doc="sigma, eq. (1)"),
    Field("k1", "-", check=_positive, doc="C_D = k1 - k2 alpha_c^2, eq. (21)"),
    Field("k2", "1/rad^2", check=_non_negative, doc="eq. (21)"),
    Field("k3", "1/rad", check=_positive, doc="C_L = -k3 alpha_c, eq. (21)"),
    Field("fin_effectiveness", "-", check=_positive,
          doc="n: fin normal-force slope as a multiple of the cavitator's (k1 qbar A_c)"),
)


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


def vehicle_from_dict(raw: dict, where: str = "<dict>") -> VehicleParams:
    """Build validated :class:`VehicleParams` from a parsed TOML mapping."""
    sections = _validate_sections(raw, {"meta": META_FIELDS, "vehicle": VEHICLE_FIELDS}, where)
    meta, veh = sections["meta"], sections["vehicle"]
    if veh["cavitator_radius"] >= veh["vehicle_radius"]:
        raise ParameterError(f"{where} [vehicle].cavitator_radius: expected a value smaller than "
                             f"vehicle_radius ({veh['vehicle_radius']}), got {veh['cavitator_radius']}")
    if veh["cavitator_arm"] + abs(veh["fin_position"]) > veh["vehicle_length"] * (1 + 1e-9):
        raise ParameterError(f"{where} [vehicle].cavitator_arm: cavitator_arm + |fin_position| "
                             f"must not exceed vehicle_length ({veh['vehicle_length']} m)")
    sources = {k: raw["vehicle"][k]["source"] for k in veh}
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
    >>> from supercav.params import load_vehicle
    >>> v = load_vehicle("data/vehicles/dzielski_kurdila.toml")  # doctest: +SKIP
    >>> round(v.mass, 2)  # doctest: +SKIP
    22.7
    """
    path = Path(path)
    return vehicle_from_dict(_read_toml(path), where=str(path))


# --------------------------------------------------------------------------------------
# scenario (design choices the paper leaves open)
# --------------------------------------------------------------------------------------
def _choice(*allowed):
    def check(v):
        return None if v in allowed else "one of " + ", ".join(repr(a) for a in allowed)
    return check


def _int_at_least(n):
    def check(v):
        return None if v >= n else f"an integer >= {n}"
    return check


#: Largest number of samples horizon / dt a scenario may ask for (dense N x N lifted matrices).
MAX_SAMPLES = 20_000

SCENARIO_SECTIONS: dict[str, tuple[Field, ...]] = {
    "meta": META_FIELDS + (Field("vehicle_file", None, "str", check=_non_empty,
                                 doc="vehicle parameter file, relative to the repository root"),),
    "sampling": (
        Field("dt", "s", check=_positive, doc="sample time of the ZOH discretisation"),
        Field("horizon", "s", check=_positive, doc="trial length T, eq. (29)"),
    ),
    "command": (
        Field("shape", None, "str", check=_choice("smooth_pulse", "smooth_step"),
              doc="pitch-rate command profile"),
        Field("amplitude", "rad/s", check=_non_zero,
              doc="peak commanded pitch rate (non-zero: a zero command leaves nothing to learn)"),
        Field("rise_time", "s", check=_positive, doc="duration of each smooth transition"),
        Field("hold_time", "s", check=_non_negative, doc="time held at the peak"),
        Field("start_time", "s", check=_non_negative, doc="delay before the manoeuvre"),
    ),
    "fin_lqr": (
        Field("q_alpha", "1/rad^2", check=_non_negative, doc="LQR state weight on alpha"),
        Field("q_pitch_rate", "s^2/rad^2", check=_non_negative, doc="LQR state weight on q"),
        Field("r_fin", "1/rad^2", check=_positive, doc="LQR weight on the fin deflection"),
    ),
    "ilc": (
        Field("w", "-", check=_positive, doc="gain penalty w in eq. (43)"),
        Field("qd", "-", doc="Q_d = qd * I in eq. (52); its sign fixes the sign convention"),
        Field("qd_scales", "-", "float_list", check=_all_positive,
              doc="multiples of Q_d compared in Figure 4"),
        Field("mu_fraction", "-", check=_open_unit_interval,
              doc="GI step size as a fraction of the bound (56)"),
        Field("p0", None, "str", check=_choice("zero", "identity"),
              doc="initial compensation matrix P_0"),
        Field("n_trials", None, "int", check=_int_at_least(1), doc="trials in Case 1"),
    ),
    "uncertainty": (
        Field("relative_spread", "-", check=_open_unit_interval,
              doc="entries of A, B, C perturbed uniformly within +- this fraction (< 1: no "
                  "entry may change sign or vanish)"),
        Field("n_draws", None, "int", check=_int_at_least(1), doc="random draws"),
        Field("seed", None, "int", check=_non_negative, doc="seed of numpy's default_rng"),
        Field("bound_small", "-", check=_positive, doc="||Delta|| bound of Figure 6 (0.2)"),
        Field("bound_large", "-", check=_positive, doc="||Delta|| of Figure 7 (1.2)"),
        Field("n_trials_small", None, "int", check=_int_at_least(1), doc="trials in Figure 6"),
        Field("n_trials_large", None, "int", check=_int_at_least(1), doc="trials in Figure 7"),
    ),
    "validity": (
        Field("small_angle_bound", "rad", check=_positive,
              doc="largest |alpha|, |delta_f|, |delta_c| for which a trial counts as inside the "
                  "linearisation about the zero trim; trials beyond it are flagged"),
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
    path: str = ""

    def vehicle_path(self, root: str | Path) -> Path:
        """Absolute path of the vehicle file named in ``[meta].vehicle_file``."""
        return Path(root) / self.meta["vehicle_file"]


def scenario_from_dict(raw: dict, where: str = "<dict>") -> ScenarioParams:
    """Build validated :class:`ScenarioParams` from a parsed TOML mapping."""
    out = _validate_sections(raw, SCENARIO_SECTIONS, where)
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
    if c["start_time"] + 2 * c["rise_time"] + c["hold_time"] > s["horizon"] * (1 + 1e-12):
        raise ParameterError(f"{where} [command]: start_time + 2 rise_time + hold_time must fit "
                             f"in the horizon ({s['horizon']} s)")
    if out["ilc"]["qd"] == 0.0:
        raise ParameterError(f"{where} [ilc].qd: expected a non-zero number (Q_d = qd I must be "
                             "sign-definite), got 0.0")
    return ScenarioParams(**out, path=str(where))


def load_scenario(path: str | Path) -> ScenarioParams:
    """Load and validate a scenario file (see :data:`SCENARIO_SECTIONS` for its keys).

    Raises
    ------
    ParameterError
        For any missing, unknown, mistyped or out-of-range entry; names file and key.
    """
    path = Path(path)
    return scenario_from_dict(_read_toml(path), where=str(path))
