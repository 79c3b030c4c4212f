"""Issue 11: "all or nothing" in every failure mode, clean errors for unusable output folders.

Every case of the issue is a test here; each snapshot-compares the output folder before and
after (bytes *and* modes) where the run must not change it.

Permission cases need a user that chmod restricts. As root (CI), they run ``tests/fault_run.py``
in a subprocess under uid/gid 65534 with ``setpriv`` and skip (saying so) only if ``setpriv`` is
missing; as an ordinary user they run the same subprocess directly. The other cases are
root-safe: a path component that is a regular file, a folder where a file goes, fault
injection by monkeypatching.
"""

import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from conftest import Capture
from supercav.runner import reproduce as rp
from supercav.runner import summary
from supercav.runner import staging

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
sys.path.insert(0, str(FIXTURES))
import fixture_specs  # noqa: E402,F401

from test_reproduce import NB_A, NB_B, _old_ab, fake_execute  # noqa: E402

NOBODY = 65534
IS_ROOT = os.geteuid() == 0


def tree_state(root):
    """Bytes and mode of every file, mode of every folder, below ``root`` (dot entries too)."""
    state = {}
    for path in sorted(Path(root).rglob("*")):
        rel = path.relative_to(root).as_posix()
        st = path.lstat()
        state[rel] = (stat.S_IMODE(st.st_mode),
                      path.read_bytes() if stat.S_ISREG(st.st_mode) else None)
    return state


def staging_dirs(out):
    return list(Path(out).glob(staging.STAGING_PREFIX + "*"))


# --------------------------------------------------------------------------- unprivileged runs


@pytest.fixture
def workdir():
    """A folder an unprivileged uid can reach (pytest's tmp_path is private to root)."""
    path = Path(tempfile.mkdtemp(prefix="supercav-i11-"))
    path.chmod(0o755)
    yield path
    subprocess.run(["chmod", "-R", "u+rwx", str(path)], check=False)
    shutil.rmtree(path, ignore_errors=True)


def _give_to_runner(path):
    """Make the subprocess's user own ``path`` (as root: uid 65534), recursively."""
    if IS_ROOT:
        for folder, dirs, files in os.walk(path):
            for name in [folder, *(os.path.join(folder, n) for n in [*dirs, *files])]:
                os.lchown(name, NOBODY, NOBODY)


UNPRIVILEGED = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
_ENV = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "HOME": "/tmp", "MPLBACKEND": "Agg"}


def _unprivileged_python_problem():
    """Why uid 65534 cannot run this interpreter with supercav (None if it can)."""
    if shutil.which("setpriv") is None:
        return "running as root and setpriv is missing: chmod cannot restrict root"
    # the modules tests/fault_run.py needs (a venv that uid 65534 cannot read runs as another
    # Python without them: skip with that reason rather than fail)
    probe = subprocess.run([*UNPRIVILEGED, sys.executable, "-c", "import supercav.runner.reproduce, nbclient, papermill"],
                           capture_output=True, text=True, timeout=60, env=_ENV, cwd=str(ROOT))
    if probe.returncode != 0:
        return ("running as root and uid 65534 cannot run this interpreter: "
                + (probe.stderr.strip().splitlines() or ["?"])[-1])
    return None


def run_unprivileged(out, outputs=None):
    """Run tests/fault_run.py into ``out`` as a user that permissions restrict."""
    args = {"out": str(out), **({"outputs": outputs} if outputs is not None else {})}
    command = [sys.executable, str(ROOT / "tests" / "fault_run.py"), json.dumps(args)]
    if IS_ROOT:
        if not hasattr(run_unprivileged, "problem"):
            run_unprivileged.problem = _unprivileged_python_problem()
        if run_unprivileged.problem:
            pytest.skip(run_unprivileged.problem)
        command = [*UNPRIVILEGED, *command]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, env=_ENV, cwd="/")


def _previous_run(out):
    """An output folder as a previous run of tests/fault_run.py leaves it, plus a user file."""
    for rel in ["tables/fx_a.csv", "figures/fx_a.png", "notebooks/nb_ok_a.ipynb", "README.md",
                "tables/user_notes.txt"]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"old " + rel.encode() + b"\n")


