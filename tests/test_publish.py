"""Publishing an output folder by one directory exchange (supercav/runner/publish.py), tested the
way it can fail: SIGKILL at many moments of a run, forged and swapped staging folders, stale
folders that are not ours, other writers, two runs, unusable output folders, a full disk.

The kill tests drive a child Python process through the stages of a run; it prints a marker at
each stage and sleeps, and the test kills it on the marker. The child restores the default SIGINT
handler: started from a background or ``nohup`` shell it inherits SIGINT ignored. Permission cases run as uid 65534
(``os.setuid`` in a subprocess) when the tests run as root, since root ignores permissions.
"""

import contextlib
import errno
import fcntl
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from supercav.runner import publish
from supercav.runner.publish import PublishError, Staging, exchange, out_problem, out_write_lock

ROOT = Path(__file__).resolve().parents[1]
IS_ROOT = os.geteuid() == 0
NOBODY = 65534


def state(root):
    """Type, mode and bytes (files) or target (links) of every entry below ``root``, and its mode."""
    result = {".": stat.S_IMODE(os.lstat(root).st_mode)}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(folder, name)
            st = path.lstat()
            rel = path.relative_to(root).as_posix()
            if stat.S_ISLNK(st.st_mode):
                result[rel] = ("link", os.readlink(path))
            elif stat.S_ISDIR(st.st_mode):
                result[rel] = ("dir", stat.S_IMODE(st.st_mode))
            else:
                result[rel] = ("file", stat.S_IMODE(st.st_mode), path.read_bytes())
    return result


def old_tree(out, outside=None):
    """An output folder as a previous run leaves it, with a user's files and links."""
    for rel, text in [("tables/t1.csv", "old t1\n"), ("tables/user_notes.txt", "mine\n"),
                      ("figures/f1.png", "old png\n"), ("README.md", "old readme\n"),
                      ("sweeps/s1/results.csv", "a,b\n1,2\n"), (".hidden", "dot\n"),
                      ("deep/a/b/c/d.txt", "deep\n")]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    (out / "tables" / "t1.csv").chmod(0o600)
    (out / "figures" / "run.sh").write_text("#!/bin/sh\n")
    (out / "figures" / "run.sh").chmod(0o755)
    (out / "deep" / "a").chmod(0o750)
    (out / "tables" / "latest").symlink_to("t1.csv")
    (out / "dangling").symlink_to("no/such/file")
    if outside is not None:
        (out / "tables" / "elsewhere").symlink_to(outside)


def write_outputs(tree):
    """The 'notebooks' of the test: replace one table, add one, replace the README."""
    (tree / "tables" / "t1.csv").write_text("new t1\n")
    (tree / "tables" / "t2.csv").write_text("new t2\n")
    (tree / "README.md").write_text("new readme\n")


def run(out, **kw):
    with Staging(out, **kw) as stage:
        write_outputs(stage.tree)
        stage.publish()


def stagings(parent):
    return sorted(p.name for p in Path(parent).iterdir() if ".staging-" in p.name)


@pytest.fixture
def outside(tmp_path):
    """A folder outside OUT that nothing may touch, with its state."""
    folder = tmp_path / "outside"
    (folder / "tables").mkdir(parents=True)
    (folder / "tables" / "victim.csv").write_text("victim\n")
    (folder / "tree" / "tables").mkdir(parents=True)
    (folder / "tree" / "tables" / "victim2.csv").write_text("victim\n")
    return folder


# --------------------------------------------------------------------------- SIGKILL at many moments

