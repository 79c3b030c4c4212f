"""The sweep runner (supercav.runner.sweep): executors agree, resumability, failures, bad input.

Runs the seconds-long ``data/sweeps/smoke.toml`` serially, on a process pool of 2, on a Dask
``LocalCluster`` and on a real ``dask scheduler`` with two ``dask worker`` processes (localhost
only, free ports, stopped by the test in every case), and checks the tables are identical.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.linalg

from supercav.runner import sweep as sw
from supercav.runner.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
#: The dask command of this interpreter's environment, found even when its bin/ is not on PATH.
DASK = next((str(p) for p in (Path(sys.executable).with_name("dask"),) if p.exists()), "dask")
SMOKE = ROOT / "data" / "sweeps" / "smoke.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}

SELFTEST = """
[sweep]
name = "selftest"
description = "runner self-test"
task = "selftest"
scenario_file = "data/scenarios/default.toml"
seed = 7
replicates = {replicates}

[grid]
scale = {{ values = [1.0, 2.0], unit = "-", reason = "an axis" }}

[fixed]
sleep_s = {{ value = {sleep}, unit = "s", reason = "tasks that take a while" }}
fail_replicate = {{ value = {fail}, reason = "failure path" }}
"""


def _selftest(tmp_path, replicates=3, sleep=0.0, fail=-1, name="selftest.toml") -> Path:
    path = tmp_path / name
    path.write_text(SELFTEST.format(replicates=replicates, sleep=sleep, fail=fail))
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sorted(path: Path) -> pd.DataFrame:
    df = pd.read_csv(path)
    return df.sort_values("key").reset_index(drop=True)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    summary = sw.run_sweep(sw.load_sweep(SMOKE), out, workers=0, quiet=True)
    assert summary.exit_code == 0 and summary.n_ran == 8 and summary.n_reused == 0
    return out / "results.csv"


# ------------------------------------------------------------------------------ executors
def test_smoke_table_is_a_design_map(serial):
    df = pd.read_csv(serial)
    assert len(df) == 8 and df["key"].is_unique
    assert set(df["variant"]) == {"paper", "consistent"}
    # the paper variant at the default light q weight: H + H^T indefinite and classical stalls
    row = df[(df.variant == "paper") & (df.q_pitch_rate == 0.01) & (df.r_fin == 0.3)].iloc[0]
    assert row["indefinite"] and row["n_positive"] >= 1 and row["classical_stalls"]
    assert not df[df.variant == "consistent"]["indefinite"].any()
    assert (df["adaptive_final_ratio"] < 0.1).all()
    assert (df["indefinite"] == (df["eig_max"] > 0)).all()


def test_process_pool_of_two_gives_the_same_table(serial, tmp_path):
    summary = sw.run_sweep(sw.load_sweep(SMOKE), tmp_path, workers=2, quiet=True)
    assert summary.exit_code == 0 and summary.executor == "process pool of 2"
    assert (tmp_path / "results.csv").read_bytes() == serial.read_bytes()
    pd.testing.assert_frame_equal(_sorted(tmp_path / "results.csv"), _sorted(serial))


def test_dask_local_cluster_gives_the_same_table(serial, tmp_path):
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        summary = sw.run_sweep(sw.load_sweep(SMOKE), tmp_path, client=client, quiet=True)
    assert summary.exit_code == 0 and summary.executor.startswith("dask")
    pd.testing.assert_frame_equal(_sorted(tmp_path / "results.csv"), _sorted(serial))
    assert (tmp_path / "results.csv").read_bytes() == serial.read_bytes()


def _stop(proc: subprocess.Popen) -> None:
    """Stop a process this test started (in its own session) and whatever it spawned."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, sig)
            proc.wait(timeout=10)
        except ProcessLookupError:
            return
        except subprocess.TimeoutExpired:
            continue


