"""Every input file is read as a regular file of bounded size, its TOML or JSON of bounded nesting.

A FIFO hung every reader forever, ``/dev/zero`` filled the memory and 5,000 nested arrays gave a
``RecursionError`` traceback: the sweep file, a scenario's ``scenario_file`` or ``vehicle_file``, a
plant file (in notebook 10's plan) and the glossary (notebook 07). Each is now one line naming the
file and what it is (exit 2 from the commands), before a byte of it is read. The readers run in a
subprocess with a timeout where the old behaviour was a hang.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from supercav.validation import (MAX_NESTING, InputFileError, load_json, load_toml, nesting_depth,
                                 read_regular_file, text_nesting)

ROOT = Path(__file__).resolve().parents[1]
ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SUPERCAV_ROOT")}
DEEP = "a = " + "[" * 5000 + "]" * 5000 + "\n"
SMOKE = (ROOT / "data" / "sweeps" / "smoke.toml").read_text()
SCENARIO = (ROOT / "data" / "scenarios" / "default.toml").read_text()


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "fifo.toml"
    os.mkfifo(path)
    return path


def run(*argv, timeout=60):
    """``python -m supercav ARGV`` from the repository root; (exit code, stderr)."""
    result = subprocess.run([sys.executable, "-m", "supercav", *map(str, argv)], cwd=ROOT, env=ENV,
                            capture_output=True, text=True, timeout=timeout)
    return result.returncode, result.stderr


def one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


# ------------------------------------------------------------------------ the helpers
def test_read_regular_file_refuses_fifo_device_folder_and_size(tmp_path, fifo):
    for path, kind in ((fifo, "a FIFO"), (Path("/dev/zero"), "a character device"), (tmp_path, "a folder")):
        with pytest.raises(InputFileError, match=f"^{path}: expected a regular file of at most .* got {kind}$"):
            read_regular_file(path)
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 101)
    with pytest.raises(InputFileError, match="at most 100 bytes, got 101 bytes"):
        read_regular_file(big, max_bytes=100)
    assert read_regular_file(big, max_bytes=101) == b"#" * 101
    (tmp_path / "link").symlink_to(big)
    assert read_regular_file(tmp_path / "link", max_bytes=101) == b"#" * 101
    with pytest.raises(InputFileError, match="got a symbolic link"):
        read_regular_file(tmp_path / "link", follow_links=False)


def test_nesting_is_counted_outside_strings_and_comments_and_bounded():
    text = 'a = "[[[[\\"[[" # [[[[\nb = \'\'\'[[[[\'\'\'\nc = [[1], {x = [2]}]\n[t]\n[[u]]\n'
    assert text_nesting(text) == 3 and text_nesting('{"a": "[[\\\\", "b": [[[]]]}', "json") == 4
    assert nesting_depth({"a": [[1], {"x": [2]}]}) == 4 and nesting_depth(3) == 0
    with pytest.raises(InputFileError, match=f"nested at most {MAX_NESTING} deep, got 5000"):
        load_toml("deep.toml", text=DEEP)
    with pytest.raises(InputFileError, match=f"got {MAX_NESTING + 2}"):  # dotted keys nest without brackets
        load_toml("dotted.toml", text="a" + ".a" * (MAX_NESTING + 1) + " = 1\n")
    for shipped in sorted(ROOT.glob("data/**/*.toml")):  # the repository's files are far below the bound
        assert nesting_depth(load_toml(shipped)) <= 4, shipped


def test_deep_json_is_one_line(tmp_path):
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InputFileError, match="nested at most"):
        load_json(tmp_path / "deep.json")


# ------------------------------------------------------------------------ each reader
def test_sweep_file_fifo_dev_zero_and_deep_toml_exit_2(tmp_path, fifo):
    (tmp_path / "deep.toml").write_text(DEEP)
    for path, what in ((fifo, "got a FIFO"), ("/dev/zero", "got a character device"),
                       (tmp_path / "deep.toml", "expected arrays and tables nested at most 32 deep, got 5000")):
        code, stderr = run("sweep", path, "--out", tmp_path / "out")
        assert code == 2 and one_line(stderr) == f"error: {path}: " + (
            what if "nested" in what else f"expected a regular file of at most 1,048,576 bytes, {what}")
    assert not (tmp_path / "out").exists()


def test_scenario_and_vehicle_files_of_a_sweep_that_are_fifos_exit_2(tmp_path, fifo):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(SMOKE.replace('scenario_file = "data/scenarios/default.toml"', f'scenario_file = "{fifo}"'))
    code, stderr = run("sweep", sweep, "--out", tmp_path / "out")
    assert code == 2 and f"[sweep].scenario_file: {fifo}: expected a regular file" in one_line(stderr)
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(SCENARIO.replace('vehicle_file = "data/vehicles/dzielski_kurdila.toml"',
                                         f'vehicle_file = "{fifo}"'))
    assert f'vehicle_file = "{fifo}"' in scenario.read_text()
    sweep.write_text(SMOKE.replace('scenario_file = "data/scenarios/default.toml"', f'scenario_file = "{scenario}"'))
    code, stderr = run("sweep", sweep, "--out", tmp_path / "out")
    assert code == 2 and f"{fifo}: expected a regular file" in one_line(stderr) and "got a FIFO" in stderr


def test_scenario_and_vehicle_loaders_refuse_fifo_and_dev_zero(fifo):
    from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle

    for load in (load_scenario, load_vehicle):
        for path in (fifo, Path("/dev/zero")):
            with pytest.raises(ParameterError, match=f"^{path}: expected a regular file"):
                load(path)


def test_plant_file_fifo_and_dev_zero_are_plant_errors(fifo):
    from supercav.ilc.plants import PlantError, load_plant

    for path, kind in ((fifo, "a FIFO"), (Path("/dev/zero"), "a character device")):
        with pytest.raises(PlantError, match=f"^{path}: expected a regular file .*, got {kind}$"):
            load_plant(path)


def test_a_fifo_plant_file_of_notebook_10_and_a_fifo_glossary_exit_2_before_a_run(tmp_path, fifo):
    """Through papermill's plan (``--quick``: the parameter values are checked before a kernel starts)."""
    from supercav.runner import reproduce as rp

    lines = []
    code = rp.reproduce(tmp_path / "out", quick=True, only="10", repo=ROOT, log=lines.append,
                        error_log=lines.append, notebooks=[_with_plant(str(fifo))])
    assert code == 2 and len(lines) == 1 and "notebook 10_other_plants" in lines[0], lines
    assert lines[0].endswith(f"{fifo}: expected a regular file of at most 1,048,576 bytes, got a FIFO"), lines
    import dataclasses

    from supercav.studies.notebook_params import NOTEBOOKS

    claims = next(n for n in NOTEBOOKS if n.name == "07_claims")
    assert claims.data_files == ("data/glossary.toml",)  # the glossary it reads (absolute: as given)
    lines = []
    code = rp.reproduce(tmp_path / "out", only="07", repo=ROOT, log=lines.append, error_log=lines.append,
                        notebooks=[dataclasses.replace(claims, data_files=(str(fifo),))])
    assert code == 2 and len(lines) == 1 and "notebook 07_claims" in lines[0], lines
    assert lines[0].endswith(f"{fifo}: expected a regular file of at most 1,048,576 bytes, got a FIFO")
    assert not (tmp_path / "out").exists()


def _with_plant(plant: str):
    """Notebook 10 whose --quick values name ``plant`` as its only plant file."""
    import dataclasses

    from supercav.studies.notebook_params import NOTEBOOKS

    nb = next(n for n in NOTEBOOKS if n.name == "10_other_plants")

    class Quick(type(nb)):
        @property
        def quick(self):
            return {**nb.quick, "plant_files": [plant]}

    return Quick(**{f.name: getattr(nb, f.name) for f in dataclasses.fields(nb)})


def test_glossary_fifo_and_deep_toml_are_one_line(tmp_path, fifo):
    from supercav.report.tables import glossary_table

    (tmp_path / "deep.toml").write_text(DEEP)
    for path, what in ((fifo, "got a FIFO"), (tmp_path / "deep.toml", "got 5000")):
        with pytest.raises(InputFileError, match=f"^{path}: .*{what}$"):
            glossary_table(path)