CHILD = r"""
import os, shutil, signal, sys, time
from pathlib import Path
from supercav.runner import publish
# Ctrl-C as in a terminal, also when the tests run from a background or nohup shell (SIGINT ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)
out, target, wait = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
def mark(name):
    print(name, flush=True)
    time.sleep(wait if name == target else 0)
real_copy, real_exchange, real_rmtree, copies = shutil.copy2, publish.exchange, shutil.rmtree, []
def copy(*args, **kw):
    copies.append(1)
    if len(copies) == 5:
        mark("copy")
    return real_copy(*args, **kw)
def exchange(*args):
    mark("before-exchange")
    real_exchange(*args)
    mark("after-exchange")
def rmtree(path, dir_fd=None, **kw):
    if path == "tree" and dir_fd is not None:  # the old tree: remove part of it, then wait
        os.unlink("tree/tables/t1.csv", dir_fd=dir_fd)
        mark("rmtree")
    real_rmtree(path, dir_fd=dir_fd, **kw)
rmtree.avoids_symlink_attacks = real_rmtree.avoids_symlink_attacks
shutil.copy2, publish.exchange, shutil.rmtree = copy, exchange, rmtree
mark("start")
with publish.Staging(out) as stage:
    mark("entered")
    (stage.tree / "tables" / "t1.csv").write_text("new t1\n")
    mark("writing-1")
    (stage.tree / "tables" / "t2.csv").write_text("new t2\n")
    mark("writing-2")
    (stage.tree / "README.md").write_text("new readme\n")
    mark("before-publish")
    stage.publish()
    mark("published")
mark("done")
"""