def test_real_dask_scheduler_and_two_workers(serial, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = dict(env=ENV, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                  start_new_session=True)
    procs = []
    try:
        procs.append(subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard", "--no-show"], **common))
        for _ in range(2):
            procs.append(subprocess.Popen([DASK, "worker", address, "--host", "127.0.0.1",
                                           "--nthreads", "1", "--no-dashboard"], **common))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:  # the scheduler takes a moment to listen
            try:
                with Client(address, timeout="2s") as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        out = tmp_path / "out"
        run = subprocess.run([sys.executable, "-m", "supercav", "sweep", str(SMOKE), "--scheduler",
                              address, "--out", str(out), "--quiet"], env=ENV, cwd=ROOT,
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        pd.testing.assert_frame_equal(_sorted(out / "results.csv"), _sorted(serial))
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["last_run"]["executor"].startswith(f"dask {address}, 2 workers")
    finally:
        for proc in reversed(procs):
            _stop(proc)
    assert all(p.poll() is not None for p in procs)


# ------------------------------------------------------------------------------ resuming
def test_kill_part_way_then_rerun_runs_only_the_missing_tasks(tmp_path):
    spec = _selftest(tmp_path, replicates=6, sleep=0.15)  # 12 tasks, ~1.8 s serially
    ref = tmp_path / "ref"
    assert sw.run_sweep(sw.load_sweep(spec, root=ROOT), ref, workers=0, quiet=True).exit_code == 0
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "supercav", "sweep", str(spec), "--workers", "0",
                             "--out", str(out), "--quiet"], env=ENV, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "shards").glob("*.json"))) < 4 and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        _stop(proc)
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "shards").glob("*.json")}
    assert 4 <= len(kept) < 12, "the kill must land part way"
    for name in kept:  # every shard is complete JSON: none is half-written
        assert json.loads((out / "shards" / name).read_text())["status"] == "ok"
    assert not (out / "results.csv").exists()
    # --collect writes the finished part and the manifest from the shards, running nothing
    assert cli_main(["sweep", str(spec), "--out", str(out), "--collect"]) == 0
    assert len(pd.read_csv(out / "results_partial.csv")) == len(kept)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["n_done"] == len(kept) and not manifest["complete"]

    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 0
    assert summary.n_reused == len(kept) and summary.n_ran == 12 - len(kept)
    for name, mtime in kept.items():  # the finished tasks were not run again
        assert (out / "shards" / name).stat().st_mtime_ns == mtime
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    assert not list((out / "shards").glob(".*.tmp")) and not (out / "results_partial.csv").exists()


def test_sigterm_finishes_the_bookkeeping_and_exits_130(tmp_path):
    spec = _selftest(tmp_path, replicates=10, sleep=0.15)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "supercav", "sweep", str(spec), "--workers", "0",
                             "--out", str(out), "--quiet"], env=ENV, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "shards").glob("*.json"))) < 2:
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.01)
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    finally:
        _stop(proc)
    assert proc.returncode == 130 and "interrupted" in err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["last_run"]["interrupted"] and 2 <= manifest["n_done"] < 20
    assert len(pd.read_csv(out / "results_partial.csv")) == manifest["n_done"]


def test_seeds_follow_the_spec_not_the_order(tmp_path):
    a = sw.load_sweep(_selftest(tmp_path, replicates=2, name="a.toml"), root=ROOT)
    text = SELFTEST.format(replicates=2, sleep=0.0, fail=-1).replace("[1.0, 2.0]", "[2.0, 1.0]")
    (tmp_path / "b.toml").write_text(text)
    b = sw.load_sweep(tmp_path / "b.toml", root=ROOT)
    assert [t.key for t in a.tasks] != [t.key for t in b.tasks]  # another order ...
    assert {t.key: t.seed for t in a.tasks} == {t.key: t.seed for t in b.tasks}  # ... same tasks
    assert len({t.seed for t in a.tasks}) == len(a.tasks)
    # a run of the reordered file reuses every shard of the first
    assert sw.run_sweep(a, tmp_path / "o", workers=0, quiet=True).n_ran == 4
    assert sw.run_sweep(b, tmp_path / "o", workers=0, quiet=True).n_reused == 4


def test_changed_scenario_is_not_served_from_old_shards(tmp_path):
    scen = (ROOT / "data" / "scenarios" / "default.toml").read_text()
    (tmp_path / "data" / "scenarios").mkdir(parents=True)
    (tmp_path / "data" / "vehicles").mkdir(parents=True)
    (tmp_path / "data" / "vehicles" / "dzielski_kurdila.toml").write_text(
        (ROOT / "data" / "vehicles" / "dzielski_kurdila.toml").read_text())
    (tmp_path / "data" / "scenarios" / "default.toml").write_text(scen)
    spec = _selftest(tmp_path)
    k1 = {t.key for t in sw.load_sweep(spec, root=tmp_path).tasks}
    (tmp_path / "data" / "scenarios" / "default.toml").write_text(scen.replace("n_trials    = 200", "n_trials    = 201"))
    k2 = {t.key for t in sw.load_sweep(spec, root=tmp_path).tasks}
    assert not k1 & k2


