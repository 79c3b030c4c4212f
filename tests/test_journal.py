"""Issue 19, items 1-2 and 7: the swap journal of ``reproduce`` is untrusted input.

``OUT/.regeneration-in-progress`` may have been written by anyone who can write into ``OUT``,
or be truncated by a crash. Every case here checks that a journal failing a check is reported
on one line (exit 1) and that nothing is moved, deleted or chmod-ed, inside or outside ``OUT``
(bytes and modes compared before and after, dot entries included).

Root-safe cases run in process with a stand-in notebook executor; the cases that need a user
whom permissions restrict run ``tests/fault_run.py`` as uid 65534 (see tests/test_reliability.py).
"""

import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import Capture
from supercav.runner import reproduce as rp
from supercav.runner import staging

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))
import fixture_specs  # noqa: E402,F401

from test_reliability import (  # noqa: E402
    IS_ROOT, _give_to_runner, run_unprivileged, tree_state, workdir)  # noqa: F401 (fixture)
from test_reproduce import NB_A, NB_B, _Killed, _old_ab, fake_execute  # noqa: E402

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}


def _state(*roots):
    return [tree_state(r) for r in roots] + [stat.S_IMODE(os.lstat(r).st_mode) for r in roots]


def _run(out, monkeypatch, notebooks=(NB_A,)):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    err = Capture()
    code = rp.reproduce(out, notebooks=list(notebooks), log=Capture(), error_log=err)
    return code, err


# --------------------------------------------------------------------------- 1. security


def _attack(base):
    """The layout of issue 19's shell script: OUT is shared, base/home is the victim's."""
    out = base / "shared" / "OUT"
    for folder in (base / "home", out / "home", out / ".reproduce-staging-evil" / "old",
                   base / "shared" / "att" / "a" / "b", base / "shared" / "att" / "home"):
        folder.mkdir(parents=True)
    (base / "home" / "dotfile").write_text("real\n")
    (base / "shared" / "att" / "home" / "dotfile").write_text("PAYLOAD\n")
    (out / ".reproduce-staging-evil" / "tree").symlink_to(base / "shared" / "att" / "a" / "b")
    (out / staging.COMMIT_MARKER).write_text(
        '{"notebooks":[],"staging":".reproduce-staging-evil","entries":["../../home/dotfile"]}\n')
    return out


def test_the_issues_attack_script_replaces_nothing_outside_out(tmp_path):
    """The shell script of the issue, command for command (``reproduce --only 01 --quick``)."""
    out = _attack(tmp_path)
    before = _state(tmp_path / "home", tmp_path / "shared")
    started = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "supercav", "reproduce", "--only", "01", "--quick",
                          "--out", str(out)], env=ENV, cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 1, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: the swap journal ")
    assert str(out / staging.COMMIT_MARKER) in lines[0]
    assert "'../../home/dotfile' is not a single path component" in lines[0]
    assert "nothing was moved or deleted" in lines[0]
    assert (tmp_path / "home" / "dotfile").read_text() == "real\n"
    assert _state(tmp_path / "home", tmp_path / "shared") == before
    assert time.monotonic() - started < 60  # refused before any notebook ran


def test_the_attack_as_an_unprivileged_victim(workdir):
    """The victim is an ordinary user (uid 65534 when the tests run as root)."""
    out = _attack(workdir)
    _give_to_runner(workdir / "home")
    _give_to_runner(out)
    before = _state(workdir / "home", workdir / "shared")
    result = run_unprivileged(out)
    assert result.returncode == 1, result.stderr
    assert result.stderr.count("\n") == 1 and "is not a single path component" in result.stderr
    assert (workdir / "home" / "dotfile").read_text() == "real\n"
    assert _state(workdir / "home", workdir / "shared") == before


def _staging_elsewhere(tmp_path, out):
    """A real folder outside OUT that looks like a staging folder (tree/ holds a figures/)."""
    target = tmp_path / "elsewhere"
    (target / "tree" / "figures").mkdir(parents=True)
    (target / "tree" / "figures" / "fx_a.png").write_text("planted\n")
    (target / "old").mkdir()
    return target