def child(out, target="", wait=10):
    """The child run into ``out``, sleeping ``wait`` s when it prints the marker ``target``."""
    return subprocess.Popen([sys.executable, "-c", CHILD, str(out), target, str(wait)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def kill_on(process, marker):
    """SIGKILL ``process`` when it prints ``marker``; the markers it printed."""
    seen = []
    for line in process.stdout:
        seen.append(line.strip())
        if seen[-1] == marker:
            process.send_signal(signal.SIGKILL)
            break
    process.wait(timeout=30)
    return seen


MOMENTS = {"copy": "old", "entered": "old", "writing-1": "old", "writing-2": "old",
           "before-publish": "old", "before-exchange": "old", "after-exchange": "new",
           "rmtree": "new", "published": "new"}


def test_sigkill_at_any_moment_leaves_old_or_new_tree_and_next_run_cleans_up(tmp_path, outside):
    """At 9 moments of a run, SIGKILL leaves OUT byte-identical to the old or the new tree."""
    reference = tmp_path / "ref" / "OUT"
    reference.parent.mkdir()
    old_tree(reference, outside)
    old = state(reference)
    done = child(reference)
    stdout, stderr = done.communicate(timeout=60)
    assert stdout.split()[-1] == "done", stderr
    new = state(reference)
    assert new != old and new["tables/t1.csv"][2] == b"new t1\n" and new["tables/user_notes.txt"]
    assert stagings(reference.parent) == []
    before_outside = state(outside)
    for moment, expected in MOMENTS.items():
        parent = tmp_path / moment
        parent.mkdir()
        old_tree(parent / "OUT", outside)
        seen = kill_on(child(parent / "OUT", moment), moment)
        assert seen[-1] == moment, seen
        assert state(parent / "OUT") == (old if expected == "old" else new), moment
        assert len(stagings(parent)) == 1, moment  # the dead run's stale staging folder
        run(parent / "OUT")  # the next run removes it and succeeds
        assert stagings(parent) == [] and state(parent / "OUT") == new, moment
    assert state(outside) == before_outside


def test_interrupt_while_working_removes_staging_and_leaves_out_unchanged(tmp_path):
    old_tree(tmp_path / "OUT")
    old = state(tmp_path / "OUT")
    process = child(tmp_path / "OUT", "writing-1")
    for line in process.stdout:
        if line.strip() == "writing-1":
            process.send_signal(signal.SIGINT)
            break
    process.communicate(timeout=30)
    assert process.returncode != 0
    assert state(tmp_path / "OUT") == old and stagings(tmp_path) == []


def test_interrupt_during_exchange_is_deferred_until_published(tmp_path):
    """SIGINT while the exchange runs is delivered after it: OUT is the new tree, not a mix."""
    reference = tmp_path / "ref" / "OUT"
    reference.parent.mkdir()
    old_tree(reference)
    child(reference).communicate(timeout=60)
    old_tree(tmp_path / "OUT")
    process = child(tmp_path / "OUT", "before-exchange", 0.5)
    seen = []
    for line in process.stdout:
        seen.append(line.strip())
        if seen[-1] == "before-exchange":
            process.send_signal(signal.SIGINT)
    process.wait(timeout=30)
    assert "after-exchange" in seen and "published" not in seen  # interrupted at publish's end
    assert "KeyboardInterrupt" in process.stderr.read()
    assert state(tmp_path / "OUT") == state(reference) and stagings(tmp_path) == []


# --------------------------------------------------------------------------- forged and swapped folders


def test_forged_journal_and_staging_folder_are_the_users_files(tmp_path, outside):
    """Issue 24's forgery: a journal and a staging folder with a link outside, planted in OUT."""
    out = tmp_path / "OUT"
    old_tree(out)
    (out / ".regeneration-in-progress").write_text(
        '{"staging": ".reproduce-staging-x", "entries": ["tables"], "notebooks": []}')
    (out / ".reproduce-staging-x" / "tree").mkdir(parents=True)
    (out / ".reproduce-staging-x" / "old").mkdir()
    (out / ".reproduce-staging-x" / "tree" / "tables").symlink_to(outside / "tables")
    before, before_outside = state(out), state(outside)
    run(out)
    after = state(out)
    for rel in [".regeneration-in-progress", ".reproduce-staging-x/tree/tables", "tables/user_notes.txt",
                "tables/latest", "figures/f1.png", "sweeps/s1/results.csv"]:
        assert after[rel] == before[rel], rel
    assert after["tables/t2.csv"][2] == b"new t2\n"
    assert state(outside) == before_outside


def test_staging_folder_swapped_for_a_link_while_publishing_moves_nothing_outside(tmp_path, outside):
    out = tmp_path / "OUT"
    before_outside = state(outside)
    stop, swaps = threading.Event(), []

    def swap_loop():
        while not stop.is_set():
            for name in stagings(tmp_path):
                path = tmp_path / name
                with contextlib.suppress(OSError):
                    if not path.is_symlink():
                        path.rename(tmp_path / ("moved" + name))
                        path.symlink_to(outside)
                        swaps.append(name)
                        time.sleep(0.0005)
                        path.unlink()
                        (tmp_path / ("moved" + name)).rename(path)

    results = []
    for attempt in range(15):
        shutil.rmtree(out, ignore_errors=True)
        old_tree(out)
        with Staging(out) as stage:
            write_outputs(stage.tree)
            for i in range(30):  # another writer's files, which the re-sync copies into the tree
                (out / "tables" / f"other{i}.csv").write_text("other\n")
            thread = threading.Thread(target=swap_loop)
            stop.clear()
            thread.start()
            try:
                stage.publish()
                results.append("published")
            except PublishError:
                results.append("refused")
            finally:
                stop.set()
                thread.join()
        assert (out / "tables" / "user_notes.txt").read_text() == "mine\n"
        for name in os.listdir(tmp_path):  # the loop may leave a moved staging folder behind
            if name.startswith("moved"):
                shutil.rmtree(tmp_path / name)
    assert state(outside) == before_outside, results
    assert len(swaps) >= 15  # the loop did swap while the runs published


def test_stale_folders_not_ours_are_never_removed(tmp_path, outside):
    out = tmp_path / "OUT"
    old_tree(out)
    link = tmp_path / ".OUT.staging-link"
    link.symlink_to(outside)
    other_kind = [tmp_path / ".OUT.staging-x.y", tmp_path / ".OTHER.staging-abc", tmp_path / "OUT.staging-abc"]
    for folder in other_kind:
        folder.mkdir()
    dead = tmp_path / ".OUT.staging-dead"
    (dead / "tree").mkdir(parents=True)
    live = tmp_path / ".OUT.staging-live"
    live.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time\nfd = os.open(sys.argv[1], os.O_RDONLY)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('locked', flush=True)\ntime.sleep(60)", str(live)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        foreign = tmp_path / ".OUT.staging-foreign"
        if IS_ROOT:
            foreign.mkdir()
            os.chown(foreign, NOBODY, NOBODY)
        before_outside = state(outside)
        run(out)
        assert link.is_symlink() and live.is_dir() and all(f.is_dir() for f in other_kind)
        assert not dead.exists()  # ours, unlocked: removed
        assert foreign.is_dir() == IS_ROOT
        assert state(outside) == before_outside
    finally:
        holder.kill()
        holder.wait()


# --------------------------------------------------------------------------- other writers, two runs


def test_users_and_other_writers_files_survive_the_publish(tmp_path):
    out = tmp_path / "OUT"
    old_tree(out)
    with Staging(out) as stage:
        write_outputs(stage.tree)
        with out_write_lock(out / "sweeps" / "s1"):  # a sweep writing while reproduce works
            (out / "sweeps" / "s1" / "results.csv").write_text("a,b\n3,4\n")
            (out / "sweeps" / "s1" / "shards").mkdir()
            (out / "sweeps" / "s1" / "shards" / "k.json").write_text("{}")
            (out / "sweeps" / "s1" / "shards").chmod(0o750)
        shutil.rmtree(out / "deep" / "a")  # a folder deleted, another replaced by a file
        shutil.rmtree(out / "figures")
        (out / "figures").write_text("a file now\n")
        (out / "user_new.txt").write_text("written meanwhile\n")
        (out / ".hidden").unlink()
        (out / "tables" / "latest").unlink()
        (out / "tables" / "latest").symlink_to("t2.csv")
        stage.publish()
    after = state(out)
    assert after["sweeps/s1/results.csv"][2] == b"a,b\n3,4\n"
    assert after["sweeps/s1/shards"] == ("dir", 0o750) and after["sweeps/s1/shards/k.json"][2] == b"{}"
    assert after["user_new.txt"][2] == b"written meanwhile\n" and ".hidden" not in after
    assert after["tables/latest"] == ("link", "t2.csv") and after["tables/t2.csv"][2] == b"new t2\n"
    assert after["tables/user_notes.txt"][2] == b"mine\n"
    assert after["figures"][2] == b"a file now\n" and after["deep"][0] == "dir"
    assert not [rel for rel in after if rel.startswith(("deep/a", "figures/"))]


def test_out_write_lock_is_shared_with_writers_and_excludes_the_publish(tmp_path):
    out = tmp_path / "OUT"
    old_tree(out)
    with Staging(out):
        lock = os.open(tmp_path / ".OUT.write.lock", os.O_RDONLY)
        try:
            with out_write_lock(out / "sweeps" / "s1"), out_write_lock(out / "sweeps"):
                fcntl.flock(lock, fcntl.LOCK_SH | fcntl.LOCK_NB)  # shared with other writers
                fcntl.flock(lock, fcntl.LOCK_UN)
                with pytest.raises(BlockingIOError):  # what publish takes
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(lock)
    with out_write_lock(tmp_path / "elsewhere" / "x"):  # no exchanged tree contains it: no lock
        pass


def test_a_path_changed_by_the_run_and_another_writer_is_a_conflict(tmp_path):
    out = tmp_path / "OUT"
    old_tree(out)
    with Staging(out) as stage:
        write_outputs(stage.tree)
        (out / "tables" / "t1.csv").write_text("someone else\n")
        before = state(out)
        with pytest.raises(PublishError) as error:
            stage.publish()
    assert error.value.exit_code == 1 and "\n" not in str(error.value)
    assert str(out / "tables" / "t1.csv") in str(error.value)
    assert state(out) == before and stagings(tmp_path) == []


def test_a_second_run_into_the_same_out_exits_2_or_waits(tmp_path):
    out = tmp_path / "OUT"
    old_tree(out)
    with Staging(out):
        with pytest.raises(PublishError) as error:
            Staging(out).__enter__()
        assert error.value.exit_code == 2
        assert str(error.value) == f"another reproduce is writing {out} (pid {os.getpid()})"
        order = []
        waiter = threading.Thread(target=lambda: (run(out, wait=True), order.append("second")))
        waiter.start()
        time.sleep(0.3)
        order.append("first done")
    waiter.join(timeout=30)
    assert order == ["first done", "second"] and stagings(tmp_path) == []


# --------------------------------------------------------------------------- refused before anything runs


def unprivileged(code, *args):
    """Run Python ``code`` as an unprivileged user (uid 65534 when root), or skip saying why.

    publish.py needs only the standard library, so a system Python 3.11 serves when uid 65534
    cannot run this one (a virtual environment below /root)."""
    def drop():
        if IS_ROOT:
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "HOME": "/tmp", "PYTHONPATH": str(ROOT)}
    problems = []
    for python in [p for p in [sys.executable, "/usr/bin/python3"] if os.path.exists(p)]:
        try:
            probe = subprocess.run([python, "-c", "import supercav.runner.publish"], cwd="/",
                                   preexec_fn=drop, capture_output=True, text=True, env=env, timeout=60)
        except PermissionError as exc:
            problems.append(f"{python}: {exc.strerror}")
            continue
        if probe.returncode == 0:
            return subprocess.run([python, "-c", code, *map(str, args)], cwd="/", preexec_fn=drop,
                                  capture_output=True, text=True, timeout=60, env=env)
        problems.append(f"{python}: " + (probe.stderr.strip().splitlines() or ["?"])[-1])
    pytest.skip("uid 65534 cannot run a Python that imports publish.py: " + "; ".join(problems))


@pytest.fixture
def workdir():
    """A folder uid 65534 can reach (pytest's tmp_path is below a folder private to root)."""
    path = Path(tempfile.mkdtemp(prefix="supercav-publish-"))
    path.chmod(0o755)
    yield path
    subprocess.run(["chmod", "-R", "u+rwx", str(path)], check=False)
    shutil.rmtree(path, ignore_errors=True)


ENTER = ("import sys\nfrom pathlib import Path\nfrom supercav.runner.publish import *\n"
         "try:\n    Staging(Path(sys.argv[1])).__enter__()\nexcept PublishError as e:\n    print(e.exit_code, e)")


def test_parent_or_a_folder_not_writable_is_refused_before_anything_is_created(workdir):
    """As uid 65534 (root ignores permissions): an unwritable parent, then an unwritable folder in OUT."""
    parent = workdir / "ro"
    old_tree(parent / "OUT")
    if IS_ROOT:
        subprocess.run(["chown", "-R", f"{NOBODY}:{NOBODY}", str(parent / "OUT")], check=True)
    parent.chmod(0o555)
    result = unprivileged(ENTER, parent / "OUT")
    assert result.stdout.strip() == f"2 --out {parent / 'OUT'}: its parent {parent} is not a writable folder", \
        result.stderr
    assert os.listdir(parent) == ["OUT"]
    parent.chmod(0o777)
    (parent / "OUT" / "figures").chmod(0o555)
    result = unprivileged(ENTER, parent / "OUT")
    assert result.stdout.strip() == f"2 --out {parent / 'OUT'}: {parent / 'OUT' / 'figures'} is not writable"
    assert os.listdir(parent) == ["OUT"]


@pytest.mark.parametrize("case", ["fifo", "socket", "symlink", "file", "below a file", "no parent"])
def test_unusable_out_is_refused_naming_the_path(tmp_path, case):
    out = tmp_path / "OUT"
    old_tree(out)
    if case == "fifo":
        os.mkfifo(out / "tables" / "pipe")
        expected, named = "is a special file", out / "tables" / "pipe"
    elif case == "socket":
        import socket
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(out / "s"))
        expected, named = "is a special file", out / "s"
    elif case == "symlink":
        (tmp_path / "L").symlink_to(out)
        out = named = tmp_path / "L"
        expected = "is a symbolic link, not a folder"
    elif case == "file":
        out = named = out / "README.md"
        expected = "is a file, not a folder"
    elif case == "below a file":
        out, named = out / "README.md" / "x", out / "README.md"
        expected = "is a file, not a folder"
    else:
        out, named = tmp_path / "missing" / "OUT", tmp_path / "missing"
        expected = "is not a writable folder"
    before = sorted(os.listdir(tmp_path))
    problem = out_problem(out)
    assert problem and expected in problem and str(named) in problem and "\n" not in problem
    with pytest.raises(PublishError) as error:
        Staging(out).__enter__()
    assert error.value.exit_code == 2 and str(error.value) == problem
    assert sorted(os.listdir(tmp_path)) == before  # no lock, no staging folder