# ------------------------------------------------------------------------------ failures
@pytest.mark.parametrize("workers", [0, 2])
def test_a_failing_task_is_recorded_and_the_sweep_goes_on(tmp_path, workers, capsys):
    spec = _selftest(tmp_path, replicates=3, fail=1)
    out = tmp_path / "out"
    code = cli_main(["sweep", str(spec), "--workers", str(workers), "--out", str(out), "--quiet"])
    text = capsys.readouterr().err
    assert code == 1
    assert text.count("FAILED") == 2 and "fails on purpose" in text  # replicate 1, both scales
    assert len(list((out / "shards").glob("*.json"))) == 4  # the others finished
    assert len(list((out / "failed").glob("*.json"))) == 2
    assert not (out / "results.csv").exists()
    assert len(pd.read_csv(out / "results_partial.csv")) == 4
    manifest = json.loads((out / "manifest.json").read_text())
    assert not manifest["complete"] and len(manifest["failed"]) == 2


# ------------------------------------------------------------------------------ bad input
def _bad(tmp_path, old, new) -> Path:
    text = SMOKE.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, named", [
    ('seed          = 20261213', 'seed          = 20261213\nworkers = 3', "[sweep]: unknown key 'workers'"),
    ('[fixed]\n', '[fixed]\nq_fin = { value = 1.0, reason = "x" }\n', "[fixed].q_fin: unknown key"),
    ('values = [0.01, 1.0]', 'values = [0.01, "1.0"]', "[grid].q_pitch_rate.values[1]: expected a number"),
    ('n_trials = { value = 20,', 'n_trials = { value = 20.5,', "[fixed].n_trials.value: expected an integer"),
    ('unit = "s^2/rad^2"', 'unit = "rad"', "[grid].q_pitch_rate.unit"),
    ('reason = "N = 50', 'why = "N = 50', "[fixed].dt: unknown key 'why'"),
    ('dt       = { value = 0.05', 'dt       = { value = 0.07', "[fixed].horizon: expected a whole number"),
    ('task          = "design_point"', 'task          = "design"', "[sweep].task: expected one of"),
    ('values = ["paper", "consistent"]', 'values = ["paper", "printed"]', "[grid].variant.values[1]"),
    ('[fixed]', '[extra]\n[fixed]', "unknown section [extra]"),
])
def test_bad_sweep_file_exits_2_naming_the_key(tmp_path, capsys, old, new, named):
    path = _bad(tmp_path, old, new)
    out = tmp_path / "out"
    t0 = time.monotonic()
    code = cli_main(["sweep", str(path), "--workers", "0", "--out", str(out), "--quiet"])
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and named in err and str(path) in err, err
    assert elapsed < 10 and not out.exists()