def test_a_symlinked_staging_folder_is_refused_and_out_keeps_its_mode(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    _old_ab(out)
    out.chmod(0o755)
    target = _staging_elsewhere(tmp_path, out)
    (out / ".reproduce-staging-link").symlink_to(target)
    (out / staging.COMMIT_MARKER).write_text(json.dumps(
        {"notebooks": ["nb_ok_a"], "staging": ".reproduce-staging-link", "entries": ["figures"]}))
    before = _state(out, target)
    code, err = _run(out, monkeypatch)
    assert code == 1 and len(err.lines) == 1, err.lines
    assert f"the staging folder {out / '.reproduce-staging-link'} is a symbolic link" in err.text
    assert _state(out, target) == before  # OUT still 0755, nothing moved through the link


@pytest.mark.parametrize("link", ["tree", "old"])
def test_a_symlinked_tree_or_old_is_refused(tmp_path, monkeypatch, link):
    out = tmp_path / "reports"
    _old_ab(out)
    target = _staging_elsewhere(tmp_path, out)
    fake = out / ".reproduce-staging-fake"
    (fake / ("old" if link == "tree" else "tree") / "figures").mkdir(parents=True)
    (fake / link).symlink_to(target / link)
    (out / staging.COMMIT_MARKER).write_text(json.dumps(
        {"notebooks": ["nb_ok_a"], "staging": fake.name, "entries": ["figures"]}))
    before = _state(out, target)
    code, err = _run(out, monkeypatch)
    assert code == 1 and len(err.lines) == 1, err.lines
    assert f"{fake / link} is a symbolic link" in err.text
    assert _state(out, target) == before


def _fake_staging(out, entry="figures"):
    """A well-formed staging folder in OUT with a new ``entry`` in tree/."""
    fake = out / ".reproduce-staging-x1"
    (fake / "tree" / entry).mkdir(parents=True)
    (fake / "tree" / entry / "fx_a.png").write_text("new\n")
    (fake / "old").mkdir()
    return fake


GOOD = {"what": "w", "notebooks": ["nb_ok_a"], "outstanding_after": [],
        "staging": ".reproduce-staging-x1", "entries": ["figures"], "pid": 12, "host": "h",
        "written": "t"}


@pytest.mark.parametrize("change, named", [
    ({"notebooks": "abc"}, "field 'notebooks': expected a list, got str"),
    ({"notebooks": [1]}, "field 'notebooks'[0]: expected a notebook name, got int"),
    ({"notebooks": ["../x"]}, "field 'notebooks'[0]: '../x' is not a notebook name"),
    ({"entries": ["figures/../../x"]}, "'figures/../../x' is not a single path component"),
    ({"entries": [".."]}, "'..' is not a single path component"),
    ({"entries": [".hidden"]}, "'.hidden' is a private name"),
    ({"entries": "figures"}, "field 'entries': expected a list, got str"),
    ({"entries": ["figures", "figures"]}, "field 'entries': names repeat"),
    ({"staging": "../.reproduce-staging-x1"}, "field 'staging': expected the name of a staging folder"),
    ({"staging": ".reproduce-staging-x1/../.."}, "field 'staging': expected the name of a staging folder"),
    ({"staging": 7}, "field 'staging': expected the name of a staging folder"),
    ({"pid": "12"}, "field 'pid': expected a positive integer"),
    ({"host": ["h"]}, "field 'host': expected a string, got list"),
    ({"outstanding_after": ["nb_other"]}, "field 'outstanding_after': expected a subset"),
    ({"surprise": 1}, "unknown field 'surprise'"),
    ({"entries": None}, "field 'entries': expected a list, got NoneType"),
])
def test_a_journal_failing_its_schema_is_one_line_exit_1_and_nothing_moves(
        tmp_path, monkeypatch, change, named):
    out = tmp_path / "reports"
    _old_ab(out)
    _fake_staging(out)
    journal = {**GOOD, **change}
    (out / staging.COMMIT_MARKER).write_text(json.dumps(journal))
    before = _state(out)
    for _ in range(2):  # an error every time, not a warning that never goes away
        code, err = _run(out, monkeypatch)
        assert code == 1 and len(err.lines) == 1, err.lines
        assert err.lines[0].startswith(f"error: the swap journal {out / staging.COMMIT_MARKER} is "
                                       "not valid: ")
        assert named in err.text and "nothing was moved or deleted" in err.text
        assert _state(out) == before


@pytest.mark.parametrize("content", [b"", b"  \n", b'{"notebooks": ["nb_ok_a"], "sta', b"[1, 2]",
                                     b"\xff\xfe garbage", b"null"])
def test_an_unreadable_journal_content_is_an_error_that_says_how_to_recover(tmp_path, monkeypatch,
                                                                            content):
    out = tmp_path / "reports"
    _old_ab(out)
    _fake_staging(out)
    (out / staging.COMMIT_MARKER).write_bytes(content)
    before = _state(out)
    code, err = _run(out, monkeypatch)
    assert code == 1 and len(err.lines) == 1, err.lines
    assert "to recover by hand" in err.text and "nothing was moved or deleted" in err.text
    assert _state(out) == before  # the staging folder is kept


def test_a_journal_that_is_a_link_or_a_folder_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    _old_ab(out)
    _fake_staging(out)
    elsewhere = tmp_path / "journal.json"
    elsewhere.write_text(json.dumps(GOOD))
    (out / staging.COMMIT_MARKER).symlink_to(elsewhere)
    before = _state(out)
    code, err = _run(out, monkeypatch)
    assert code == 1 and "cannot be read (is a symbolic link)" in err.text, err.lines
    assert _state(out) == before
    (out / staging.COMMIT_MARKER).unlink()
    (out / staging.COMMIT_MARKER).mkdir()
    before = _state(out)
    code, err = _run(out, monkeypatch)
    assert code == 1 and "cannot be read (is a folder, not a file)" in err.text, err.lines
    assert _state(out) == before


def test_a_journal_that_is_a_fifo_does_not_hang(tmp_path):
    out = tmp_path / "reports"
    _old_ab(out)
    os.mkfifo(out / staging.COMMIT_MARKER)
    started = time.monotonic()
    try:
        run = subprocess.run([sys.executable, str(ROOT / "tests" / "fault_run.py"),
                              json.dumps({"out": str(out)})], capture_output=True, text=True,
                             timeout=60, env=ENV)
    except subprocess.TimeoutExpired:
        pytest.fail("reproduce blocked on a FIFO journal")
    assert run.returncode == 1 and "cannot be read (is not a regular file)" in run.stderr
    assert time.monotonic() - started < 30


def test_a_roll_forward_that_would_overwrite_old_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    _old_ab(out)
    fake = _fake_staging(out)
    (fake / "old" / "figures").write_text("the only copy of the previous figures\n")
    (out / staging.COMMIT_MARKER).write_text(json.dumps(GOOD))
    before = _state(out)
    code, err = _run(out, monkeypatch)
    assert code == 1 and len(err.lines) == 1, err.lines
    assert f"both {out / 'figures'} and {fake / 'old' / 'figures'} exist" in err.text
    assert _state(out) == before


def test_a_valid_journal_is_still_completed(tmp_path, monkeypatch):
    """The checks do not stop a genuine roll-forward (a hand-made but well-formed journal)."""
    out = tmp_path / "reports"
    _old_ab(out)
    fake = _fake_staging(out)
    (out / staging.COMMIT_MARKER).write_text(json.dumps(GOOD))
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"nb_ok_a": "cell_error"}))
    err = Capture()
    assert rp.reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1  # notebook fails
    assert "completed the commit that an unknown run left unfinished" in err.lines[0]
    assert (out / "figures" / "fx_a.png").read_text() == "new\n"
    assert not fake.exists() and not (out / staging.COMMIT_MARKER).exists()