def test_mount_points_are_refused(tmp_path):
    assert "is a mount point" in out_problem(Path("/dev/shm"))  # OUT itself, another filesystem
    out = tmp_path / "OUT"
    old_tree(out)
    (out / "mnt").mkdir()
    if not IS_ROOT or subprocess.run(["mount", "-t", "tmpfs", "none", str(out / "mnt")],
                                     capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root and CAP_SYS_ADMIN)")
    try:
        assert out_problem(out) == f"--out {out}: {out / 'mnt'} is a mount point"
        (out / "bound").mkdir()
        subprocess.run(["umount", str(out / "mnt")], check=True)
        subprocess.run(["mount", "--bind", str(out / "tables"), str(out / "bound")], check=True)
        assert out_problem(out) == f"--out {out}: {out / 'bound'} is a mount point"  # same filesystem
    finally:
        for name in ["mnt", "bound"]:
            subprocess.run(["umount", str(out / name)], capture_output=True)


def test_disk_full_during_the_copy_is_one_line_exit_1_out_unchanged(tmp_path, monkeypatch):
    out = tmp_path / "OUT"
    old_tree(out)
    before, real, calls = state(out), shutil.copy2, []

    def full(src, dst, **kw):
        calls.append(src)
        if len(calls) == 4:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return real(src, dst, **kw)

    monkeypatch.setattr(shutil, "copy2", full)
    with pytest.raises(PublishError) as error:
        run(out)
    message = str(error.value)
    assert error.value.exit_code == 1 and "\n" not in message
    assert message.startswith(f"cannot copy {out} into {tmp_path}/.OUT.staging-")
    assert message.endswith("No space left on device")
    assert state(out) == before and stagings(tmp_path) == []


