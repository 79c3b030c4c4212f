"""The benchmark harness and cases (supercav.studies.benchmarks) and the ``bench`` command; no timing
is asserted (the machines are shared): ratios and differences come from known fakes, the cases run at
tiny sizes, and the ``--out`` refusals are shown to come before anything runs."""

import functools
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from supercav.runner import bench
from supercav.runner.cli import main as cli_main
from supercav.studies import benchmarks as bm

ROOT = Path(__file__).resolve().parents[1]


def test_harness_ratio_and_difference_from_a_known_pair():
    """Jobs that report their own times: the ratio, speedup and relative difference are exact."""
    impls = {"ref": lambda: bm.Run(2.0, 0.5, np.array([1.0, 2.0])),
             "fast": lambda: bm.Run(0.5, 0.25, np.array([1.0, 2.2]))}
    rows, acc = bm.compare("fake", 7, impls, "ref", repeats=3, diff=bm._rel_norms, trials=4)
    ref, fast = rows
    assert list(ref) == bm.COLUMNS and (ref["N"], ref["repeats"], ref["trials"]) == (7, 3, 4)
    assert (ref["ratio_vs_reference"], ref["max_rel_diff"]) == (1.0, 0.0)
    assert fast["ratio_vs_reference"] == 0.25 and fast["speedup"] == 4.0 and fast["setup_seconds"] == 0.25
    assert fast["max_rel_diff"] == pytest.approx(0.1)  # |2.2 - 2| / 2
    assert len(acc["fast"]["seconds"]) == 3 and np.isnan(fast["peak_memory_mib"])


def test_harness_times_plain_jobs_compares_chosen_names_and_measures_memory():
    calls = []
    impls = {"a": lambda: calls.append("a") or np.array([1.0, 2.0, 4.0]),
             "b": lambda: calls.append("b") or np.array([1.0, 2.0, 4.4]),
             "c": lambda: calls.append("c") or np.zeros(3)}
    rows, _ = bm.compare("fake", 3, impls, "a", repeats=3, compared=["b"],
                         memory={"b": lambda: np.ones(2**18)})  # 2 MiB
    by = {r["implementation"]: r for r in rows}
    assert calls[:3] == ["a", "b", "c"] and calls[3:6] == ["b", "c", "a"]  # order rotates
    assert by["b"]["max_rel_diff"] == pytest.approx(0.1)  # max|x - ref| / max|ref|
    assert np.isnan(by["a"]["max_rel_diff"]) and np.isnan(by["c"]["max_rel_diff"])
    assert by["b"]["peak_memory_mib"] >= 2.0 and np.isnan(by["a"]["peak_memory_mib"])
    assert all(r["seconds_median"] > 0 and r["ratio_vs_reference"] * r["speedup"] == pytest.approx(1) for r in rows)


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """One tiny run of the command: every case of the table at N = 20, 3 trials (4 nonlinear runs batched)."""
    out = tmp_path_factory.mktemp("bench")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bm, "bench_nonlinear", functools.partial(bm.bench_nonlinear, batch=4))
        assert cli_main(["bench", "--quick", "--sizes", "20", "--trials", "3", "--out", str(out)]) == 0
    return out, pd.read_csv(out / "tables" / "benchmarks.csv")


def test_every_case_runs_and_agrees_with_its_reference(table):
    out, df = table
    assert (out / "tables" / "benchmarks.md").is_file() and list(df.columns) == bm.COLUMNS
    assert set(df["case"]) == {"markov", "response", "gram_product", "classical_poilc", "adaptive_poilc",
                               "adaptive_poilc_p0_identity", "nonlinear_trials", "nonlinear_batch"}
    linear = ~df["case"].str.startswith("nonlinear")
    assert set(df.loc[linear, "N"]) == {20} and set(df.loc[~linear, "N"]) == {300}
    refs = df[df["implementation"] == df["reference"]]
    np.testing.assert_allclose(refs["ratio_vs_reference"], 1.0)
    assert np.all(np.isfinite(df["ratio_vs_reference"])) and np.all(df["seconds_median"] > 0)
    assert df.loc[linear, "max_rel_diff"].max() <= 1e-9
    assert (df.loc[linear & (df["case"] != "gram_product"), "peak_memory_mib"] > 0).all()
    adaptive = df[df["case"] == "adaptive_poilc"].set_index("implementation")
    assert set(adaptive.index) == {"literal", "spectral", "toeplitz", "toeplitz_no_residual"}
    np.testing.assert_allclose(adaptive["final_residual"].iloc[:3], adaptive.loc["literal", "final_residual"], rtol=1e-9)
    model = {k: float(adaptive.loc[k, "note"].split("cost model ")[1].split(" s")[0]) for k in ("spectral", "toeplitz")}
    pick = min(model, key=model.get)  # auto's choice is the smaller model cost, said on its row with the measured verdict
    faster = adaptive.loc[["spectral", "toeplitz"], "seconds_median"].idxmin()
    assert ("auto's choice, the faster measured" if pick == faster else "auto's choice, NOT the faster measured") \
        in adaptive.loc[pick, "note"] and "auto" not in adaptive.loc[({"spectral", "toeplitz"} - {pick}).pop(), "note"]
    assert "GFlop/s" in df.loc[df["case"] == "gram_product", "note"].iloc[0]
    batch = df[df["case"] == "nonlinear_batch"].set_index("implementation")
    assert batch.loc["4 runs, numpy batch", "max_rel_diff"] <= 1e-12  # the batch gives the single run
    assert "cpu_s=" in df.loc[df["implementation"] == "nonlinear loop", "note"].iloc[0]