def test_unwritable_sub_folder_is_refused_before_running_and_changes_nothing(workdir):
    out = workdir / "OUT"
    _previous_run(out)
    _give_to_runner(out)
    (out / "figures").chmod(0o555)
    before = tree_state(out)
    result = run_unprivileged(out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --out ")
    assert f"{out / 'figures'} is not writable (the run replaces it, to update figures/fx_a.png)" \
        in lines[0]
    assert tree_state(out) == before


def test_unwritable_output_folder_and_parent_exit_2_naming_the_path(workdir):
    out = workdir / "OUT"
    _previous_run(out)
    _give_to_runner(out)
    out.chmod(0o555)
    before = tree_state(out)
    result = run_unprivileged(out)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert f"error: --out {out} is not writable" in result.stderr
    assert tree_state(out) == before
    # a new output folder whose parent the user cannot write (workdir belongs to root)
    if IS_ROOT:
        result = run_unprivileged(workdir / "new" / "out")
        assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
        assert f"--out {workdir / 'new' / 'out'}: cannot be created, {workdir} is not writable" \
            in result.stderr
        assert not (workdir / "new").exists()


def test_read_only_files_and_target_files_are_replaced_keeping_their_modes(workdir):
    out = workdir / "OUT"
    _previous_run(out)
    _give_to_runner(out)
    for path in out.rglob("*"):
        if path.is_file():
            path.chmod(0o444)
    result = run_unprivileged(out)
    assert result.returncode == 0, result.stderr
    after = tree_state(out)
    assert after["figures/fx_a.png"] == (0o444, b"new figures/fx_a.png\n")
    assert after["tables/fx_a.csv"] == (0o444, b"new tables/fx_a.csv\n")
    assert after["tables/user_notes.txt"] == (0o444, b"old tables/user_notes.txt\n")
    assert after["README.md"][1].startswith(b"# Reproduction report")
    assert not staging_dirs(out)
    # and again (the staging copies of 0444 files must stay writable for the notebook)
    assert run_unprivileged(out).returncode == 0


def test_read_only_folders_the_run_does_not_touch_survive_and_staging_is_removed(workdir):
    out = workdir / "OUT"
    _previous_run(out)
    (out / "figures" / "sub").mkdir()
    (out / "figures" / "sub" / "keep.png").write_bytes(b"mine\n")
    _give_to_runner(out)
    for folder in (out / "figures" / "sub", out / "figures"):
        for path in folder.iterdir():
            path.chmod(0o444) if path.is_file() else None
        folder.chmod(0o555)
    (out / "tables" / "ro").mkdir()
    (out / "tables" / "ro" / "old.csv").write_bytes(b"old\n")
    _give_to_runner(out / "tables" / "ro")
    (out / "tables" / "ro").chmod(0o555)  # below a folder the run replaces: moved with it
    before = tree_state(out)
    result = run_unprivileged(out, outputs=["tables/fx_a.csv"])
    assert result.returncode == 0, result.stderr
    after = tree_state(out)
    changed = sorted(rel for rel in {*before, *after} if before.get(rel) != after.get(rel))
    assert changed == ["README.md", "notebooks/nb_ok_a.ipynb", "tables/fx_a.csv"], changed
    assert not staging_dirs(out)  # removed although it held copies of read-only folders


def test_read_only_files_in_process_keep_their_modes(tmp_path, monkeypatch):
    """The same as root, in process: modes are carried over to the new tree."""
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    (out / "tables" / "fx_a.csv").chmod(0o444)
    (out / "tables" / "unrelated.csv").chmod(0o400)
    assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=Capture()) == 0
    assert stat.S_IMODE((out / "tables" / "fx_a.csv").stat().st_mode) == 0o444
    assert stat.S_IMODE((out / "tables" / "unrelated.csv").stat().st_mode) == 0o400
    assert (out / "tables" / "fx_a.csv").read_text() == "new tables/fx_a.csv\n"