def test_a_new_out_is_published_by_a_rename(tmp_path):
    out = tmp_path / "NEW"
    with Staging(out) as stage:
        (stage.tree / "tables").mkdir()
        write_outputs(stage.tree)
        stage.publish()
        stage.publish()  # only once
    assert state(out)["tables/t2.csv"][2] == b"new t2\n" and stagings(tmp_path) == []


# --------------------------------------------------------------------------- the exchange


def _two(tmp_path):
    for name in "ab":
        (tmp_path / name).mkdir()
        (tmp_path / name / f"in_{name}").write_text(name)
    return os.stat(tmp_path / "a").st_ino, os.stat(tmp_path / "b").st_ino


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="renameat2 is Linux's")
def test_exchange_is_one_atomic_renameat2_on_linux(tmp_path, monkeypatch):
    ino_a, ino_b = _two(tmp_path)
    monkeypatch.setattr(publish.os, "rename", None)  # no fallback: renameat2 or nothing
    exchange(tmp_path / "a", tmp_path / "b")
    assert os.stat(tmp_path / "a").st_ino == ino_b and os.stat(tmp_path / "b").st_ino == ino_a
    assert (tmp_path / "a" / "in_b").exists() and sorted(os.listdir(tmp_path)) == ["a", "b"]
    with pytest.raises(FileNotFoundError):
        exchange(tmp_path / "a", tmp_path / "missing")


