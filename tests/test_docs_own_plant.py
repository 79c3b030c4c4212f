"""docs/your-own-plant.md works as written: its plant file is valid (and its key table documents every
key the loader knows, with the loader's units), its bad-file lines are what the loader says, and its
Python example prints what the page shows, to the digits shown, and poses the same problem as the file."""

from __future__ import annotations

import contextlib
import io
import re
import typing
import warnings

import numpy as np
import pytest

from supercav.ilc import plants
from supercav.paths import repo_root

DOC = repo_root() / "docs" / "your-own-plant.md"


def block(marker: str) -> str:
    """The fenced block right after ``<!-- own-plant: MARKER -->``."""
    match = re.search(rf"<!-- own-plant: {re.escape(marker)} -->\n```\w+\n(.*?)\n```", DOC.read_text(encoding="utf-8"),
                      re.S)
    assert match, f"{DOC}: no block marked {marker!r}"
    return match.group(1)


@pytest.fixture(scope="module")
def example() -> tuple[dict, str, list]:
    """Run the page's Python example once: its namespace, its stdout and the warnings it raised."""
    namespace, out = {"__name__": "your_own_plant"}, io.StringIO()
    with contextlib.redirect_stdout(out), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        exec(compile(block("python"), str(DOC), "exec"), namespace)
    return namespace, out.getvalue(), caught


@pytest.fixture
def plant_file(tmp_path, monkeypatch):
    """The page's plant file saved where it says, ``scratch/my_plant.toml``, with the working directory at tmp_path."""
    (tmp_path / "scratch").mkdir()
    path = tmp_path / "scratch" / "my_plant.toml"
    path.write_text(block("plant-file") + "\n", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    return path


def test_the_python_example_prints_what_the_page_shows(example):
    _, printed, caught = example
    assert printed.rstrip("\n").split("\n") == block("output").split("\n")
    assert not caught, [str(w.message) for w in caught]  # nothing the page does not show


def test_the_plant_file_is_valid_and_poses_the_examples_problem(plant_file, example):
    spec = plants.load_plant("scratch/my_plant.toml")
    assert (spec.name, spec.domain, spec.numerator, spec.denominator) == (
        "my_process", "continuous", (-1.0, 2.0), (1.0, 3.0, 2.0))
    assert (spec.dt, spec.horizon, spec.amplitude, spec.w, spec.qd, spec.mu_fraction) == (
        0.05, 5.0, 1.0, 1e-8, -1.0, 0.9)
    namespace = dict(example[0])
    exec(compile(block("python-file"), str(DOC), "exec"), namespace)  # load_plant + plant_problem, as the page
    from_python, from_file = example[0]["problem"], namespace["problem"]
    assert (from_file.N, from_file.l) == (from_python.N, from_python.l) == (100, 1)
    np.testing.assert_allclose(from_file.plant.dense(), from_python.plant.dense(), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(from_file.r, from_python.r)
    assert example[0]["ilc"] == {"w": spec.w, "qd": spec.qd, "mu_fraction": spec.mu_fraction}
    alg = namespace["alg"]
    assert (alg.w, alg.Qd_input, alg.mu_fraction) == (spec.w, spec.qd, spec.mu_fraction)


def _units(section_model) -> dict:
    """key -> unit of each ``{ value, unit, source }`` entry of a section model (None for plain keys)."""
    out = {}
    for key, field in section_model.model_fields.items():
        entry = field.annotation
        fields = getattr(entry, "model_fields", {})
        out[key] = typing.get_args(fields["unit"].annotation)[0] if "unit" in fields else None
    return out


def test_the_key_table_documents_every_key_with_its_unit():
    expected = {f"[{section}].{key}": unit for section, field in plants._DOCUMENT.model_fields.items()
                for key, unit in _units(field.annotation).items()}
    section = DOC.read_text(encoding="utf-8").split("## 1. The plant file")[1].split("\n## ")[0]
    rows = re.findall(r"^\| `(\[\w+\]\.\w+)` \|([^|]*)\|", section, re.M)
    documented = {key: unit.strip().strip("`") or None for key, unit in rows}
    assert documented == expected


@pytest.mark.parametrize("edit", [
    ("mu_fraction = { value = 0.9", "mu_fraction = { value = 1.5"),
    ('dt = { value = 0.05, unit = "s"', 'dt = { value = 0.05, unit = "ms"'),
    ("horizon = { value = 5.0", "horizon = { value = 5.01"),
], ids=["mu_fraction", "dt unit", "horizon"])
def test_the_bad_file_lines_are_the_loaders(plant_file, edit):
    text = plant_file.read_text(encoding="utf-8")
    assert text.count(edit[0]) == 1
    plant_file.write_text(text.replace(*edit), encoding="utf-8")
    with pytest.raises(plants.PlantError) as info:
        plants.load_plant("scratch/my_plant.toml")
    assert str(info.value) in block("bad-file").split("\n")