def test_unreachable_scheduler_exits_2_naming_the_address(tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    out = tmp_path / "out"
    t0 = time.monotonic()
    code = cli_main(["sweep", str(SMOKE), "--scheduler", address, "--out", str(out)])
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and address in err and "unreachable" in err, err
    assert elapsed < 10 and not out.exists()


def test_bad_options_exit_2(tmp_path, capsys):
    assert cli_main(["sweep", str(SMOKE), "--workers", "-1"]) == 2
    assert cli_main(["sweep", str(SMOKE), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert cli_main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert "sweep file not found" in capsys.readouterr().err


# ------------------------------------------------------------------------------ the mathematics
SHIFT = """
[sweep]
name = "shift"
description = "d"
task = "prop1_search"
scenario_file = "data/scenarios/default.toml"
seed = 1
[grid]
shift = {{ values = [0, 7], reason = "depths" }}
sign = {{ values = [-1, 1], reason = "signs" }}
[fixed]
condition = {{ value = "{condition}", reason = "a family" }}
level = {{ value = 0.7, unit = "-", reason = "a level" }}
n_trials = {{ value = 8, reason = "few" }}
horizon = {{ value = 2.5, unit = "s", reason = "short" }}
dt = {{ value = 0.05, unit = "s", reason = "coarse" }}
"""


def test_prop1_task_is_the_search_row_and_its_delta_has_the_stated_norm(tmp_path):
    from supercav.studies import sweep_tasks as st
    from supercav.studies import uncertainty as U
    from supercav.studies.experiments import multiplicative_uncertainty

    path = tmp_path / "shift.toml"
    path.write_text(SHIFT.format(condition="shift"))
    sweep = sw.load_sweep(path, root=ROOT)
    assert sw.run_sweep(sweep, tmp_path / "o", workers=0, quiet=True).exit_code == 0
    df = pd.read_csv(tmp_path / "o" / "results.csv")
    assert len(df) == 4 and (df["delta_norm"] == 0.7).all() and df["causal"].all()
    for spec, (_, row) in zip(sweep.tasks, df.iterrows()):
        channel = st._channel(sweep.context, *st._design(spec))
        k, c = spec.param("shift"), spec.param("sign") * 0.7
        direct = U.search_row(channel, U.DeltaSpec("shift", 0.7, (("k", k), ("sign", spec.param("sign")))), 8)
        assert row["final_ratio"] == pytest.approx(direct["final_ratio"], rel=1e-10)
        assert row["n_rises"] == direct["n_rises"]
        assert row["counterexample"] == (row["n_rises"] > 0)
        # Delta = c S^k, formed densely from H and H_true = (I + c S^k) H
        H = channel.H
        D = multiplicative_uncertainty(H + c * np.eye(H.shape[0], k=-k) @ H, H)
        np.testing.assert_allclose(D, c * np.eye(H.shape[0], k=-k), atol=1e-9)
        assert abs(np.linalg.norm(D, 2) - 0.7) < 1e-9


def test_prop1_sweep_rejects_shift_parameters_for_other_families(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(SHIFT.format(condition="causal_random"))
    assert cli_main(["sweep", str(path), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    assert "[grid].shift: shift and sign apply to condition 'shift' only" in capsys.readouterr().err


def test_case2_task_agrees_with_the_generic_trial_runner(tmp_path):
    """The draw's final ratio (uncertainty.true_plant_row, SVD fast path) against run_trials
    on the true problem with the nominal model (literal dense GI step): two implementations."""
    from supercav.studies import sweep_tasks as st
    from supercav.studies.experiments import adaptive_from_scenario, perturb_matrices
    from supercav.ilc.algorithms import run_trials
    from supercav.vehicle.model import linearize, trim
    from supercav.vehicle.scenario import build_vehicle_ilc

    text = SHIFT.format(condition="x").replace('task = "prop1_search"', 'task = "case2_draw"')
    text = text.split("[grid]")[0] + """replicates = 2
[grid]
variant = { values = ["paper", "consistent"], reason = "both" }
[fixed]
n_trials = { value = 8, reason = "few" }
horizon = { value = 2.5, unit = "s", reason = "short" }
dt = { value = 0.05, unit = "s", reason = "coarse" }
"""
    path = tmp_path / "case2.toml"
    path.write_text(text.replace("seed = 1\nreplicates", "seed = 1\nreplicates"))
    sweep = sw.load_sweep(path, root=ROOT)
    assert len(sweep.tasks) == 4
    assert sw.run_sweep(sweep, tmp_path / "o", workers=0, quiet=True).exit_code == 0
    df = pd.read_csv(tmp_path / "o" / "results.csv")
    vehicle, scenario = st._load(sweep.context)
    for spec, (_, row) in zip(sweep.tasks, df.iterrows()):
        nominal = build_vehicle_ilc(vehicle, spec.variant, scenario, dt=0.05, horizon=2.5)
        lin = linearize(vehicle, spec.variant, trim(vehicle))
        mats = perturb_matrices(lin.A, lin.B, lin.C, 0.1, np.random.default_rng(spec.seed))
        true = build_vehicle_ilc(vehicle, spec.variant, scenario, dt=0.05, horizon=2.5, matrices=mats)
        alg = adaptive_from_scenario(nominal, dict(scenario.ilc), implementation="literal")
        en = run_trials(alg, true.problem, 8, model=nominal.H).error_norms
        assert row["final_ratio"] == pytest.approx(en[-1] / en[0], rel=1e-8)
        assert row["causal"] and row["delta_norm"] > 0
    assert df["seed"].is_unique  # each draw its own seed


def test_design_point_task_is_section3_design_point(serial):
    from supercav.vehicle.params import load_scenario, load_vehicle
    from supercav.studies.section3 import design_point

    scen = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    veh = load_vehicle(scen.vehicle_path(ROOT))
    df = pd.read_csv(serial)
    for _, row in df.iloc[[0, 5]].iterrows():
        ref = design_point(veh, scen, row["variant"], row["q_alpha"], row["q_pitch_rate"], row["r_fin"],
                           row["dt"], horizon=row["horizon"], n_trials=int(row["n_trials"]))
        assert row["classical_stalls"] == ref["stalls"] and row["n_positive"] == ref["n_positive"]
        assert row["classical_final_ratio"] == pytest.approx(ref["classical_final_ratio"], rel=1e-10)
