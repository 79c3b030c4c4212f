"""The sweep runner on hostile input and under faults (issue 24, section 4).

Links planted in the output folder, forged and deeply nested shards, scheduler addresses that
are not schedulers, signals during start-up and during the run, a killed main process, a dead
pool worker, a full disk. Each case failed on the runner before issue 24, or is a guarantee
kept from it. Runs that could hang run in a subprocess, stopped by the test in every case.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import http.server
import json
import math
import os
import random
import signal
import socket
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from supercav.runner import sweep as sw
from test_sweep import ENV, ROOT, SMOKE, selftest, start, stop, wait_for

SLEEPS = """
[sweep]
name = "rel"
description = "sweep reliability"
task = "selftest"
scenario_file = "data/scenarios/default.toml"
seed = 3
replicates = 2

[grid]
sleep_s = {{ values = [0.0, {slow}], unit = "s", reason = "two quick tasks, then two slow ones" }}
"""


def sleeps(tmp_path, slow: float) -> Path:
    path = tmp_path / "rel.toml"
    path.write_text(SLEEPS.format(slow=slow))
    return path


def pool_workers(pid: int, before: frozenset = frozenset()) -> list[int]:
    """Process-pool workers of ``pid`` (its children running multiprocessing's spawn_main), but not
    those in ``before`` (a Dask worker of the session's cluster is one too)."""
    found = []
    for entry in os.listdir("/proc"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            if entry.isdigit() and int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1]) == pid \
                    and b"spawn_main" in Path(f"/proc/{entry}/cmdline").read_bytes():
                found.append(int(entry))
    return [pid for pid in found if pid not in before]


def alive(pids) -> list[int]:
    out = []
    for pid in pids:
        with contextlib.suppress(OSError):
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                out.append(pid)
    return out


def shards(out: Path) -> list[Path]:
    return sorted((out / "shards").glob("*.json"))


@pytest.fixture
def finished(tmp_path):
    """A complete serial run of a 6-task selftest sweep: (sweep file, OUT, results.csv bytes)."""
    spec, out = selftest(tmp_path), tmp_path / "out"
    assert sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True).exit_code == 0
    return spec, out, (out / "results.csv").read_bytes()


# ------------------------------------------------------------------------ links in OUT
def test_links_at_the_old_temporary_names_do_not_make_it_write_outside(tmp_path):
    spec = selftest(tmp_path, replicates=1)
    out, victim = tmp_path / "out", tmp_path / "victim.txt"
    victim.write_text("the user's file\n")
    (out / "shards").mkdir(parents=True)
    pid = os.getpid()
    for task in sw.load_sweep(spec, root=ROOT).tasks:
        (out / "shards" / f".{task.key}.json.{pid}.tmp").symlink_to(victim)
    for name in ("manifest.json", "results.csv", "results_partial.csv"):
        (out / f".{name}.{pid}.tmp").symlink_to(victim)
    assert sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True).exit_code == 0
    assert victim.read_text() == "the user's file\n"
    assert len(shards(out)) == 2 and json.loads((out / "manifest.json").read_text())["complete"]