def test_probed_literal_runs_and_the_large_block():
    setup = bm.vehicle_setup(24)
    rows = bm.bench_ilc("adaptive_poilc", setup, n_trials=6, repeats=1, memory=False, literal_max_n=20,
                        probe_trials=2)
    lit = rows[0]
    assert lit["implementation"] == "literal" and lit["trials"] == 2 and "scaled to 6" in lit["note"]
    assert max(r["max_rel_diff"] for r in rows) <= 1e-9  # over the probed trials
    large = bm.bench_large(n_trials=3, memory=False, N=24)
    assert [r["implementation"] for r in large] == ["dense", "structured", "toeplitz", "toeplitz_no_residual"]
    assert {r["case"] for r in large} == {"classical_poilc", "adaptive_poilc"}
    assert np.isfinite(large[2]["final_residual"]) and np.isnan(large[3]["final_residual"])
    spectral, toeplitz = bm.bench_long(N=24, n_trials=400, slack=0.0)  # Toeplitz stopped after its first trial
    assert (spectral["trials"], toeplitz["trials"]) == (400, 1) and "lower bound" in toeplitz["note"]
    assert spectral["case"] == "adaptive_poilc_long" and toeplitz["max_rel_diff"] <= 1e-9


def test_cost_sweep_and_fit_exponents():
    cost = bm.cost_sweep([16, 24], n_trials=3, repeats=1)
    assert list(cost.columns) == ["method", "implementation", "N", "seconds", "setup_seconds",
                                  "per_trial_seconds", "max_rel_diff", "repeats", "trials"]
    assert len(cost) == 12 and cost["max_rel_diff"].max() <= 1e-9
    assert set(cost["implementation"]) == {"dense", "structured", "literal", "spectral", "toeplitz",
                                           "toeplitz_no_residual"} and (cost["per_trial_seconds"] > 0).all()
    N = np.array([100, 200, 400, 800])
    synthetic = pd.DataFrame({"method": "m", "implementation": "i", "N": N, "seconds": 3e-9 * N**3.0})
    fit = bm.fit_exponents(synthetic)
    assert fit["exponent"].iloc[0] == pytest.approx(3.0) and fit["n_sizes"].iloc[0] == 4
    assert fit["log_coefficient"].iloc[0] == pytest.approx(np.log(3e-9))


def test_dt_convergence_is_deterministic():
    a = bm.dt_convergence([0.05, 0.025], horizon=1.0, n_trials=15)
    pd.testing.assert_frame_equal(a, bm.dt_convergence([0.05, 0.025], horizon=1.0, n_trials=15))
    assert list(a["N"]) == [20, 40] and np.all(a["adaptive_final_ratio"] < 1)