# --------------------------------------------------------------------------- summary failures


def test_non_utf8_table_is_shown_as_a_note_and_every_run_succeeds(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    (out / "tables" / "notes.md").write_bytes(b"caf\xe9 \xff\n")  # linked from the summary
    (out / "tables" / "my_errata.md").write_bytes(b"**caf\xe9**\n\xff\n")  # shown inline
    (out / "tables" / "my_errata.csv").write_bytes(b"a\n\xff\n")
    for _ in range(2):
        err = Capture()
        assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 0, err.text
        summary = (out / "README.md").read_text()
        assert "tables/notes.md" in summary
        assert "(`tables/my_errata.md` is not shown: it is not UTF-8 text" in summary
        assert (out / "tables" / "notes.md").read_bytes() == b"caf\xe9 \xff\n"
        assert not (out / rp.COMMIT_MARKER).exists() and not staging_dirs(out)


def test_a_failing_summary_leaves_out_dir_byte_identical(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte")

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    monkeypatch.setattr(summary, "render_summary", broken)
    out = tmp_path / "reports"
    _old_ab(out)
    before = tree_state(out)
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=err) == 1
    assert len(err.lines) == 1 and "cannot build the summary in the staging folder" in err.text
    assert tree_state(out) == before


def test_readme_that_is_a_folder_exits_2_before_running(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"nb_ok_a": "no such action"}))
    out = tmp_path / "reports"
    _old_ab(out)
    (out / "README.md").unlink()
    (out / "README.md").mkdir()
    (out / "README.md" / "keep.txt").write_text("mine\n")
    before = tree_state(out)
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 2
    assert len(err.lines) == 1
    assert f"{out / 'README.md'} is a folder where the run writes the file README.md" in err.text
    assert tree_state(out) == before


# --------------------------------------------------------------------------- output locations