def test_exchange_falls_back_to_renames_without_an_exchange_call(tmp_path, monkeypatch):
    ino_a, ino_b = _two(tmp_path)
    monkeypatch.setattr(publish, "SWAP_CALL", {})
    exchange(tmp_path / "a", tmp_path / "b")
    assert os.stat(tmp_path / "a").st_ino == ino_b and os.stat(tmp_path / "b").st_ino == ino_a
    assert sorted(os.listdir(tmp_path)) == ["a", "b"]
    old_tree(tmp_path / "OUT")
    run(tmp_path / "OUT")
    assert (tmp_path / "OUT" / "tables" / "t2.csv").read_text() == "new t2\n"


def test_files_appearing_and_vanishing_while_out_is_read_are_no_error(tmp_path):
    """A writer's temporary files come and go while OUT is checked and copied (not under the lock)."""
    out = tmp_path / "OUT"
    old_tree(out)
    stop = threading.Event()

    def churn():
        while not stop.is_set():
            for i in range(20):
                (out / "sweeps" / "s1" / f".k{i}.tmp").write_text("x")
            for i in range(20):
                (out / "sweeps" / "s1" / f".k{i}.tmp").unlink()

    thread = threading.Thread(target=churn)
    thread.start()
    try:
        for _ in range(20):
            assert out_problem(out) is None
    finally:
        stop.set()
        thread.join()
    run(out)
    assert not [p for p in (out / "sweeps" / "s1").iterdir() if p.suffix == ".tmp"]


def test_git_ignores_the_staging_folders_and_locks_beside_out():
    names = ["reports/../.reports.staging-a1_b/tree/x.csv", ".reports.lock", ".reports.write.lock",
             "scratch/../.scratch.staging-zz/tree"]
    result = subprocess.run(["git", "check-ignore", "--no-index", *names], cwd=ROOT, capture_output=True, text=True)
    assert result.stdout.split() == names
