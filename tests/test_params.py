"""Parameter files: the shipped files are valid and consistent, bad files give clear errors."""

import math
import re
import tomllib

import pytest

from supercav.vehicle.geometry import cone_cylinder_mass_properties
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle, VEHICLE_FIELDS

from conftest import ROOT, VEHICLE_FILE


def test_vehicle_file_loads_with_units_and_sources(vehicle):
    assert vehicle.speed == 75.0
    for f in VEHICLE_FIELDS:
        assert vehicle.sources[f.name].strip(), f.name


def test_derived_entries_match_geometry(vehicle):
    """mass, inertia, arms in the file are what the cone+cylinder derivation gives."""
    p = cone_cylinder_mass_properties(vehicle.vehicle_radius, vehicle.vehicle_length,
                                      2.0 * vehicle.water_density)
    assert vehicle.mass == pytest.approx(p.mass, rel=1e-9)
    assert vehicle.pitch_inertia == pytest.approx(p.pitch_inertia, rel=1e-9)
    assert vehicle.cavitator_arm == pytest.approx(p.cg_from_nose, rel=1e-12)
    assert -vehicle.fin_position == pytest.approx(vehicle.vehicle_length - p.cg_from_nose, rel=1e-12)
    # closed forms quoted in the notes: m = (7/9) 2 rho pi R^2 L, x_cg = 17 L / 28
    assert p.mass == pytest.approx(7 / 9 * 2000 * math.pi * 0.0508 ** 2 * 1.8, rel=1e-10)
    assert p.cg_from_nose == pytest.approx(17 * 1.8 / 28, rel=1e-12)


def test_paper_coefficients(vehicle):
    assert vehicle.k2 == pytest.approx(0.0002 * (180 / math.pi) ** 2, rel=1e-14)  # eq. (23)
    assert vehicle.k3 == pytest.approx(0.0126 * (180 / math.pi), rel=1e-14)