def test_out_below_a_regular_file_exits_2_with_one_line(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder\n")
    assert rp.main(["--only", "07", "--out", str(afile / "sub" / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: --out {afile / 'sub' / 'out'}: cannot be created, {afile} is a file, "
                   "not a folder"]
    assert afile.read_text() == "not a folder\n"


def test_only_empty_is_an_error(tmp_path, capsys):
    for only in ([""], ["04,"], [" "]):
        assert rp.main([*(f"--only={o}" for o in only), "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--only: empty notebook name" in err[0]
    assert not (tmp_path / "r").exists()


def test_symbolic_link_in_out_dir_exits_2(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    (out / "data").symlink_to(tmp_path)
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 2
    assert f"{out / 'data'} is a symbolic link" in err.text


# --------------------------------------------------------------------------- interrupts, races


def test_sigint_during_the_pre_commit_checks_is_one_line_rc_1(tmp_path, monkeypatch):
    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    monkeypatch.setattr(rp, "_check_before_swap", interrupted)
    out = tmp_path / "reports"
    _old_ab(out)
    before = tree_state(out)
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=err) == 1
    assert err.lines == [f"error: interrupted; nothing was changed in {out}; README.md not updated"]
    assert tree_state(out) == before


@pytest.mark.parametrize("when", ["start", "commit"])
def test_a_file_vanishing_during_a_snapshot_is_one_line_rc_1(tmp_path, monkeypatch, when):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    victim = out / "tables" / "unrelated.csv"
    real_lstat = os.lstat
    calls = {"n": 0}

    def lstat(path, *args, **kwargs):
        if Path(path) == victim:
            calls["n"] += 1
            if (when == "start" and calls["n"] == 2) or (when == "commit" and calls["n"] == 4):
                raise FileNotFoundError(2, "No such file or directory", str(path))
        return real_lstat(path, *args, **kwargs)

    monkeypatch.setattr(staging.os, "lstat", lstat)
    before = tree_state(out)
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1
    assert len(err.lines) == 1, err.lines
    assert f"{victim} vanished while it was being read" in err.text
    monkeypatch.undo()
    assert tree_state(out) == before and not staging_dirs(out)


def test_stale_staging_of_dead_runs_is_removed_live_ones_are_kept(tmp_path, monkeypatch):
    import fcntl

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    dead = out / (staging.STAGING_PREFIX + "dead")
    (dead / "kernel").mkdir(parents=True)
    (dead / "kernel" / "kernel-1.json").write_text('{"key": "secret"}')
    (dead / "owner.json").write_text('{"pid": 999999999, "host": "h", "started": "t"}')
    live = out / (staging.STAGING_PREFIX + "live")
    live.mkdir()
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        err = Capture()
        assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 0
    finally:
        os.close(fd)
    assert not dead.exists() and live.is_dir()
    assert f"removed the staging folder {dead} left by pid 999999999 on h" in err.text
    paths = ["reports/.reproduce-staging-x1/tree/a.csv", "reports/.regeneration-in-progress"]
    assert {".reproduce-staging-*/", ".regeneration-in-progress"} <= set(
        (ROOT / ".gitignore").read_text().splitlines())
    if shutil.which("git") and (ROOT / ".git").exists():
        ignored = subprocess.run(["git", "check-ignore", *paths], cwd=ROOT, capture_output=True,
                                 text=True)
        assert ignored.stdout.split() == paths


@pytest.mark.notebook
def test_kernel_connection_file_lives_in_staging_and_is_removed(tmp_path, monkeypatch):
    seen = []
    real_class = rp._kernel_manager_class

    def recording_class(env, cwd, connection_dir=None):
        base = real_class(env, cwd, connection_dir)

        class Recording(base):
            async def start_kernel(self, **kw):
                await super().start_kernel(**kw)
                seen.append(Path(self.connection_file))

        return Recording

    monkeypatch.setattr(rp, "_kernel_manager_class", recording_class)
    out = tmp_path / "reports"
    assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=Capture()) == 0
    (connection,) = seen
    assert connection.parent.name == "kernel" and connection.parent.parent.parent == out
    assert connection.parent.parent.name.startswith(staging.STAGING_PREFIX)
    assert not connection.exists() and not staging_dirs(out)


# --------------------------------------------------------------------------- absurd physics

VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"
SCENARIO_FILE = ROOT / "data" / "scenarios" / "default.toml"


def _with_value(path, key, value, tmp_path, source=None):
    """Copy of a parameter file with ``key``'s value (and optionally its source) replaced."""
    import re

    lines = []
    for line in path.read_text().splitlines():
        if re.match(rf"^{key}\s*=", line):
            line = re.sub(r"value = [^,]+,", f"value = {value},", line, count=1)
            if source is not None:
                line = re.sub(r'source = "[^"]*"', f'source = "{source}"', line, count=1)
        lines.append(line)
    target = tmp_path / path.name
    target.write_text("\n".join(lines) + "\n")
    return target


ABSURD_VEHICLES = [
    ("speed", "1e-9", r"\[vehicle\]\.speed: expected a plausible value in \[20, 300\] m/s \(supercavitation"),
    ("speed", "1e9", r"\[vehicle\]\.speed: expected a plausible value in \[20, 300\] m/s"),
    ("pitch_inertia", "1e30", r"\[vehicle\]\.pitch_inertia: expected pitch_inertia / \(mass "
                              r"vehicle_length\^2\) in \[0\.01, 0\.25\]"),
    ("k3", "1e-300", r"\[vehicle\]\.k3: expected a plausible value in \[0\.1, 2\] 1/rad"),
    ("mass", "1e6", r"\[vehicle\]\.mass: expected a mean body density .* in \[1000, 8000\] "
                    r"\(heavier than water, not denser than steel\), got 8\.8"),
    ("vehicle_length", "1e9", r"\[vehicle\]\.vehicle_length: expected a plausible value in "
                              r"\[0\.3, 15\] m \(a torpedo-sized body"),
    ("cavity_number", "1e300", r"\[vehicle\]\.cavity_number: expected a plausible value in "
                               r"\[0\.01, 0\.2\]"),
    ("water_density", "13600.0", r"\[vehicle\]\.water_density: expected a plausible value"),
    ("cavitator_radius", "0.001", r"\[vehicle\]\.cavitator_radius: expected cavitator_radius / "
                                  r"vehicle_radius in \[0\.1, 0\.9\]"),
]


@pytest.mark.parametrize("key, value, pattern", ABSURD_VEHICLES,
                         ids=[f"{k}={v}" for k, v, _ in ABSURD_VEHICLES])
def test_physically_absurd_vehicle_values_name_file_key_and_range(tmp_path, key, value, pattern):
    from supercav.vehicle.params import ParameterError, load_vehicle

    path = _with_value(VEHICLE_FILE, key, value, tmp_path)
    with pytest.raises(ParameterError, match=pattern) as info:
        load_vehicle(path)
    assert str(info.value).startswith(f"{path} [vehicle].")


def test_derived_entries_must_match_the_geometry_or_be_marked_overrides(tmp_path):
    from supercav.vehicle.params import ParameterError, load_vehicle

    path = _with_value(VEHICLE_FILE, "pitch_inertia", "4.5", tmp_path)
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.pitch_inertia: the source says "
                                             r"'derived:', so expected 3\.956050665 .*within a "
                                             r"relative 1e-06\), got 4\.5"):
        load_vehicle(path)
    path = _with_value(VEHICLE_FILE, "pitch_inertia", "4.5", tmp_path,
                       source="override: measured on the test body")
    assert load_vehicle(path).pitch_inertia == 4.5
    path = _with_value(VEHICLE_FILE, "cavitator_arm", "1.0", tmp_path, source="a citation")
    with pytest.raises(ParameterError, match=r"cavitator_arm: its source must start with "
                                             r"'derived:' .* or 'override:'"):
        load_vehicle(path)


ABSURD_SCENARIOS = [
    ("amplitude", "1e300", r"\[command\]\.amplitude: expected a plausible \|value\| in \[0, 1\] "
                           r"rad/s \(the model is linearised"),
    ("qd", "-1e300", r"\[ilc\]\.qd: expected a plausible \|value\| in \[0\.001, 1000\]"),
    ("w", "1e300", r"\[ilc\]\.w: expected a plausible value in \[1e-12, 1e\+06\]"),
    ("r_fin", "1e-300", r"\[fin_lqr\]\.r_fin: expected a plausible value in \[1e-06, 1e\+06\]"),
]


@pytest.mark.parametrize("key, value, pattern", ABSURD_SCENARIOS,
                         ids=[f"{k}={v}" for k, v, _ in ABSURD_SCENARIOS])
def test_physically_absurd_scenario_values_exit_2_before_running(tmp_path, key, value, pattern,
                                                                  monkeypatch):
    import re

    from supercav.vehicle.params import ParameterError, load_scenario

    path = _with_value(SCENARIO_FILE, key, value, tmp_path)
    with pytest.raises(ParameterError, match=pattern):
        load_scenario(path)
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"x": "never runs"}))
    err = Capture()
    code = rp.reproduce(tmp_path / "out", only="04", log=Capture(), error_log=err,
                        parameters={"04_case1": {"scenario_file": str(path)}})
    assert code == 2 and len(err.lines) == 1 and re.search(pattern, err.text)
    assert not (tmp_path / "out").exists()


