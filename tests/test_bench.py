"""Smoke tests of the benchmark suite (supercav.runner.bench); no timing is asserted."""

import numpy as np
import pandas as pd
import pytest

from supercav.runner import bench


@pytest.fixture(scope="module")
def quick_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert bench.main(["--quick", "--out", str(out)]) == 0
    return out, pd.read_csv(out / "tables" / "benchmarks.csv")


def test_quick_writes_all_columns_and_finite_ratios(quick_table):
    out, df = quick_table
    assert (out / "tables" / "benchmarks.md").exists()
    for col in ["case", "N", "implementation", "seconds_median", "ratio_vs_reference",
                "max_rel_diff", "peak_memory_mib"]:
        assert col in df.columns
    assert list(df.columns) == bench.COLUMNS
    assert set(df["case"]) == {"markov", "response", "classical_poilc", "adaptive_poilc",
                               "adaptive_poilc_p0_identity", "literal_overhead",
                               "nonlinear_trials", "nonlinear_batch", "sweep_design_map"}
    sweep = df[df["case"] == "sweep_design_map"]  # --quick: the smoke sweep, 8 tasks
    assert set(sweep["implementation"]) == {"serial", "process_pool_2"} and set(sweep["N"]) == {8}
    assert (sweep["max_rel_diff"] == 0).all()  # the pool's results.csv is the serial one
    df = df[df["case"] != "sweep_design_map"]
    nonlinear = df["case"].str.startswith("nonlinear")
    assert set(df.loc[~nonlinear, "N"]) == set(bench.QUICK_SIZES)
    assert np.all(np.isfinite(df["ratio_vs_reference"])) and np.all(df["seconds_median"] > 0)
    refs = df[df["implementation"] == df["reference"]]
    np.testing.assert_allclose(refs["ratio_vs_reference"], 1.0)
    timed_runs = df[(df["case"] != "literal_overhead") & ~nonlinear]
    assert np.all(np.isfinite(timed_runs["max_rel_diff"]))
    assert np.all(timed_runs["peak_memory_mib"] > 0)


def test_quick_nonlinear_rows(quick_table):
    """The batched nonlinear loop gives the single run's trajectory; every ratio is measured."""
    _, df = quick_table
    batch = df[df["case"] == "nonlinear_batch"].set_index("implementation")
    assert {"1 run, float loop", "1 run, numpy loop", "50 runs, numpy batch",
            "50 runs, float loop one by one"} == set(batch.index)
    assert batch.loc["50 runs, numpy batch", "max_rel_diff"] <= 1e-12
    assert batch.loc["1 run, numpy loop", "max_rel_diff"] <= 1e-12
    trials = df[df["case"] == "nonlinear_trials"].set_index("implementation")
    assert "cpu_s=" in trials.loc["nonlinear loop", "note"]


def test_quick_fast_paths_agree(quick_table):
    _, df = quick_table
    ilc = df[df["case"].str.startswith(("adaptive", "classical"))]
    assert ilc["max_rel_diff"].max() <= 1e-9
    vec = df[df["case"].isin(["markov", "response"])]
    assert vec["max_rel_diff"].max() <= 1e-9
    impls = set(df.loc[df["case"] == "adaptive_poilc", "implementation"])
    assert impls == {"literal", "svd", "toeplitz"}


def test_cli_dispatches_to_bench(tmp_path):
    from supercav.runner.cli import main

    assert main(["bench", "--quick", "--sizes", "20", "--trials", "3", "--no-memory", "--no-sweep",
                 "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "tables" / "benchmarks.csv")
    linear = ~df["case"].str.startswith("nonlinear")
    assert set(df.loc[linear, "N"]) == {20} and df["peak_memory_mib"].isna().all()
    assert set(df.loc[~linear, "N"]) == {300}  # the nonlinear loop runs the scenario's N


def test_bad_arguments_exit_2(tmp_path):
    from supercav.runner.cli import main

    assert main(["bench", "--sizes", "a,b", "--out", str(tmp_path)]) == 2
    assert main(["bench", "--trials", "0", "--out", str(tmp_path)]) == 2


def test_probe_scaling_and_large_path(tmp_path):
    """Literal runs above literal_max_n are probed and scaled; the large-N block runs."""
    setup = bench.vehicle_setup(40)
    rows = bench.bench_adaptive(setup, n_trials=12, repeats=1, memory=False, literal_max_n=30,
                                probe_trials=2)
    lit = next(r for r in rows if r["case"] == "adaptive_poilc" and r["implementation"] == "literal")
    assert lit["trials"] == 2 and "scaled" in lit["note"]
    large = bench.bench_large(n_trials=5, memory=False, ilc=None, literal_fit=(-20.0, 3.0), N=64,
                              log=lambda m: None)
    names = {r["implementation"] for r in large}
    assert {"toeplitz", "toeplitz_no_residual", "literal_extrapolated_fit"} <= names
    assert all(np.isfinite(r["seconds_median"]) for r in large)


def test_fit_exponents():
    N = np.array([100, 200, 400, 800])
    df = pd.DataFrame({"method": "m", "implementation": "i", "N": N, "seconds": 3e-9 * N**2.5})
    fit = bench.fit_exponents(df)
    assert fit["exponent"].iloc[0] == pytest.approx(2.5)


def test_dt_convergence_is_deterministic():
    a = bench.dt_convergence([0.05, 0.025], horizon=1.0, n_trials=15)
    b = bench.dt_convergence([0.05, 0.025], horizon=1.0, n_trials=15)
    pd.testing.assert_frame_equal(a, b)
    assert list(a["N"]) == [20, 40]
    assert np.all(a["adaptive_final_ratio"] < 1)