# --------------------------------------------------------------------------- 2. truncated journal


def _kill_mid_swap(out, monkeypatch):
    """A run killed right after figures/ moved into old/ (its new version still in tree/)."""
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    real_rename = staging._rename
    calls = []

    def rename_then_die(src, dst):
        calls.append(dst)
        if len(calls) == 3:  # data/ (new), OUT/figures -> old/figures, then tree/figures -> OUT
            raise _Killed
        real_rename(src, dst)

    monkeypatch.setattr(staging, "_rename", rename_then_die)
    monkeypatch.setattr(staging.Staging, "close", staging.Staging.release)  # no clean-up
    with pytest.raises(_Killed):
        rp.reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=Capture())
    monkeypatch.undo()
    (stage,) = out.glob(staging.STAGING_PREFIX + "*")
    assert not (out / "figures").exists()
    assert (stage / "old" / "figures" / "fx_a.png").read_text() == "old figures/fx_a.png\n"
    assert (stage / "tree" / "figures" / "fx_a.png").read_text() == "new figures/fx_a.png\n"
    return stage


def test_a_truncated_journal_keeps_the_only_copies_and_says_how_to_recover(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    _old_ab(out)
    stage = _kill_mid_swap(out, monkeypatch)
    (out / staging.COMMIT_MARKER).write_bytes(b"")  # truncated to 0 bytes
    before = _state(out)
    code, err = _run(out, monkeypatch)
    assert code == 1 and len(err.lines) == 1, err.lines
    assert f"the swap journal {out / staging.COMMIT_MARKER} is not valid: it is empty" in err.text
    assert "to recover by hand: for each NAME in" in err.text
    assert _state(out) == before and stage.is_dir()  # both copies of figures/ are still there
    # following the message: move the new figures/ back, delete the journal, run again
    os.rename(stage / "tree" / "figures", out / "figures")
    (out / staging.COMMIT_MARKER).unlink()
    code, err = _run(out, monkeypatch)
    assert code == 0, err.lines
    assert "removed the staging folder" in err.text and not stage.exists()
    assert (out / "figures" / "fx_a.png").read_text() == "new figures/fx_a.png\n"


def test_a_deleted_journal_does_not_let_the_clean_up_delete_the_only_copy(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    _old_ab(out)
    stage = _kill_mid_swap(out, monkeypatch)
    (out / staging.COMMIT_MARKER).unlink()
    before = _state(out)
    code, err = _run(out, monkeypatch)
    assert code == 1 and len(err.lines) == 1, err.lines
    assert f"the staging folder {stage}" in err.text and "holds the only copy of figures" in err.text
    assert _state(out) == before


def test_the_journal_is_fsynced_before_the_first_rename(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    events = []
    real_fsync, real_rename = os.fsync, staging._rename

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def rename(src, dst):
        events.append(("rename", str(src)))
        real_rename(src, dst)

    monkeypatch.setattr(staging.os, "fsync", fsync)
    monkeypatch.setattr(staging, "_rename", rename)
    out = tmp_path / "reports"
    _old_ab(out)
    assert rp.reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=Capture()) == 0
    first = next(i for i, (what, _) in enumerate(events) if what == "rename")
    synced = [path for what, path in events[:first] if what == "fsync"]
    assert any(Path(p).name.startswith("marker-") for p in synced), events  # the file ...
    assert str(out) in synced, events  # ... and the folder that holds it


# --------------------------------------------------------------------------- 7. said once


def test_a_root_owned_figures_folder_is_named_once(workdir):
    out = workdir / "OUT"
    for rel in ["tables/a.csv", "figures/a.png", "figures/b.png", "figures/c.png", "README.md"]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text("old\n")
    _give_to_runner(out)
    if IS_ROOT:
        os.lchown(out / "figures", 0, 0)  # the runner (uid 65534) cannot write it
    else:
        (out / "figures").chmod(0o555)
    before = tree_state(out)
    result = run_unprivileged(out, outputs=["figures/a.png", "figures/b.png", "figures/c.png",
                                            "tables/a.csv"])
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.count("is not writable") == 1, result.stderr
    assert (f"{out / 'figures'} is not writable (the run replaces it, to update figures/a.png and "
            "2 other file(s) in it)") in result.stderr
    assert tree_state(out) == before
