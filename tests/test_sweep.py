"""The sweep runner: executors agree, resumability, failures, bad input, the committed sweeps.

``data/sweeps/smoke.toml`` (8 design points of N = 50) runs serially once per module; the
``selftest`` task kind (no model) is used where a sweep must be cheap or slow on purpose. The
Dask tests share one ``LocalCluster`` (one worker process) for the session.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from supercav.runner import sweep as sw
from supercav.studies import sweep_report as sr

ROOT = Path(__file__).resolve().parents[1]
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


def selftest(tmp_path, replicates=3, sleep=0.0, fail=-1, name="selftest.toml") -> Path:
    path = tmp_path / name
    path.write_text(SELFTEST.format(replicates=replicates, sleep=sleep, fail=fail))
    return path


def start(argv, **kw) -> subprocess.Popen:
    """``python -m supercav sweep ARGV`` in its own session (so a test can stop all of it)."""
    return subprocess.Popen([sys.executable, "-m", "supercav", "sweep", *map(str, argv)], env=ENV, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def stop(proc: subprocess.Popen) -> None:
    """Stop a process a test started, and whatever it spawned."""
    with __import__("contextlib").suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def wait_for(condition, proc=None, seconds=60.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert proc is None or proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.01)


@pytest.fixture(scope="session")
def dask_client():
    """One local Dask cluster (one worker process, one thread) for every Dask test."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster, set_as_default=False) as client:
        yield client


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    summary = sw.run_sweep(sw.load_sweep(SMOKE), out, workers=0, quiet=True)
    assert summary.exit_code == 0 and summary.n_ran == 8 and summary.n_reused == 0
    return out


def test_smoke_table_is_a_design_map(serial):
    df = pd.read_csv(serial / "results.csv")
    assert len(df) == 8 and set(df["variant"]) == {"paper", "consistent"}
    assert (df["indefinite"] == (df["n_positive"] > 0)).all()
    manifest = json.loads((serial / "manifest.json").read_text())
    assert manifest["complete"] and manifest["n_done"] == 8 and manifest["last_run"]["executor"] == "serial"


def test_a_pool_of_two_and_dask_give_byte_identical_tables(tmp_path, dask_client):
    """And the Dask worker is warmed up (the task kind's modules imported) before its first task."""
    spec = sw.load_sweep(selftest(tmp_path, replicates=2), root=ROOT)
    dask_client.run(lambda: sw.WARM_UPS.clear())
    tables = []
    for name, kw in (("serial", {"workers": 0}), ("pool", {"workers": 2}), ("dask", {"client": dask_client})):
        summary = sw.run_sweep(spec, tmp_path / name, quiet=True, **kw)
        assert summary.exit_code == 0 and summary.n_ran == 4, summary.text()
        tables.append((tmp_path / name / "results.csv").read_bytes())
    assert tables[0] == tables[1] == tables[2]
    assert list(dask_client.run(lambda: list(sw.WARM_UPS)).values()) == [["selftest"]]
    assert json.loads((tmp_path / "pool" / "manifest.json").read_text())["last_run"]["executor"] == "process pool of 2"


def test_kill_part_way_then_rerun_runs_only_the_missing_tasks(tmp_path):
    spec = selftest(tmp_path, replicates=5, sleep=0.1)  # 10 tasks, ~1 s serially
    ref = tmp_path / "ref"
    assert sw.run_sweep(sw.load_sweep(spec, root=ROOT), ref, workers=0, quiet=True).exit_code == 0
    out = tmp_path / "out"
    proc = start([spec, "--workers", "0", "--out", out, "--quiet"])
    try:
        wait_for(lambda: len(list((out / "shards").glob("*.json"))) >= 3, proc)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        stop(proc)
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "shards").glob("*.json")}
    assert 3 <= len(kept) < 10 and not (out / "results.csv").exists()
    assert sw.main([str(spec), "--out", str(out), "--collect"]) == 0  # runs nothing
    assert len(pd.read_csv(out / "results_partial.csv")) == len(kept)
    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 0 and summary.n_reused == len(kept) and summary.n_ran == 10 - len(kept)
    assert all((out / "shards" / n).stat().st_mtime_ns == m for n, m in kept.items())
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    assert not (out / "results_partial.csv").exists() and not list(out.rglob("*.tmp"))


