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
import stat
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


def tree(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` (links not followed): its kind and its bytes or link target."""
    found = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(folder, name)
            mode = os.lstat(path).st_mode
            found[path.relative_to(root).as_posix()] = (
                ("link", os.readlink(path)) if stat.S_ISLNK(mode) else ("dir",) if stat.S_ISDIR(mode)
                else ("file", path.read_bytes()) if stat.S_ISREG(mode) else ("other", stat.S_IFMT(mode)))
    return found


def refused(spec: Path, out: Path, capsys, *extra: str) -> str:
    """Run the sweep command on ``out``: it must exit 2 with one line on stderr, nothing on stdout,
    and leave the tree of ``out`` byte-identical; that line (without "error: ")."""
    before = tree(out)
    assert sw.main([str(spec), "--workers", "0", "--out", str(out), *extra]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and captured.err.startswith("error: "), captured
    assert tree(out) == before
    return captured.err.removeprefix("error: ").rstrip("\n")


def test_a_truncated_shard_is_refused_and_nothing_goes_to_a_rejected_link(finished, capsys, tmp_path):
    """A link at the old rejected/shards folder receives nothing: a bad shard is refused, not moved."""
    spec, out, _ = finished
    outside = tmp_path / "outside"
    outside.mkdir()
    bad = shards(out)[0]
    bad.write_text(bad.read_text()[:40])
    (out / "rejected").mkdir()
    (out / "rejected" / "shards").symlink_to(outside)
    line = refused(spec, out, capsys)
    assert line.startswith(f"{bad}: Invalid JSON: EOF while parsing") and "expected a shard in JSON" in line, line
    assert line.endswith("; remove or restore this file, then rerun (a removed shard's task runs again); nothing "
                         "was run, written or moved"), line
    assert list(outside.iterdir()) == []
    assert refused(spec, out, capsys, "--collect") == line  # --collect refuses it as well


def test_two_bad_shards_name_the_first_and_count_the_other(finished, capsys):
    spec, out, _ = finished
    first, second = shards(out)[:2]
    first.write_text("{")
    second.write_text("[]")
    line = refused(spec, out, capsys)
    assert line.startswith(f"{first}: ") and line.endswith(f"; 1 more bad file(s) in {out}; nothing was run, "
                                                          "written or moved") and str(second) not in line, line


FORGED = {  # forge: what the one line says after the shard's path
    "string_in_a_float_column": "row 1 column draw is a string ('evil'); expected a number, as in most of the 6 "
                                "shards of this sweep",
    "empty_rows": "rows, error and seconds do not fit its status; expected rows, no error and finite seconds in "
                  "a shard",
    "wrong_spec": "its key or spec is not that of task ",
    "bool_as_seconds": "seconds: expected a valid number, got bool True",
    "extra_field": "note: unknown key; expected the keys: key, spec, status, rows, error, seconds, pid",
    "nested_100k_deep": "Invalid JSON: recursion limit exceeded",
    "failure_record_nested_100k_deep": "Invalid JSON: recursion limit exceeded",
    "link_to_a_valid_shard_outside": "expected a regular file of at most 16,777,216 bytes, got a symbolic link",
    # of valid shape (issue 33, case 10): selftest declares no column that may be missing
    "nan_value": "row 1 column draw is NaN; expected a value, finite if a number (the task kind selftest "
                 "declares it never missing)",
    "overflowing_value": "row 1 column draw is inf; expected a value, finite if a number (the task kind "
                         "selftest declares it never missing)",
    "null_value": "row 1 column draw is null; expected a value, finite if a number (the task kind selftest "
                  "declares it never missing)",
    "two_rows": "2 rows; expected 1 (the task kind selftest declares 1 row(s) a task)",
    "ten_thousand_rows": "10000 rows; expected 1 (the task kind selftest declares 1 row(s) a task)",
}


@pytest.mark.parametrize("forge", list(FORGED))
def test_a_forged_shard_is_refused_naming_it_and_nothing_runs_or_moves(finished, forge, tmp_path, capsys):
    """Exit 2, one line naming the file and what was expected, the folder byte-identical (before
    issue 33 the file was moved into rejected/ and its task rerun, exit 0)."""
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
        (out / "shards" / path.name).unlink()
    if forge.startswith("link"):  # read without following it
        (tmp_path / "outside.json").write_text(text)
        path.unlink()
        path.symlink_to(tmp_path / "outside.json")
    else:
        path.write_text(text)
    line = refused(spec, out, capsys)
    assert line.startswith(f"{path}: {FORGED[forge]}"), line
    assert line.endswith("; remove or restore this file, then rerun (a removed shard's task runs again); nothing "
                         "was run, written or moved"), line
    assert (out / "results.csv").read_bytes() == table and not (out / "rejected").exists()
    assert not forge.startswith("link") or (tmp_path / "outside.json").read_text() == text
    with pytest.raises(sw.SweepSpecError, match="nothing was run"):  # the function refuses as the command
        sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    path.unlink()  # the remedy the line names: the task runs again and the table is as before
    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 0 and summary.n_ran == 1 and (out / "results.csv").read_bytes() == table


def test_the_row_checks_name_the_row_the_column_and_the_count():
    assert sw.rows_problem([{"draw": math.nan, "scale_draw": 1.0}], "selftest") == \
        "row 1 column draw is NaN; expected a value, finite if a number (the task kind selftest declares it " \
        "never missing)"
    assert sw.rows_problem([{"draw": None}], "selftest").startswith("row 1 column draw is null; expected a value")
    assert sw.rows_problem([{"a": 1.0}] * 3, "selftest") == \
        "3 rows; expected 1 (the task kind selftest declares 1 row(s) a task)"
    assert sw.rows_problem([{"level": math.nan, "delta_norm": None}], "prop1_adversarial") is None  # declared
    assert sw.rows_problem([{"level": 1.0}, {"level": -math.inf}], "prop1_adversarial") in (
        "row 2 column level is -inf; expected a finite number, or NaN or null for a missing value (the task "
        "kind prop1_adversarial declares it may be missing)",
        "2 rows; expected 1 (the task kind prop1_adversarial declares 1 row(s) a task)")
    assert sw.rows_problem([{"level": math.inf}], "prop1_adversarial") == \
        "row 1 column level is inf; expected a finite number, or NaN or null for a missing value (the task " \
        "kind prop1_adversarial declares it may be missing)"


def test_a_task_returning_a_non_finite_value_is_a_failure_not_a_shard(tmp_path, monkeypatch):
    """What a later run would refuse is never written as a shard (the sweep could never resume)."""
    from supercav.studies import sweep_tasks

    spec, out = selftest(tmp_path, replicates=2), tmp_path / "out"
    kind = sweep_tasks.TASKS["selftest"]
    monkeypatch.setitem(sweep_tasks.TASKS, "selftest", dataclasses.replace(
        kind, function=lambda s, c: [{"draw": math.inf if s.replicate else 1.0, "scale_draw": 1.0}]))
    summary = sw.run_sweep(sw.load_sweep(spec, root=ROOT), out, workers=0, quiet=True)
    assert summary.exit_code == 1 and summary.n_failed == 2 and len(shards(out)) == 2, summary.text()  # 2 scales
    assert "the task returned rows the sweep cannot keep: row 1 column draw is inf; expected a value, finite " \
           "if a number" in summary.text()


@pytest.mark.parametrize("planted", ["folder", "link", "fifo"])
def test_a_non_file_at_a_failure_record_is_refused_not_moved(finished, capsys, tmp_path, planted):
    """Issue 33, case 11: a folder (or a link, a FIFO) at failed/KEY.json of a finished task made
    every run exit 1 ("rerun to resume"), then was moved into rejected/failed/: now exit 2 naming
    it, the folder and what it holds untouched."""
    spec, out, table = finished
    key = shards(out)[0].name
    path = out / "failed" / key
    if planted == "folder":
        path.mkdir()
        (path / "inside.txt").write_text("the user's\n")
    elif planted == "link":
        (tmp_path / "the_users.json").write_text("the user's\n")
        path.symlink_to(tmp_path / "the_users.json")
    else:
        os.mkfifo(path)
    kind = {"folder": "a folder", "link": "a symbolic link", "fifo": "a FIFO"}[planted]
    assert refused(spec, out, capsys) == (
        f"{path}: a failure record of a finished task that is {kind}; expected a regular file (the sweep writes "
        "no other); remove or restore this file, then rerun (a removed shard's task runs again); nothing was run, "
        "written or moved")
    assert (out / "results.csv").read_bytes() == table and not (out / "rejected").exists()


def test_a_folder_at_the_failure_record_of_an_unfinished_task_is_refused(finished, capsys):
    spec, out, _ = finished
    shard = shards(out)[0]
    shard.unlink()
    (out / "failed" / shard.name).mkdir()
    assert refused(spec, out, capsys).startswith(f"{out / 'failed' / shard.name}: expected a regular file of at "
                                                 "most 16,777,216 bytes, got a folder; remove or restore")


def test_a_stale_failure_record_file_is_removed_as_a_rerun_would(finished, capsys):
    """The one legitimately recoverable case: a failure record (a regular file) of a task that has
    a valid shard (a run killed between writing the shard and removing the record): removed, exit 0."""
    spec, out, table = finished
    shard = shards(out)[0]
    record = json.loads(shard.read_text()) | {"status": "failed", "rows": [], "error": "RuntimeError: earlier"}
    (out / "failed" / shard.name).write_text(json.dumps(record))
    assert sw.main([str(spec), "--workers", "0", "--out", str(out), "--quiet"]) == 0
    assert not (out / "failed" / shard.name).exists() and (out / "results.csv").read_bytes() == table
    assert json.loads((out / "manifest.json").read_text())["failed"] == []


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
