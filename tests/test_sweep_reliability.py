"""Issue 19, items 3-7 (and two sweep items of issue 16): the sweep runner on bad input.

A scheduler that does not answer, answers junk or has no workers; shards and failure records
that are truncated, corrupt or forged; sweeps too long to start; interrupts, a dead pool
worker, a full disk; unusable output folders; where a sweep writes by default; the warm-up of
Dask workers. Runs that could hang on the old code run in a subprocess with a timeout.
"""

from __future__ import annotations

import contextlib
import errno
import http.server
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from supercav.runner import sweep as sw
from supercav.runner.cli import main as cli_main

from test_reliability import IS_ROOT, UNPRIVILEGED, _ENV, _unprivileged_python_problem, workdir  # noqa: F401
from test_sweep import DASK, ENV, ROOT, SMOKE, _free_port, _stop

SWEEP = """
[sweep]
name = "rel"
description = "sweep reliability"
task = "selftest"
scenario_file = "data/scenarios/default.toml"
seed = 3
replicates = {replicates}

[grid]
sleep_s = {{ values = {sleeps}, unit = "s", reason = "short and long tasks" }}

[fixed]
fail_replicate = {{ value = {fail}, reason = "the failure path" }}
"""

#: Runs ``supercav.runner.sweep.main`` with module constants set and, optionally, a slow collection
#: that touches a marker file when it starts (so a test can signal during it).
WRAPPER = """
import json, sys, time
from pathlib import Path
import supercav.runner.sweep as sw
cfg = json.loads(sys.argv[1])
for name, value in cfg.get("set", {}).items():
    setattr(sw, name, value)
if cfg.get("slow_collect"):
    real = sw.results_table
    def slow(*args, **kwargs):
        Path(cfg["marker"]).touch()
        time.sleep(cfg["slow_collect"])
        return real(*args, **kwargs)
    sw.results_table = slow
sys.exit(sw.main(cfg["argv"]))
"""


def _sweep_file(tmp_path, sleeps=(0.0,), replicates=2, fail=-1, name="rel.toml") -> Path:
    path = tmp_path / name
    path.write_text(SWEEP.format(sleeps=json.dumps(list(sleeps)), replicates=replicates, fail=fail))
    return path