def test_absurd_vehicle_through_reproduce_exits_2(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"x": "never runs"}))
    path = _with_value(VEHICLE_FILE, "speed", "1e9", tmp_path)
    err = Capture()
    assert rp.reproduce(tmp_path / "out", only="01", log=Capture(), error_log=err,
                        parameters={"01_model": {"vehicle_file": str(path)}}) == 2
    assert f"parameter 'vehicle_file': {path} [vehicle].speed: expected a plausible value" in err.text


@pytest.mark.parametrize("horizon, pattern", [
    (0.04, r"\[sampling\]\.horizon: expected at least 5 samples"),
    (0.2, r"\[sampling\]\.horizon: expected a horizon longer than the command's start_time "
          r"\(0\.25 s\).*got 0\.2"),
    (1.234, r"\[sampling\]\.horizon: expected a whole number of samples"),
])
def test_notebook_04_horizon_goes_through_the_scenario_validation(tmp_path, monkeypatch, horizon,
                                                                   pattern):
    import re

    from supercav.runner.nbparams import NotebookParameterError, validate_parameters

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"x": "never runs"}))
    err = Capture()
    assert rp.reproduce(tmp_path / "out", only="04", log=Capture(), error_log=err,
                        parameters={"04_case1": {"horizon": horizon}}) == 2
    assert len(err.lines) == 1 and re.search(pattern, err.text), err.text
    assert f"(with notebook 04_case1's horizon = {horizon})" in err.text
    # the same inside the notebook (a direct papermill run)
    with pytest.raises(NotebookParameterError, match=pattern):
        validate_parameters({"horizon": horizon}, "04_case1")
    # the quick runs' shorter horizons stay valid
    assert validate_parameters({"horizon": 1.5}, "04_case1").horizon == 1.5