def _refused(capsys, monkeypatch, out):
    monkeypatch.setattr(bm, "run_benchmarks", lambda *a, **k: pytest.fail("ran despite a bad --out"))
    assert cli_main(["bench", "--quick", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    return err


def test_out_that_is_a_file_or_below_one_exits_2_before_running(tmp_path, capsys, monkeypatch):
    file = tmp_path / "f.txt"
    file.write_text("mine\n")
    assert str(file) in _refused(capsys, monkeypatch, file / "sub")
    assert "not a directory" in _refused(capsys, monkeypatch, file)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "tables").write_text("x")  # the tables folder is a file
    assert "tables is not a directory" in _refused(capsys, monkeypatch, tmp_path / "out")
    assert file.read_text() == "mine\n" and sorted(p.name for p in tmp_path.iterdir()) == ["f.txt", "out"]


def test_bad_arguments_exit_2(tmp_path):
    for args in (["--sizes", "a,b"], ["--sizes", "2"], ["--trials", "0"], ["--repeats", "1,2"]):
        assert cli_main(["bench", *args, "--out", str(tmp_path)]) == 2
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("planted", ["tables/benchmarks.csv", "tables/benchmarks.md", "tables", "out"])
def test_links_in_out_and_a_link_out_are_refused_and_nothing_outside_is_written(tmp_path, capsys, monkeypatch,
                                                                                 planted):
    """bench writes in place (no staging copy): a link at its outputs, at tables/ or at OUT is refused."""
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "v.csv").write_text("V\n")
    out = tmp_path / "out"
    (out / "tables").mkdir(parents=True)
    link = out if planted == "out" else out / planted
    if planted in ("tables", "out"):
        __import__("shutil").rmtree(link)
    link.symlink_to(tmp_path / "outside" / ("" if planted in ("tables", "out") else "v.csv"))
    err = _refused(capsys, monkeypatch, out)
    assert err == f"error: --out {out}: {link} is a symbolic link; bench writes its tables there and never through a link"
    assert sorted(p.name for p in (tmp_path / "outside").iterdir()) == ["v.csv"]
    assert (tmp_path / "outside" / "v.csv").read_text() == "V\n"


@pytest.mark.parametrize("args, named", [
    (["--sizes", "4"], "argument --sizes: expected comma-separated integers in [6, 4000], got '4'"),
    (["--sizes", "50,20000"], "argument --sizes: expected comma-separated integers in [6, 4000], got '50,20000'"),
    (["--trials", "1000000000"], "argument --trials: expected an integer in [1, 2000], got '1000000000'"),
    (["--repeats", "1000"], "argument --repeats: expected an integer in [1, 20], got '1000'"),
    (["--literal-max-n", "100000"], "argument --literal-max-n: expected an integer in [1, 4000], got '100000'"),
    (["--budget", "nan"], "argument --budget: expected seconds in (0, 3600], got 'nan'"),
    (["--budget", "inf"], "argument --budget: expected seconds in (0, 3600], got 'inf'"),
    (["--budget", "-1"], "argument --budget: expected seconds in (0, 3600], got '-1'"),
])
def test_sizes_trials_and_budget_are_bounded_one_line_before_running(tmp_path, capsys, monkeypatch, args, named):
    """--sizes 4 was a ParameterError traceback (dt = 0.75 s), 20000 a MemoryError (no bound below N = 30,000)."""
    monkeypatch.setattr(bm, "run_benchmarks", lambda *a, **k: pytest.fail("ran despite a bad argument"))
    assert cli_main(["bench", *args, "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"error: {named} (see python -m supercav bench -h)\n"
    assert bench.MIN_SIZE == 6 and not any(tmp_path.iterdir())
    bm.vehicle_setup(bench.MIN_SIZE)  # the smallest N allowed builds (dt = 0.5 s, the scenario's bound)


def test_a_full_disk_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    import errno

    from supercav.report import tables

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "tables" / "benchmarks.csv"))

    monkeypatch.setattr(bm, "run_benchmarks", lambda *a, **k: pd.DataFrame(columns=bm.COLUMNS))
    monkeypatch.setattr(tables, "write_table", full)
    assert cli_main(["bench", "--quick", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().err == (f"error: cannot write {tmp_path / 'tables' / 'benchmarks.csv'} (No space left "
                                       "on device); nothing else was written\n")


def test_unwritable_out_exits_2_before_running():
    """As root permissions do not restrict: run the command as uid 65534 (setpriv)."""
    work = Path(tempfile.mkdtemp(prefix="supercav-bench-"))
    try:
        work.chmod(0o755)
        (work / "ro").mkdir(mode=0o555)
        command = [sys.executable, "-m", "supercav", "bench", "--quick", "--out", str(work / "ro")]
        if os.geteuid() == 0:
            if shutil.which("setpriv") is None:
                pytest.skip("running as root and setpriv is missing: chmod cannot restrict root")
            command = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *command]
        env = {**os.environ, "PYTHONPATH": str(ROOT), "HOME": "/tmp", "PYTHONDONTWRITEBYTECODE": "1"}
        r = subprocess.run(command, capture_output=True, text=True, timeout=60, env=env, cwd=str(ROOT))
        if r.returncode != 2 and "No module named" in r.stderr:
            pytest.skip(f"uid 65534 cannot run this interpreter: {r.stderr.strip().splitlines()[-1]}")
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip() == f"error: --out {work / 'ro'}: {work / 'ro'} is not writable"
        assert not any((work / "ro").iterdir())
    finally:
        shutil.rmtree(work, ignore_errors=True)