def _write(tmp_path, text, name="v.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _vehicle_text():
    return VEHICLE_FILE.read_text()


def _replace_line(text, key, new_line):
    lines = text.splitlines()
    out = [new_line if re.match(rf"^{key}\s*=", ln) else ln for ln in lines]
    assert out != lines, key
    return "\n".join(out) + "\n"


def _drop_line(text, key):
    return "\n".join(ln for ln in text.splitlines() if not re.match(rf"^{key}\s*=", ln)) + "\n"


BAD_VEHICLE_CASES = [
    ("missing key", lambda t: _drop_line(t, "speed"),
     r"\[vehicle\]\.speed: missing key; expected the keys: water_density, speed, vehicle_length, "),
    ("unknown key", lambda t: t + 'colour = { value = 1.0, unit = "-", source = "x" }\n',
     r"\[vehicle\]\.colour: unknown key; expected the keys: water_density, speed, .*, fin_effectiveness$"),
    ("wrong type", lambda t: _replace_line(t, "mass", 'mass = { value = "heavy", unit = "kg", source = "x" }'),
     r"\[vehicle\]\.mass: expected a valid number, got str 'heavy'$"),
    ("bool is not a number", lambda t: _replace_line(t, "mass", 'mass = { value = true, unit = "kg", source = "x" }'),
     r"\[vehicle\]\.mass: expected a valid number, got bool True$"),
    ("non-finite", lambda t: _replace_line(t, "pitch_inertia", 'pitch_inertia = { value = nan, unit = "kg m^2", source = "x" }'),
     r"\[vehicle\]\.pitch_inertia: expected a finite number, got nan$"),
    ("infinite", lambda t: _replace_line(t, "speed", 'speed = { value = inf, unit = "m/s", source = "x" }'),
     r"\[vehicle\]\.speed: expected a finite number, got inf$"),
    ("non-positive mass", lambda t: _replace_line(t, "mass", 'mass = { value = 0.0, unit = "kg", source = "x" }'),
     r"\.mass: expected a value > 0, got 0.0"),
    ("negative length", lambda t: _replace_line(t, "vehicle_length", 'vehicle_length = { value = -1.8, unit = "m", source = "x" }'),
     r"\.vehicle_length: expected a value > 0"),
    ("negative speed", lambda t: _replace_line(t, "speed", 'speed = { value = -75.0, unit = "m/s", source = "x" }'),
     r"\.speed: expected a value > 0"),
    ("non-positive inertia", lambda t: _replace_line(t, "pitch_inertia", 'pitch_inertia = { value = -3.9, unit = "kg m^2", source = "x" }'),
     r"\.pitch_inertia: expected a value > 0"),
    ("fin ahead of CG", lambda t: _replace_line(t, "fin_position", 'fin_position = { value = 0.7, unit = "m", source = "x" }'),
     r"\.fin_position: expected a value < 0"),
    ("wrong unit", lambda t: _replace_line(t, "speed", 'speed = { value = 75.0, unit = "km/h", source = "x" }'),
     r"\[vehicle\]\.speed\.unit: expected 'm/s', got 'km/h'$"),
    ("no source", lambda t: _replace_line(t, "speed", 'speed = { value = 75.0, unit = "m/s" }'),
     r"\[vehicle\]\.speed\.source: missing key; expected the keys: value, unit, source, note$"),
    ("blank source", lambda t: _replace_line(t, "speed", 'speed = { value = 75.0, unit = "m/s", source = " " }'),
     r"\[vehicle\]\.speed\.source: expected a non-empty string \(a citation, 'derived: how' or 'chosen: why'\), "
     r"got ' '$"),
    ("no value", lambda t: _replace_line(t, "speed", 'speed = { unit = "m/s", source = "x" }'),
     r"\[vehicle\]\.speed\.value: missing key; expected the keys: value, unit, source, note$"),
    ("unknown field in an entry", lambda t: _replace_line(t, "speed", 'speed = { value = 75.0, unit = "m/s", source = "x", '
                                                                       'colour = 1 }'),
     r"\[vehicle\]\.speed\.colour: unknown key; expected the keys: value, unit, source, note$"),
    ("bare number", lambda t: _replace_line(t, "speed", "speed = 75.0"),
     r'\[vehicle\]\.speed: expected an inline table \{ value = \.\.\., unit = "m/s", source = "\.\.\." \}, '
     r"got float 75\.0$"),
    ("not TOML", lambda t: t + "this is = = not toml\n", r"not valid TOML"),
    ("missing section", lambda t: t.replace("[meta]", "[metadata]"),
     r"\[metadata\]: unknown section; expected the sections: meta, vehicle$"),
    ("section not a table", lambda t: t.replace("[meta]", "[[meta]]"),
     r"\[meta\]: expected a table of parameters, got list \[\{'name': .*\.\.\.$"),  # the value cut short
]


@pytest.mark.parametrize("label,mutate,pattern", BAD_VEHICLE_CASES, ids=[c[0] for c in BAD_VEHICLE_CASES])
def test_bad_vehicle_file_names_file_and_key(tmp_path, label, mutate, pattern):
    path = _write(tmp_path, mutate(_vehicle_text()))
    with pytest.raises(ParameterError, match=pattern) as info:
        load_vehicle(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="parameter file not found"):
        load_vehicle(tmp_path / "nope.toml")


def test_the_first_problem_in_the_file_is_the_one_reported(tmp_path):
    """File order, not the fields' declared order nor pydantic's (which puts unknown keys last)."""
    text = _replace_line(_vehicle_text(), "speed", 'speed = { value = -75.0, unit = "m/s", source = "x" }')
    text = _replace_line(text, "mass", 'mass = { value = "heavy", unit = "kg", source = "x" }')
    lines = text.splitlines()
    speed = next(i for i, ln in enumerate(lines) if ln.startswith("speed"))
    mass = next(i for i, ln in enumerate(lines) if ln.startswith("mass"))
    assert speed < mass
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.speed: expected a value > 0, got -75\.0$"):
        load_vehicle(_write(tmp_path, text))
    lines.insert(speed, lines.pop(mass))  # mass now before speed in the file (declared after it)
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.mass: expected a valid number, got str 'heavy'$"):
        load_vehicle(_write(tmp_path, "\n".join(lines) + "\n"))
    vehicle_line = lines.index("[vehicle]")  # an unknown key before them comes first, one after them last
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.colour: unknown key; expected the keys: "):
        load_vehicle(_write(tmp_path, "\n".join(lines[:vehicle_line + 1] + ["colour = 1"] + lines[vehicle_line + 1:])))
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.mass: expected a valid number"):
        load_vehicle(_write(tmp_path, "\n".join(lines + ["colour = 1"])))
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.mass: expected a valid number"):  # missing: after
        load_vehicle(_write(tmp_path, _drop_line("\n".join(lines), "k1")))


def test_an_override_names_the_entry_and_the_list_item():
    from supercav.vehicle.params import override_scenario
    scenario = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    where = re.escape(f"{scenario.path} (with a test) [ilc].qd_scales[1]")
    with pytest.raises(ParameterError, match=f"^{where}: expected a valid number, got str 'x'$"):
        override_scenario(scenario, {"ilc.qd_scales": [1.0, "x"]}, "a test")
    with pytest.raises(ParameterError, match=f"^{where}: expected a finite number, got nan$"):
        override_scenario(scenario, {"ilc.qd_scales": [1.0, math.nan]}, "a test")
    with pytest.raises(ParameterError, match=r"\(with a test\) \[ilc\]\.n_trials: expected a valid integer, got float 2\.0$"):
        override_scenario(scenario, {"ilc.n_trials": 2.0}, "a test")


def test_a_document_that_is_not_a_table_is_one_line():
    from supercav.vehicle.params import vehicle_from_dict
    with pytest.raises(ParameterError, match=r"^doc: expected a TOML document, got list \[1\]$"):
        vehicle_from_dict([1], "doc")
    with pytest.raises(ParameterError, match=r"^doc \[meta\]: expected a table of parameters, got int 3$"):
        vehicle_from_dict({"meta": 3, "vehicle": {}}, "doc")