def test_build_vehicle_ilc_overrides_use_the_file_ranges(vehicle):
    from supercav.vehicle.params import ParameterError, load_scenario
    from supercav.vehicle.scenario import build_vehicle_ilc

    scenario = load_scenario(SCENARIO_FILE)
    with pytest.raises(ParameterError, match=r"\[fin_lqr\]\.r_fin: expected a plausible value"):
        build_vehicle_ilc(vehicle, "paper", scenario, r_fin=1e-300)
    with pytest.raises(ParameterError, match=r"\[sampling\]\.horizon: expected at most 20000 samples"):
        build_vehicle_ilc(vehicle, "paper", scenario, dt=1e-4, horizon=3.0)


# --------------------------------------------------------------------------- no hangs


def _sleeping_notebook(path):
    import nbformat

    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell("n = 1")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [nbformat.v4.new_markdown_cell("# sleeps"), params,
                nbformat.v4.new_code_cell("x = n + 1"),
                nbformat.v4.new_code_cell("import time\ntime.sleep(120)  # a hung computation")]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, str(path))
    return path


@pytest.mark.notebook
def test_a_hung_notebook_times_out_naming_notebook_and_cell(tmp_path):
    import time

    source = _sleeping_notebook(tmp_path / "nb_sleep.ipynb")
    spec = rp.NotebookSpec("nb_sleep", source, "fixture_fail", {}, ["tables/never.csv"])
    out = tmp_path / "reports"
    _old_ab(out)
    before = tree_state(out)
    err = Capture()
    started = time.monotonic()
    assert rp.reproduce(out, notebooks=[spec], log=Capture(), error_log=err, timeout=4) == 1
    assert time.monotonic() - started < 60
    assert f"error: notebook nb_sleep timed out in cell 3 of {source} after 4 s" in err.lines[0]
    assert "the cell starts with: import time" in err.lines[0]
    assert tree_state(out) == before and not staging_dirs(out)  # kernel/ with it


def test_timeout_parameter_is_bounded(tmp_path, capsys):
    for value in ("0", "-1", "1e9", "nan"):
        assert rp.main(["--only", "07", "--timeout", value, "--out", str(tmp_path / "r")]) == 2
        assert "--timeout: expected a number of seconds in (0, 14400" in capsys.readouterr().err
    with pytest.raises(ValueError, match="timeout_s must be a number of seconds"):
        rp.NotebookSpec("x", "x.ipynb", "s", timeout_s=0)


def test_registered_notebooks_have_timeouts_of_minutes():
    from supercav.runner.nbparams import load_registry

    load_registry()
    for nb in rp.NOTEBOOKS:
        assert 60 <= nb.timeout_s <= 1800, (nb.name, nb.timeout_s)