def test_a_rejected_shards_link_outside_never_receives_a_corrupt_shard(finished, capsys, tmp_path):
    spec, out, _ = finished
    outside = tmp_path / "outside"
    outside.mkdir()
    shards(out)[0].write_text('{"key": "trunc')
    (out / "rejected").mkdir()
    (out / "rejected" / "shards").symlink_to(outside)
    assert sw.main([str(spec), "--workers", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(out / "rejected" / "shards") in err and "not a folder" in err, err
    assert list(outside.iterdir()) == []


def test_a_truncated_shard_is_moved_aside_without_overwriting_and_rerun(finished, capsys):
    spec, out, table = finished
    bad = shards(out)[0]
    (out / "rejected" / "shards").mkdir(parents=True)
    (out / "rejected" / "shards" / bad.name).write_text("an earlier reject\n")
    bad.write_text(bad.read_text()[:40])
    assert sw.main([str(spec), "--workers", "0", "--out", str(out)]) == 0
    assert "moved aside shards/" in capsys.readouterr().out
    assert (out / "rejected" / "shards" / bad.name).read_text() == "an earlier reject\n"
    assert (out / "rejected" / "shards" / f"{bad.name}.1").read_text().startswith('{\n "key"')
    assert (out / "results.csv").read_bytes() == table


# ------------------------------------------------------------------------ shards with wrong types
@pytest.mark.parametrize("forge", ["string_in_a_float_column", "empty_rows", "wrong_spec", "bool_as_seconds",
                                   "extra_field", "nested_100k_deep", "failure_record_nested_100k_deep",
                                   "link_to_a_valid_shard_outside", "nan_value", "overflowing_value",
                                   "null_value", "two_rows", "ten_thousand_rows"])
def test_a_forged_shard_is_rejected_and_its_task_rerun(finished, forge, tmp_path):
    spec, out, table = finished
    path = shards(out)[1]
    data = json.loads(path.read_text())
    if forge == "string_in_a_float_column":
        data["rows"][0]["draw"] = "evil"
    elif forge == "empty_rows":
        data["rows"] = []
    elif forge == "wrong_spec":
        data["spec"]["replicate"] += 1
    elif forge == "bool_as_seconds":
        data["seconds"] = True
    elif forge == "extra_field":
        data["note"] = 1
    elif forge.endswith("rows"):  # of valid shape: each row as the task's own (results.csv grew by them)
        data["rows"] = data["rows"] * (2 if forge == "two_rows" else 10_000)
    text = json.dumps(data)
    if forge in ("nan_value", "overflowing_value", "null_value"):  # selftest declares no missing column
        text = text.replace(f'"draw": {json.dumps(data["rows"][0]["draw"])}', '"draw": ' + {
            "nan_value": "NaN", "overflowing_value": "1e999", "null_value": "null"}[forge])
        assert text != json.dumps(data)
    if forge.endswith("nested_100k_deep"):
        text = '{"key": ' + "[" * 100_000 + "]" * 100_000 + "}"
    if forge.startswith("failure_record"):
        path = out / "failed" / path.name
        path.unlink(missing_ok=True)
        (out / "shards" / path.name).unlink()
    if forge.startswith("link"):  # read without following it; the link itself is moved aside
        (tmp_path / "outside.json").write_text(text)
        path.unlink()
        path.symlink_to(tmp_path / "outside.json")
    else:
        path.write_text(text)
    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 0 and summary.n_ran == 1 and len(summary.rejected) == 1, summary.text()
    assert (out / "results.csv").read_bytes() == table and b"evil" not in table
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["last_run"]["moved_aside"][0]["moved_to"].startswith("rejected/")
    assert not forge.startswith("link") or (tmp_path / "outside.json").read_text() == text


def test_the_row_checks_name_the_column_and_the_count():
    assert sw.rows_problem([{"draw": math.nan, "scale_draw": 1.0}], "selftest") == \
        "rows.draw: expected a value (finite if a number), got nan"
    assert sw.rows_problem([{"draw": None}], "selftest") == "rows.draw: expected a value (finite if a number), got None"
    assert sw.rows_problem([{"a": 1.0}] * 3, "selftest") == "expected 1 row(s), the selftest task's, got 3"
    assert sw.rows_problem([{"level": math.nan, "delta_norm": None}], "prop1_adversarial") is None  # declared
    assert sw.rows_problem([{"level": math.inf}], "prop1_adversarial") == \
        "rows.level: expected a finite number or NaN, got inf"


def test_a_task_returning_a_non_finite_value_is_a_failure_not_a_shard(tmp_path, monkeypatch):
    """What a later run would reject is never written as a shard (it would be rerun forever)."""
    from supercav.studies import sweep_tasks

    spec, out = selftest(tmp_path, replicates=2), tmp_path / "out"
    kind = sweep_tasks.TASKS["selftest"]
    monkeypatch.setitem(sweep_tasks.TASKS, "selftest", dataclasses.replace(
        kind, function=lambda s, c: [{"draw": math.inf if s.replicate else 1.0, "scale_draw": 1.0}]))
    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 1 and summary.n_failed == 2 and len(shards(out)) == 2, summary.text()  # 2 scales
    assert "the task returned rows the sweep cannot keep: rows.draw: expected a value (finite if a number), " \
           "got inf" in summary.text()


def test_a_folder_at_a_stale_failure_record_is_moved_aside_not_a_failed_write(finished):
    """A finished task with a folder planted at failed/KEY.json: exit 0, the folder in rejected/failed/."""
    spec, out, table = finished
    key = shards(out)[0].name
    (out / "failed" / key).mkdir()
    (out / "failed" / key / "inside.txt").write_text("the user's\n")
    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 0 and summary.n_ran == 0, summary.text()
    assert f"moved aside failed/{key} -> rejected/failed/{key} (a stale failure record that is not a regular " \
           "file); its task runs again" in summary.text()
    assert (out / "rejected" / "failed" / key / "inside.txt").read_text() == "the user's\n"
    assert (out / "results.csv").read_bytes() == table and not (out / "failed" / key).exists()
    code = sw.main([str(spec), "--workers", "0", "--out", str(out), "--quiet"])  # and the next run too
    assert code == 0


# ------------------------------------------------------------------------ scheduler addresses
@contextlib.contextmanager
def listener(answer: bytes | None):
    """A TCP endpoint on 127.0.0.1 that accepts, then stays silent or sends ``answer``."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.1)
    done, conns = threading.Event(), []

    def serve():
        while not done.is_set():
            with contextlib.suppress(OSError):
                conn = server.accept()[0]
                conns.append(conn)
                conn.sendall(answer) if answer else None

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        done.set()
        thread.join(5)
        for conn in conns + [server]:
            conn.close()


@contextlib.contextmanager
def http_server():
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # its log is not the sweep's stderr
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


DEADLINE_S = 2.0  # the handshake's deadline in these tests (default 5 s); these cases always time out


@pytest.mark.parametrize("kind", ["silent", "http_server", "bytes_ff", "http_reply", "random"])
def test_an_address_that_is_not_a_scheduler_is_one_line_in_bounded_time(tmp_path, capsys, monkeypatch, kind):
    monkeypatch.setattr(sw, "SCHEDULER_TIMEOUT_S", DEADLINE_S)
    junk = {"silent": None, "bytes_ff": b"\xff" * 64, "random": random.Random(19).randbytes(4096),
            "http_reply": b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n"}
    with (http_server() if kind == "http_server" else listener(junk[kind])) as address:
        t0 = time.monotonic()
        code = sw.main([str(selftest(tmp_path)), "--scheduler", address, "--out", str(tmp_path / "out")])
        elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: scheduler {address} does not answer as a Dask scheduler"), err
    assert elapsed < DEADLINE_S + 10 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("address, named", [
    ("tcp://127.0.0.1:²", "port '²' is not an integer in [1, 65535]"),
    ("http://127.0.0.1:8786", "scheme 'http://' is not supported"),
    ("tcp://127.0.0.1:99999", "port '99999' is not an integer"),
    ("tcp://:8786", "expected tcp://HOST:PORT"),
    ("127.0.0.1", "expected tcp://HOST:PORT"),
])
def test_a_malformed_scheduler_address_is_one_line_at_once(tmp_path, capsys, address, named):
    assert sw.main([str(SMOKE), "--scheduler", address, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err and address in err and "Traceback" not in err, err


def test_a_scheduler_without_workers_is_waited_for_then_refused(tmp_path, capsys):
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        t0 = time.monotonic()
        code = sw.main([str(selftest(tmp_path)), "--scheduler", address, "--worker-wait", "1",
                        "--out", str(tmp_path / "out")])
        elapsed = time.monotonic() - t0
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 2, lines
    assert lines[0] == f"waiting up to 1 s for a worker to join the scheduler at {address} (it has none)"
    assert lines[1].startswith(f"error: scheduler {address} has no workers")
    assert elapsed < 15 and not (tmp_path / "out").exists()


# ------------------------------------------------------------------------ a lost Dask cluster
@contextlib.contextmanager
def cluster(tmp_path):
    """A scheduler and one worker without a nanny on 127.0.0.1, each its own process: (address, scheduler,
    worker); both killed at the end (a stopped one continued first)."""
    import subprocess
    import sys

    file, procs = tmp_path / "scheduler.json", []
    common = dict(cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                       "--port", "0", "--no-dashboard", "--scheduler-file", str(file)], **common))
        wait_for(lambda: file.is_file() and file.stat().st_size > 0, procs[0], seconds=60)
        time.sleep(0.2)  # the file is written whole, then read
        address = json.loads(file.read_text())["address"]
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--no-nanny",
                                       "--nthreads", "1", "--no-dashboard"], **common))
        watch = sw.ClusterWatch(address)
        wait_for(lambda: watch._identity().get("workers") or time.sleep(0.2), procs[1], seconds=60)  # joined
        yield address, *procs
    finally:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGCONT)
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)


@pytest.mark.parametrize("loss", ["worker killed", "scheduler stopped"])
def test_a_lost_cluster_is_noticed_in_bounded_time_exit_1_and_the_shards_kept(tmp_path, capsys, monkeypatch, loss):
    """The only worker (no nanny) SIGKILLed, or the scheduler SIGSTOPped, after the first shard: the
    heartbeat notices it (no answer within the handshake's deadline, or no worker for --worker-wait s)."""
    monkeypatch.setattr(sw, "SCHEDULER_TIMEOUT_S", DEADLINE_S)
    monkeypatch.setattr(sw, "HEARTBEAT_S", 0.5)
    out = tmp_path / "out"
    with cluster(tmp_path) as (address, scheduler, worker):
        victim, signum = (worker, signal.SIGKILL) if loss == "worker killed" else (scheduler, signal.SIGSTOP)
        threading.Thread(target=lambda: (wait_for(lambda: shards(out), seconds=60), os.kill(victim.pid, signum)),
                         daemon=True).start()
        t0 = time.monotonic()
        code = sw.main([str(sleeps(tmp_path, 0.5)), "--scheduler", address, "--out", str(out), "--worker-wait", "2",
                        "--quiet"])
        elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    lost = [line.strip() for line in err.splitlines() if "the cluster was lost" in line]
    assert code == 1 and len(lost) == 1 and "Traceback" not in err, err
    assert lost[0].startswith(f"the cluster was lost: the scheduler {address} " + (
        "has had no worker for" if loss == "worker killed" else f"does not answer (no answer within {DEADLINE_S:g} s, "
                                                                "2 times in a row: stopped or gone)"))
    assert lost[0].endswith("rerun to resume") and elapsed < 40, (elapsed, err)
    kept = shards(out)
    assert 1 <= len(kept) < 4 and (out / "results_partial.csv").is_file() and not (out / "results.csv").exists()
    assert json.loads((out / "manifest.json").read_text())["last_run"]["broken"] == lost[0].split("; ")[0]


# ------------------------------------------------------------------------ signals and kills
def test_pool_workers_do_not_outlive_a_killed_main_process(tmp_path):
    proc = start([sleeps(tmp_path, 30.0), "--workers", "2", "--out", tmp_path / "out", "--quiet"])
    try:
        wait_for(lambda: len(shards(tmp_path / "out")) >= 2, proc)  # the slow tasks are running
        workers = pool_workers(proc.pid)
        assert len(workers) == 2
        os.kill(proc.pid, signal.SIGKILL)  # the main process only, not its group
        wait_for(lambda: not alive(workers), seconds=20)
    finally:
        stop(proc)


def signal_when(condition, signals=1, settle_s: float = 0.0) -> threading.Thread:
    """SIGTERM to this process (the test runs the sweep in its main thread) once ``condition``, then
    ``settle_s`` later (time for the loop to submit the tasks that the condition's tasks made room for)."""
    def send():
        wait_for(condition)
        time.sleep(settle_s)
        for _ in range(signals):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.3)

    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    return thread


def test_sigterm_while_the_workers_start_stops_without_a_traceback(tmp_path, capfd):
    before = frozenset(pool_workers(os.getpid()))
    signal_when(lambda: pool_workers(os.getpid(), before))  # spawned, not yet warmed up
    summary = sw.run_sweep(sw.load_sweep(SMOKE), tmp_path / "out", workers=2)
    err = capfd.readouterr().err
    assert summary.exit_code == 130 and "Traceback" not in err and "Error" not in err, err
    assert "interrupted during start-up" in summary.text() and summary.n_ran == 0
    wait_for(lambda: not pool_workers(os.getpid(), before), seconds=10)


@pytest.mark.parametrize("signals", [1, 2])
def test_an_interrupt_keeps_the_finishing_tasks_and_a_second_stops_at_once(tmp_path, capfd, signals):
    out, before = tmp_path / "out", frozenset(pool_workers(os.getpid()))
    # the two quick ones are done; 0.3 s later both slow ones run (under load the loop may not yet have
    # submitted the second when the second quick shard appears: then only 3 tasks ever start)
    signal_when(lambda: len(shards(out)) >= 2, signals, settle_s=0.3)
    t0 = time.monotonic()
    summary = sw.run_sweep(sw.load_sweep(sleeps(tmp_path, 1.5 if signals == 1 else 60.0), root=ROOT), out, workers=2)
    err = capfd.readouterr().err
    assert summary.exit_code == 130 and "Traceback" not in err and "no more tasks start" in err, err
    assert "rerun to resume" in summary.text() and len(shards(out)) == (4 if signals == 1 else 2)
    assert len(pd.read_csv(out / "results_partial.csv" if signals == 2 else out / "results.csv")) == len(shards(out))
    assert json.loads((out / "manifest.json").read_text())["last_run"]["interrupted"]
    if signals == 2:
        assert time.monotonic() - t0 < 20 and not alive(pool_workers(os.getpid(), before))


def test_a_dead_pool_worker_is_one_broken_pool(tmp_path):
    spec, before = sw.load_sweep(sleeps(tmp_path, 60.0), root=ROOT), frozenset(pool_workers(os.getpid()))
    killer = threading.Thread(target=lambda: (wait_for(lambda: len(shards(tmp_path / "out")) >= 2),
                                              os.kill(pool_workers(os.getpid(), before)[0], signal.SIGKILL)),
                              daemon=True)
    killer.start()
    summary = sw.run_sweep(spec, tmp_path / "out", workers=2, quiet=True)
    assert summary.exit_code == 1 and summary.broken.startswith("the process pool broke"), summary.text()
    assert summary.n_failed == 0 and summary.text().count("broke") == 1 and len(shards(tmp_path / "out")) == 2


@pytest.mark.parametrize("workers", [0])
def test_a_full_disk_is_one_line_exit_1_and_the_shards_are_kept(tmp_path, capsys, monkeypatch, workers):
    real, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) > 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    out = tmp_path / "out"
    assert sw.main([str(selftest(tmp_path)), "--workers", str(workers), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and "rerun" in err, err
    assert len(shards(out)) == 2 and not list(out.rglob("*.tmp"))


def test_writes_wait_for_an_exchange_of_a_folder_above_out(tmp_path):
    """``reproduce`` holds ``.reports.write.lock`` exclusively while it exchanges ``reports/``."""
    import fcntl

    lock = tmp_path / ".reports.write.lock"
    lock.touch()
    out = tmp_path / "reports" / "sweeps" / "selftest"
    with open(lock) as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        runner = threading.Thread(target=sw.run_sweep, args=(sw.load_sweep(selftest(tmp_path), root=ROOT), out),
                                  kwargs={"workers": 0, "quiet": True})
        runner.start()
        time.sleep(1.0)
        assert not out.exists() or not shards(out)  # waiting for the exchange to end
    runner.join(30)
    assert not runner.is_alive() and len(shards(out)) == 6 and (out / "results.csv").is_file()