def test_a_failing_task_is_recorded_and_the_sweep_goes_on(tmp_path, capsys):
    spec = selftest(tmp_path, replicates=3, fail=1)
    assert sw.main([str(spec), "--workers", "0", "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.count("FAILED") == 2 and "SelfTestFailure" in err and "results.csv not written" in err
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["n_done"] == 4 and len(manifest["failed"]) == 2 and not manifest["complete"]


def test_a_changed_scenario_is_not_served_from_old_shards(tmp_path):
    (tmp_path / "data" / "scenarios").mkdir(parents=True)
    (tmp_path / "data" / "vehicles").mkdir()
    for rel in ("data/scenarios/default.toml", "data/vehicles/dzielski_kurdila.toml"):
        (tmp_path / rel).write_text((ROOT / rel).read_text())
    spec = selftest(tmp_path, replicates=1)
    assert sw.run_sweep(sw.load_sweep(spec, root=tmp_path), tmp_path / "o", workers=0, quiet=True).n_ran == 2
    scenario = (ROOT / "data/scenarios/default.toml").read_text()
    (tmp_path / "data/scenarios/default.toml").write_text(scenario + "\n# a comment: the values are the same\n")
    assert sw.run_sweep(sw.load_sweep(spec, root=tmp_path), tmp_path / "o", workers=0, quiet=True).n_ran == 0
    changed = scenario.replace("n_trials    = 200", "n_trials    = 201", 1)
    assert changed != scenario
    (tmp_path / "data/scenarios/default.toml").write_text(changed)
    assert sw.run_sweep(sw.load_sweep(spec, root=tmp_path), tmp_path / "o", workers=0, quiet=True).n_ran == 2


@pytest.mark.parametrize("old, new, named", [
    ("seed = 7", "seed = -1", "[sweep].seed"),
    ("seed = 7", 'seed = "7"', "[sweep].seed"),
    ("seed = 7", "seed = 7\nworkers = 2", "[sweep].workers"),
    ('unit = "s", reason', 'unit = "min", reason', "[fixed].sleep_s.unit"),
    (', reason = "an axis"', "", "[grid].scale.reason"),
    ('reason = "an axis"', 'reason = " "', "[grid].scale.reason"),
    ("values = [1.0, 2.0]", "values = [1.0, 1.0]", "[grid].scale.values"),
    ("values = [1.0, 2.0]", 'values = [1.0, "x"]', "[grid].scale.values[1]"),
    ("value = 0.0,", "value = 99.0,", "[fixed].sleep_s: expected"),
    ("[fixed]", "[fixed]\nbogus = { value = 1, reason = \"r\" }", "[fixed].bogus"),
    ("replicates = 3", "replicates = 30000", "[grid]"),
    ('task = "selftest"', 'task = "nope"', "[sweep].task"),
])
def test_a_bad_sweep_file_is_one_line_exit_2_naming_the_key(tmp_path, capsys, old, new, named):
    text = SELFTEST.format(replicates=3, sleep=0.0, fail=-1)
    assert old in text
    (tmp_path / "bad.toml").write_text(text.replace(old, new, 1))
    assert sw.main([str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path / "bad.toml") in err and named in err and "expected" in err, err
    assert not (tmp_path / "out").exists()


def test_a_sweep_above_the_cost_limit_is_refused_with_the_estimate(tmp_path, capsys):
    text = SMOKE.read_text().replace("value = 0.05,", "value = 0.001,").replace("value = 20,", "value = 5000,")
    (tmp_path / "long.toml").write_text(text.replace("value = 2.5,", "value = 4.0,"))
    assert sw.main([str(tmp_path / "long.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "above 30 min" in err and "--allow-long" in err and "8 tasks" in err, err
    assert not (tmp_path / "out").exists()


def test_workers_are_capped_by_the_cpus_and_the_tasks():
    assert sw.pool_size(64, 1000, cpus=2)[0] == 4 and sw.pool_size(8, 3, cpus=2) == (3, sw.pool_size(8, 3, cpus=2)[1])
    assert sw.pool_size(None, 100, cpus=2) == (2, None)


def test_the_committed_sweeps_are_current_and_keyed_as_before():
    """Same shard keys and input fingerprints as the code that ran them: no rerun needed."""
    status = sr.sweep_status(ROOT / "reports" / "sweeps", ROOT).set_index("sweep")
    for name in sr.SWEEPS:
        sweep = sw.load_sweep(ROOT / "data" / "sweeps" / f"{name}.toml", root=ROOT)
        manifest = sr.read_manifest(ROOT / "reports" / "sweeps", name)
        assert manifest["inputs_fingerprint"] == sweep.context.fingerprint and status.loc[name, "current"]
        assert manifest["n_tasks"] == len(sweep.tasks) and manifest["sweep_file_sha256"] == sweep.file_sha256
        keys = set(sr.read_results(ROOT / "reports" / "sweeps", name)["key"])
        assert keys == {t.key[:12] for t in sweep.tasks} or manifest["n_done"] < len(sweep.tasks)


def test_a_sweep_that_is_not_committed_writes_into_scratch(tmp_path):
    sweep = sw.load_sweep(SMOKE)
    assert sw.default_out_dir(sweep, ROOT) == ROOT / "scratch" / "sweeps" / "smoke"
    committed = sw.load_sweep(ROOT / "data" / "sweeps" / "design_map.toml")
    assert sw.default_out_dir(committed, ROOT) == ROOT / "reports" / "sweeps" / "design_map"
    copy = tmp_path / "design_map.toml"
    copy.write_text((ROOT / "data" / "sweeps" / "design_map.toml").read_text())
    assert sw.default_out_dir(sw.load_sweep(copy, root=ROOT), ROOT) == ROOT / "scratch" / "sweeps" / "design_map"


def test_the_inputs_fingerprint_reads_values_not_comments():
    """A comment or layout change keeps every shard key; a changed value (or its source text) re-keys."""
    scen = (ROOT / "data" / "scenarios" / "default.toml").read_text()
    veh = (ROOT / "data" / "vehicles" / "dzielski_kurdila.toml").read_text()
    base = sw.SweepContext(scen, veh, "s.toml", "v.toml").fingerprint
    commented = "# a new comment\n" + scen.replace("\n", "   # trailing\n", 1).replace(" = ", "=", 3)
    assert sw.SweepContext(commented, veh, "s.toml", "v.toml").fingerprint == base
    assert sw.SweepContext(scen, veh + "\n\n# more\n", "elsewhere.toml", "v2.toml").fingerprint == base
    changed = scen.replace("value = 0.1,", "value = 0.11,", 1)
    assert changed != scen and sw.SweepContext(changed, veh, "s.toml", "v.toml").fingerprint != base
    assert sw.SweepContext(veh, scen, "s.toml", "v.toml").fingerprint != base  # which file is which counts