@pytest.mark.parametrize("notebook, overrides, pattern", [
    ("04", {"n_trials": 10 ** 9}, r"parameter 'n_trials' for notebook 04_case1: .*\[1, 5000\]"),
    ("05", {"n_draws": 10 ** 9}, r"parameter 'n_draws' for notebook 05_case2: .*\[0, 1000\]"),
    ("03", {"max_iter": 10 ** 9, "mu_fractions": [1.0]},
     r"parameter 'max_iter' for notebook 03_gi_solver: .*\[1, 200000\]"),
    ("04", {"horizon": 60.0}, r"parameter 'horizon' for notebook 04_case1: .*\[0\.0, 20\.0\]"),
    ("06", {"sizes": [10 ** 6]}, r"parameter 'sizes' for notebook 06_scaling: .*\[10, 4000\]"),
    ("06", {"dt_values": [1e-9]}, r"parameter 'dt_values' for notebook 06_scaling"),
    # within every bound, but hours long: refused with the estimate
    ("05", {"n_draws": 1000, "n_trials_small": 5000},
     r"notebook 05_case2: these parameters would run for about \d+ min \(estimated from N = 300"),
    ("03", {"gi_horizon": 10.0, "max_iter": 200_000},
     r"notebook 03_gi_solver: these parameters would run for about \d+ min"),
    ("02", {"map_horizon": 20.0, "dt_grid": [0.001]},
     r"notebook 02_ilc_channel: trials of at most 5000 samples .*map_horizon / 0\.001 = 20000"),
])
def test_size_like_parameters_are_bounded_or_costed_exit_2(tmp_path, monkeypatch, notebook,
                                                            overrides, pattern):
    import re

    from supercav.runner.nbparams import load_registry

    load_registry()
    name = next(nb.name for nb in rp.NOTEBOOKS if nb.name.startswith(notebook))
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"x": "never runs"}))
    err = Capture()
    assert rp.reproduce(tmp_path / "out", only=notebook, quick=True, log=Capture(),
                        error_log=err, parameters={name: overrides}) == 2
    assert len(err.lines) == 1 and re.search(pattern, err.text), err.text
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("key, value", [("n_trials", 10 ** 9), ("n_draws", 10 ** 9),
                                        ("n_trials_small", 10 ** 6)])
def test_size_like_scenario_entries_are_bounded(tmp_path, monkeypatch, key, value):
    import re

    path = tmp_path / "scenario.toml"
    path.write_text(re.sub(rf"^{key} *= *\d+", f"{key} = {value}", SCENARIO_FILE.read_text(),
                           flags=re.M))
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"x": "never runs"}))
    err = Capture()
    assert rp.reproduce(tmp_path / "out", only="05", log=Capture(), error_log=err,
                        parameters={"05_case2": {"scenario_file": str(path)}}) == 2
    assert f"{path} [" in err.text and f"].{key}: expected an integer in [1, " in err.text


def test_every_size_like_notebook_parameter_has_an_upper_bound_and_defaults_pass():
    from supercav.runner.limits import check_limits
    from supercav.runner.nbparams import get_spec, load_registry

    load_registry()
    for nb in rp.NOTEBOOKS:
        specs = get_spec(nb.spec_name)
        for spec in specs:
            if spec.type is int or (spec.type is float and "horizon" in spec.name):
                assert spec.high is not None, (nb.name, spec.name)
            if spec.type is list:
                assert spec.max_len is not None or spec.name == "variants", (nb.name, spec.name)
        defaults = {spec.name: spec.default for spec in specs if spec.name != "out_dir"}
        check_limits(nb.spec_name, defaults, ROOT)  # the full run is within the limits
        check_limits(nb.spec_name, {**defaults, **nb.quick_parameters}, ROOT)


def test_ctrl_c_during_the_swap_is_deferred_until_it_is_complete(tmp_path, monkeypatch):
    import signal

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    real_rename = staging._rename
    sent = []

    def rename_and_interrupt(src, dst):
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C right at the first rename
        real_rename(src, dst)

    monkeypatch.setattr(staging, "_rename", rename_and_interrupt)
    out = tmp_path / "reports"
    _old_ab(out)
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=err) == 0
    assert "a signal arrived while the results were being swapped in" in err.text
    assert (out / "tables" / "fx_b.csv").read_text() == "new tables/fx_b.csv\n"
    assert not (out / rp.COMMIT_MARKER).exists() and not staging_dirs(out)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