def _start(argv, **cfg) -> subprocess.Popen:
    cfg = {"argv": [str(a) for a in argv], **cfg}
    return subprocess.Popen([sys.executable, "-c", WRAPPER, json.dumps(cfg)], env=ENV, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _shards(out) -> list[Path]:
    return sorted((Path(out) / "shards").glob("*.json"))


def _wait_for(condition, proc, seconds=60.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.01)


def _group_gone(pgid, seconds=5.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def _cli(argv, capsys):
    t0 = time.monotonic()
    code = cli_main(["sweep", *[str(a) for a in argv]])
    captured = capsys.readouterr()
    return code, captured.out, captured.err, time.monotonic() - t0


# ------------------------------------------------------------------------------ 3. scheduler
@contextlib.contextmanager
def _listener(answer: bytes | None):
    """A TCP endpoint on 127.0.0.1 that accepts and then stays silent or sends ``answer``."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.1)
    done, conns = threading.Event(), []

    def serve():
        while not done.is_set():
            try:
                conn, _ = server.accept()
            except (socket.timeout, OSError):
                continue
            conns.append(conn)
            if answer is not None:
                with contextlib.suppress(OSError):
                    conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        done.set()
        thread.join(5)
        for conn in conns:
            conn.close()
        server.close()


@contextlib.contextmanager
def _http_server():
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


#: The handshake's deadline in these tests (the default is 5 s): a shorter wait, same path.
DEADLINE_S = 1.0


def _sweep_against(address, out, *extra):
    """``sweep --scheduler address`` in a subprocess (the old code could hang for good)."""
    proc = _start([SMOKE, "--scheduler", address, "--out", out, *extra],
                  set={"SCHEDULER_TIMEOUT_S": DEADLINE_S})
    t0 = time.monotonic()
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f"sweep --scheduler {address} did not answer within 60 s")
    finally:
        _stop(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), \
        time.monotonic() - t0


JUNK = {
    "silent": None,
    "bytes_ff": b"\xff" * 64,
    "http_reply": b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n",  # 3.07 EiB frame
    "random": random.Random(19).randbytes(4096),
}


def test_a_silent_scheduler_address_is_one_line_in_bounded_time(tmp_path):
    with _listener(None) as address:
        run, elapsed = _sweep_against(address, tmp_path / "out")
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr
    assert lines[0].startswith(f"error: scheduler {address} does not answer as a Dask scheduler "
                               f"(no answer to distributed's handshake within {DEADLINE_S:g} s")
    assert elapsed < DEADLINE_S + 15  # the handshake's deadline, plus start-up
    assert not (tmp_path / "out").exists()


def test_a_plain_http_server_is_one_line_in_bounded_time(tmp_path):
    with _http_server() as address:
        run, elapsed = _sweep_against(address, tmp_path / "out")
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr
    assert f"scheduler {address} does not answer as a Dask scheduler" in lines[0]
    assert elapsed < DEADLINE_S + 15 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", [k for k in JUNK if JUNK[k] is not None])
def test_a_scheduler_address_answering_junk_is_one_line(tmp_path, capsys, kind):
    """In process (each ends within distributed's own timeouts even on the old code)."""
    with _listener(JUNK[kind]) as address:
        code, _, err, elapsed = _cli([SMOKE, "--scheduler", address, "--out", tmp_path / "out"],
                                     capsys)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: scheduler {address} does not answer as a Dask scheduler (its "
                          "answer is not distributed's protocol: ")
    assert elapsed < sw.SCHEDULER_TIMEOUT_S + 5 and not (tmp_path / "out").exists()


def test_a_scheduler_without_workers_is_waited_for_then_refused(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    proc = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                             "--no-dashboard", "--no-show"], env=ENV, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:  # until it listens
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1):
                break
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.2)
        run, elapsed = _sweep_against(address, tmp_path / "out", "--worker-wait", "1")
    finally:
        _stop(proc)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 2, run.stderr
    assert lines[0] == f"waiting up to 1 s for a worker to join the scheduler at {address} (it has none)"
    assert lines[1].startswith(f"error: scheduler {address} has no workers (found 0 workers, "
                               "0 threads after waiting 1 s)")
    assert elapsed < 20 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("address, named", [
    ("http://127.0.0.1:8786", "scheme 'http://' is not supported"),
    ("tls://127.0.0.1:8786", "scheme 'tls://' is not supported"),
    ("tcp://127.0.0.1:99999", "port '99999' is not an integer in [1, 65535]"),
    ("tcp://127.0.0.1:0", "port '0' is not an integer in [1, 65535]"),
    ("tcp://127.0.0.1:abc", "port 'abc' is not an integer"),
    ("tcp://:8786", "expected tcp://HOST:PORT"),
    ("127.0.0.1", "expected tcp://HOST:PORT"),
])
def test_a_bad_scheduler_scheme_or_port_is_one_line_at_once(tmp_path, capsys, address, named):
    code, _, err, elapsed = _cli([SMOKE, "--scheduler", address, "--out", tmp_path / "out"], capsys)
    assert code == 2 and err.count("\n") == 1 and named in err and address in err, err
    assert elapsed < 3 and not (tmp_path / "out").exists()


def test_dask_workers_are_warmed_up_before_their_first_task(tmp_path):
    """As the process pool's initializer: the task modules are imported before any task, so
    the first task's time (and the first progress estimate) are not the imports'."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        summary = sw.run_sweep(sw.load_sweep(SMOKE), tmp_path, client=client, quiet=True)
        (state,) = client.run(lambda: dict(sw._PROCESS_STATE)).values()
    assert summary.exit_code == 0
    assert state["warm_ups"] == 1 and state["tasks_before_warm_up"] == 0 and state["tasks"] == 8


# ------------------------------------------------------------------------------ 4. shards
@pytest.fixture
def finished(tmp_path):
    """A complete run of a 4-task sweep: (sweep file, output folder, results.csv bytes)."""
    spec = _sweep_file(tmp_path, sleeps=[0.0, 0.01])
    out = tmp_path / "out"
    assert sw.run_sweep(sw.load_sweep(spec), out, workers=0, quiet=True).exit_code == 0
    return spec, out, (out / "results.csv").read_bytes()


def test_a_truncated_shard_is_moved_aside_and_its_task_runs_again(finished, capsys):
    spec, out, reference = finished
    victim = _shards(out)[1]
    truncated = victim.read_bytes()[:40]
    victim.write_bytes(truncated)
    # --collect: no traceback, the shard named and moved aside, the table partial
    code, stdout, err, _ = _cli([spec, "--out", out, "--collect"], capsys)
    assert code == 0, err
    assert f"moved aside shards/{victim.name} -> rejected/shards/{victim.name} (not valid JSON" in stdout
    assert (out / "rejected" / "shards" / victim.name).read_bytes() == truncated  # kept, not deleted
    assert not victim.exists() and (out / "results_partial.csv").is_file()
    assert json.loads((out / "manifest.json").read_text())["n_done"] == 3
    # a rerun runs that task only and the table is the reference again
    code, stdout, err, _ = _cli([spec, "--workers", "0", "--out", out, "--quiet"], capsys)
    assert code == 0, err
    assert (out / "results.csv").read_bytes() == reference
    assert json.loads(victim.read_text())["status"] == "ok"


def test_a_corrupt_failure_record_is_moved_aside_and_its_task_runs_again(tmp_path, capsys):
    spec = _sweep_file(tmp_path, replicates=2, fail=1)  # replicate 1 fails: one record
    out = tmp_path / "out"
    code, *_ = _cli([spec, "--workers", "0", "--out", out, "--quiet"], capsys)
    (record,) = sorted((out / "failed").glob("*.json"))
    record.write_text('{"key": "')
    for argv in ([spec, "--out", out, "--collect"], [spec, "--workers", "0", "--out", out]):
        code, stdout, err, _ = _cli(argv, capsys)
        assert "Traceback" not in err
    assert code == 1 and err.count("FAILED") == 1  # the task ran again and failed again
    assert (out / "rejected" / "failed" / record.name).read_text() == '{"key": "'
    assert json.loads(record.read_text())["status"] == "failed"


def _forge(out, how):
    """Forge one shard of ``out`` in a way a hand edit or an attacker might."""
    a, b = _shards(out)[:2]
    data = json.loads(a.read_text())
    if how == "another_tasks_shard":  # a valid shard of task b under a's name
        a.write_text(b.read_text())
    elif how == "spec_changed":
        data["spec"]["sleep_s"] = 5.0
        a.write_text(json.dumps(data))
    elif how == "extra_column":
        data["rows"][0]["injected"] = 1.0
        a.write_text(json.dumps(data))
    elif how == "missing_column":
        del data["rows"][0]["draw"]
        a.write_text(json.dumps(data))
    elif how == "non_scalar_value":
        data["rows"][0]["draw"] = [1, 2]
        a.write_text(json.dumps(data))
    elif how == "failed_status":
        data["status"] = "failed"
        a.write_text(json.dumps(data))
    elif how == "not_an_object":
        a.write_text("[1, 2, 3]")
    elif how == "symlink":
        elsewhere = out.parent / "elsewhere.json"
        elsewhere.write_text(a.read_text())
        a.unlink()
        a.symlink_to(elsewhere)
    return a


@pytest.mark.parametrize("how, reason", [
    ("another_tasks_shard", "the spec hash inside it is not its file name"),
    ("spec_changed", "its spec is not the spec of the task its name hashes"),
    ("extra_column", "its columns differ from the task's (injected)"),
    ("missing_column", "its columns differ from the task's (draw)"),
    ("non_scalar_value", "row value 'draw' is not a scalar"),
    ("failed_status", "status 'failed', expected 'ok'"),
    ("not_an_object", "expected a JSON object, got list"),
    ("symlink", "cannot be read"),
])
def test_a_forged_shard_is_checked_against_its_spec(finished, capsys, how, reason):
    spec, out, reference = finished
    forged = _forge(out, how)
    code, stdout, err, _ = _cli([spec, "--workers", "0", "--out", out], capsys)
    assert code == 0, err
    assert f"moved aside shards/{forged.name} -> rejected/shards/{forged.name} ({reason}" in stdout
    assert (out / "results.csv").read_bytes() == reference  # the task ran again
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["last_run"]["ran"] == 1 and manifest["last_run"]["moved_aside"][0]["reason"] \
        .startswith(reason)


def test_stale_failure_records_are_not_listed(finished, capsys):
    spec, out, reference = finished
    shard = json.loads(_shards(out)[0].read_text())
    stale = {**shard, "status": "failed", "rows": [], "error": "RuntimeError: an old failure"}
    (out / "failed" / f"{shard['key']}.json").write_text(json.dumps(stale))  # has since succeeded
    other = {**stale, "key": "0" * 64}  # a task of another sweep: not this sweep's failure
    (out / "failed" / f"{'0' * 64}.json").write_text(json.dumps(other))
    code, stdout, err, _ = _cli([spec, "--out", out, "--collect"], capsys)
    assert code == 0 and "0 failed" in stdout, stdout + err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["failed"] == [] and manifest["complete"]
    assert not (out / "failed" / f"{shard['key']}.json").exists()  # superseded by the shard
    assert (out / "failed" / f"{'0' * 64}.json").exists()  # not this sweep's: left alone
    assert (out / "results.csv").read_bytes() == reference


# ------------------------------------------------------------------------------ 5. cost
BIG = """
[sweep]
name = "big"
description = "too long"
task = "design_point"
scenario_file = "data/scenarios/default.toml"
seed = 1
replicates = {replicates}
[grid]
variant = {{ values = ["paper", "consistent"], reason = "both" }}
q_pitch_rate = {{ values = {q}, unit = "s^2/rad^2", reason = "many" }}
[fixed]
dt = {{ value = {dt}, unit = "s", reason = "fine" }}
horizon = {{ value = 4.0, unit = "s", reason = "long" }}
n_trials = {{ value = {n_trials}, reason = "many" }}
"""


def _never_runs(*args, **kwargs):
    raise AssertionError("the sweep must be refused before anything runs")


@pytest.mark.parametrize("replicates, n_q, dt, n_trials, named", [
    # the issue's: 50,000 tasks at N = 4000 and 5000 trials (about 6.8 h a task)
    (500, 50, 0.001, 5000, "one task is estimated at 6.75 h, above the limit of 30 min per task"),
    # each task under 30 min (about 21 min), but 100 of them: about 34.5 h in all
    (25, 2, 0.002, 1000, "the tasks are estimated at 34.5 h in all, above the limit of 24 h"),
])
def test_a_sweep_above_the_cost_limit_is_refused_with_the_estimate(tmp_path, capsys, monkeypatch,
                                                                   replicates, n_q, dt, n_trials,
                                                                   named):
    path = tmp_path / "big.toml"
    q = [round(0.01 * (i + 1), 4) for i in range(n_q)]
    path.write_text(BIG.format(replicates=replicates, q=q, dt=dt, n_trials=n_trials))
    monkeypatch.setattr(sw, "run_sweep", _never_runs)
    code, _, err, elapsed = _cli([path, "--workers", "2", "--out", tmp_path / "out"], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert named in err and "tasks, at most about" in err and "--allow-long" in err
    assert not (tmp_path / "out").exists() and elapsed < 30


def test_allow_long_runs_it_and_the_estimate_is_printed_either_way(tmp_path, capsys, monkeypatch):
    path = tmp_path / "big.toml"
    path.write_text(BIG.format(replicates=1, q=[0.01], dt=0.001, n_trials=5000))
    calls = []

    def fake_run(sweep, out, **kwargs):
        calls.append(len(sweep.tasks))
        return sw.SweepSummary(sweep.name, len(sweep.tasks), 0, 0, 0)

    monkeypatch.setattr(sw, "run_sweep", fake_run)
    code, _, err, _ = _cli([path, "--workers", "0", "--out", tmp_path / "out", "--allow-long"], capsys)
    assert code == 0 and calls == [2]
    assert "estimate: 2 tasks, at most about 13.5 h of task time in all" in err
    assert "(--allow-long)" in err
    monkeypatch.undo()
    code, _, err, _ = _cli([SMOKE, "--workers", "0", "--out", tmp_path / "smoke"], capsys)
    assert code == 0 and "estimate: 8 tasks, at most about" in err


def test_workers_are_capped_by_the_tasks_and_the_cpus(tmp_path, capsys, monkeypatch):
    spec = _sweep_file(tmp_path, replicates=1)  # 1 task
    code, _, err, _ = _cli([spec, "--workers", "3", "--out", tmp_path / "a"], capsys)
    assert code == 0 and "note: --workers 3 capped to 1 (only 1 tasks to run)" in err
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["last_run"]["executor"] \
        == "process pool of 1"
    monkeypatch.setattr(sw.os, "cpu_count", lambda: 1)
    spec = _sweep_file(tmp_path, replicates=3, name="six.toml")  # 6 tasks
    code, _, err, _ = _cli([spec, "--workers", "3", "--out", tmp_path / "b"], capsys)
    assert code == 0 and "note: --workers 3 capped to 2 (at most 2 per CPU; this machine has 1)" in err
    assert json.loads((tmp_path / "b" / "manifest.json").read_text())["last_run"]["executor"] \
        == "process pool of 2"


# ------------------------------------------------------------------------------ 6. interrupts
@pytest.mark.parametrize("how", ["ctrl_c_to_the_process_group", "sigterm_to_the_main_process"])
def test_a_first_interrupt_cancels_the_queue_keeps_finishing_tasks_and_exits_130(tmp_path, how):
    spec = _sweep_file(tmp_path, sleeps=[0.0, 1.0, 60.0])  # 2 instant, 2 of 1 s, 2 of 60 s
    out = tmp_path / "out"
    grace = 3.0
    proc = _start([spec, "--workers", "2", "--out", out, "--quiet"], set={"INTERRUPT_GRACE_S": grace})
    try:
        _wait_for(lambda: len(_shards(out)) >= 2, proc)  # the 1-s tasks are running now
        signalled = time.monotonic()
        if how == "ctrl_c_to_the_process_group":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        elapsed = time.monotonic() - signalled
        assert _group_gone(proc.pid), "worker processes were left running"
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert elapsed < grace + 8, elapsed  # the grace, then the 60-s tasks' workers are stopped
    assert len(_shards(out)) == 4  # the two running at the signal finished and were kept
    assert not list((out / "failed").glob("*.json"))  # nothing recorded as failed
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["last_run"]["interrupted"] and manifest["n_done"] == 4
    assert len(pd.read_csv(out / "results_partial.csv")) == 4


@pytest.mark.parametrize("how", ["sigterm_to_the_main_process", "ctrl_c_to_the_process_group"])
def test_a_second_interrupt_stops_the_workers_at_once(tmp_path, how):
    """(The selftest task sleeps, and a sleep ends at a Ctrl-C that reaches it: the old code
    passed the process-group case by accident; a model task in numpy does not end so.)"""
    spec = _sweep_file(tmp_path, sleeps=[0.0, 30.0])
    out = tmp_path / "out"
    proc = _start([spec, "--workers", "2", "--out", out, "--quiet"], set={"INTERRUPT_GRACE_S": 60.0})
    try:
        _wait_for(lambda: len(_shards(out)) >= 2, proc)
        signalled = time.monotonic()
        for _ in range(2):
            if how == "ctrl_c_to_the_process_group":
                os.killpg(proc.pid, signal.SIGINT)
            else:
                proc.send_signal(signal.SIGTERM)
            time.sleep(0.5)
        _, err = proc.communicate(timeout=60)
        elapsed = time.monotonic() - signalled
        assert _group_gone(proc.pid)
    finally:
        _stop(proc)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert elapsed < 10, elapsed  # neither the 60-s grace nor the 30-s tasks
    assert len(_shards(out)) == 2


def test_pool_workers_cannot_get_a_ctrl_c_before_they_ignore_it():
    """The pool spawns its workers inside submit(): SIGINT is blocked around it, so a worker
    still starting (before its initializer ignores SIGINT) cannot print a traceback at a
    Ctrl-C to the process group. (A stress of 10 runs, Ctrl-C at a random moment of the
    start-up, gave one worker traceback without the block, none with it.)"""
    backend = sw._PoolBackend(1, "selftest")
    try:
        with backend.spawning():
            fut = backend.executor.submit(signal.pthread_sigmask, signal.SIG_BLOCK, [])
        assert signal.SIGINT in fut.result(timeout=60)  # blocked in the worker from its birth
        assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])  # not here
    finally:
        backend.close(cancel=True)


def test_an_interrupt_on_dask_cancels_the_queue_and_keeps_finishing_tasks(tmp_path, monkeypatch):
    from distributed import Client, LocalCluster

    spec = _sweep_file(tmp_path, sleeps=[0.0, 1.0, 30.0])
    out, signalled = tmp_path / "out", []
    monkeypatch.setattr(sw, "INTERRUPT_GRACE_S", 3.0, raising=False)

    def as_the_old_main_did(signum, frame):  # so that the old code is interrupted, not killed
        raise KeyboardInterrupt

    def interrupt_after_two_shards():
        deadline = time.monotonic() + 60
        while len(_shards(out)) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        signalled.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.signal(signal.SIGTERM, as_the_old_main_did)
    try:
        with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster, Client(cluster) as client:
            threading.Thread(target=interrupt_after_two_shards, daemon=True).start()
            summary = sw.run_sweep(sw.load_sweep(spec), out, client=client, quiet=True)
            elapsed = time.monotonic() - signalled[0]
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert summary.exit_code == 130 and summary.interrupted
    assert elapsed < 3.0 + 5, elapsed  # the grace, not the 30-s tasks
    assert len(_shards(out)) == 4  # the 1-s tasks running at the signal were kept


@pytest.mark.parametrize("signals", [1, 2])
def test_sigterm_during_the_bookkeeping_no_traceback_no_hang(tmp_path, signals):
    spec = _sweep_file(tmp_path, replicates=1)
    out, marker = tmp_path / "out", tmp_path / "collecting"
    proc = _start([spec, "--workers", "0", "--out", out, "--quiet"], slow_collect=3.0,
                  marker=str(marker))
    try:
        _wait_for(marker.exists, proc)
        signalled = time.monotonic()
        for _ in range(signals):
            proc.send_signal(signal.SIGTERM)
            time.sleep(0.3)
        _, err = proc.communicate(timeout=30)
        elapsed = time.monotonic() - signalled
    finally:
        _stop(proc)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert len(_shards(out)) == 1 and not list(out.glob(".*.tmp"))
    if signals == 1:  # the bookkeeping is finished, then exit 130
        assert (out / "results.csv").is_file() and (out / "manifest.json").is_file()
    else:  # a second signal stops it at once
        assert elapsed < 2.5 and "interrupted while writing the tables" in err


def _pool_workers(pid):
    import psutil

    return [p for p in psutil.Process(pid).children(recursive=True)
            if "spawn_main" in " ".join(p.cmdline())]


def test_a_dead_pool_worker_is_one_broken_pool_not_a_failure_per_task(tmp_path, capsys):
    spec = _sweep_file(tmp_path, sleeps=[0.0, 1.5], replicates=3)  # 3 instant, 3 of 1.5 s
    out = tmp_path / "out"
    proc = _start([spec, "--workers", "2", "--out", out, "--quiet"])
    try:
        _wait_for(lambda: len(_shards(out)) >= 3, proc)
        _pool_workers(proc.pid)[0].kill()  # as the OOM killer would
        _, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 1 and "Traceback" not in err, err
    assert err.count("the process pool broke") == 1
    assert "not recorded as failures; rerun the same command to resume" in err
    assert "FAILED" not in err and not list((out / "failed").glob("*.json"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["failed"] == [] and "process pool broke" in manifest["last_run"]["broken"]
    kept = len(_shards(out))
    code, stdout, err, _ = _cli([spec, "--workers", "2", "--out", out], capsys)
    assert code == 0 and f"{kept} reused from shards" in stdout, stdout + err


# ------------------------------------------------------------------------------ 7. --out, disk
def test_a_bad_out_is_one_line_exit_2(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    cases = [(afile, f"--out {afile} exists and is not a folder"),
             (afile / "sub" / "out", f"--out {afile / 'sub' / 'out'}: cannot be created, {afile} is "
                                     "a file, not a folder")]
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "shards").symlink_to(tmp_path)
    cases.append((linked, f"--out {linked}: {linked / 'shards'} is a symbolic link"))
    for out, named in cases:
        code, _, err, _ = _cli([SMOKE, "--workers", "0", "--out", out], capsys)
        assert code == 2 and err.strip().splitlines() == [f"error: {named}"], err
    assert afile.read_text() == "mine\n" and sorted(p.name for p in linked.iterdir()) == ["shards"]


def test_an_unwritable_out_is_one_line_exit_2(workdir):
    if IS_ROOT:
        problem = _unprivileged_python_problem()
        if problem:
            pytest.skip(problem)
    (workdir / "ro").mkdir()
    if not IS_ROOT:
        (workdir / "ro").chmod(0o555)
    prefix = UNPRIVILEGED if IS_ROOT else []
    for out, named in [(workdir / "ro", f"--out {workdir / 'ro'} is not writable"),
                       (workdir / "ro" / "new", f"--out {workdir / 'ro' / 'new'}: cannot be created, "
                                                f"{workdir / 'ro'} is not writable")]:
        run = subprocess.run([*prefix, sys.executable, "-m", "supercav", "sweep", str(SMOKE),
                              "--workers", "0", "--out", str(out)], capture_output=True, text=True,
                             timeout=120, env={**_ENV, "PYTHONPATH": str(ROOT)}, cwd="/")
        assert run.returncode == 2, run.stderr
        assert run.stderr.strip().splitlines()[-1].startswith(f"error: {named}"), run.stderr
        assert "Traceback" not in run.stderr
    assert not list((workdir / "ro").iterdir())


@pytest.mark.parametrize("workers", [0, 2])
def test_a_full_disk_is_one_line_exit_1_and_the_shards_are_kept(tmp_path, capsys, monkeypatch,
                                                                 workers):
    spec = _sweep_file(tmp_path, sleeps=[0.0, 0.2], replicates=3)  # 6 tasks
    out = tmp_path / "out"
    real_fsync, calls = os.fsync, []

    def fsync(fd):  # the third shard and everything after it: the disk is full
        calls.append(fd)
        if len(calls) >= 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(sw.os, "fsync", fsync)
    code, stdout, err, elapsed = _cli([spec, "--workers", workers, "--out", out, "--quiet"], capsys)
    monkeypatch.undo()
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("error: cannot write ") and "No space left on device" in lines[0]
    assert "the 2 finished tasks are kept" in lines[0] and "rerun the same command" in lines[0]
    assert len(_shards(out)) == 2 and not list((out / "shards").glob(".*"))  # no half files
    assert elapsed < 30
    code, *_ = _cli([spec, "--workers", "0", "--out", out, "--quiet"], capsys)
    assert code == 0 and len(_shards(out)) == 6  # the same command resumes


# ------------------------------------------------------------------------------ issue 16
def _fake_checkout(tmp_path) -> Path:
    root = tmp_path / "checkout"
    shutil.copytree(ROOT / "data", root / "data")
    (root / "notebooks").mkdir()
    shutil.copy(ROOT / "pyproject.toml", root)
    return root


def test_a_sweep_that_is_not_committed_writes_into_scratch(tmp_path, capsys, monkeypatch):
    root = _fake_checkout(tmp_path)
    monkeypatch.setenv("SUPERCAV_ROOT", str(root))
    code, _, err, _ = _cli([root / "data" / "sweeps" / "smoke.toml", "--workers", "0", "--quiet"],
                           capsys)
    assert code == 0, err
    assert (root / "scratch" / "sweeps" / "smoke" / "results.csv").is_file()
    assert not (root / "reports").exists()  # nothing untracked in the committed tree
    # the committed sweeps keep reports/sweeps/NAME; a copy of one elsewhere does not
    design = sw.load_sweep(ROOT / "data" / "sweeps" / "design_map.toml", root=ROOT)
    assert sw.default_out_dir(design, ROOT) == ROOT / "reports" / "sweeps" / "design_map"
    shutil.copy(ROOT / "data" / "sweeps" / "design_map.toml", tmp_path / "design_map.toml")
    copy = sw.load_sweep(tmp_path / "design_map.toml", root=ROOT)
    assert sw.default_out_dir(copy, ROOT) == ROOT / "scratch" / "sweeps" / "design_map"
