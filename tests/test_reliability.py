"""The real command killed or interrupted: ``OUT`` is the old tree or a finished new one.

``tests/fault_run.py`` runs ``reproduce`` on the fixture notebook nb_ok_b in a
child process (its own session, so that a kill takes its kernels too) and prints markers: its
log lines and ``before-exchange`` / ``after-exchange`` around the publication. The child is
SIGKILLed at nine moments spread over the run; each time ``OUT`` must be byte-identical (bytes,
modes, links) to the old tree or to the tree a finished run leaves, and a rerun must succeed.
SIGTERM and Ctrl-C (SIGINT to the whole group, kernels included) exit 130 with ``OUT`` unchanged.
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import beside
from test_reproduce import tree

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.notebook

OLD = {"mine.txt": "the user's notes\n", "tables/fx_a.csv": "x,y\n0,0\n1,1\n",
       "sweeps/s/results.csv": "a,b\n1,2\n", "notebooks/nb_ok_b.ipynb": "old copy\n", "tables/fx_b.csv": "old\n"}
#: (marker line to wait for, extra delay in s): kill moments from start-up to exit.
MOMENTS = [("start", 0.0), ("start", 0.25), ("[1/1] nb_ok_b ...", 0.0), ("[1/1] nb_ok_b ...", 0.5),
           ("[1/1] nb_ok_b ...", 1.5), ("[1/1] nb_ok_b ... ok", 0.0), ("before-exchange", 0.0),
           ("after-exchange", 0.0), ("exit 0", 0.0)]
MID_RUN = ("[1/1] nb_ok_b ...", 0.5)


def _old_tree(out: Path) -> Path:
    if out.parent.exists():
        shutil.rmtree(out.parent)
    for rel, text in OLD.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    os.symlink("mine.txt", out / "link-to-mine")
    os.chmod(out / "mine.txt", 0o600)
    return out


def _start(out: Path) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.Popen([sys.executable, str(ROOT / "tests" / "fault_run.py"), str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _wait_for(child: subprocess.Popen, marker: str, timeout: float = 120.0) -> list[str]:
    lines, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = child.stdout.readline()
        if not line:
            raise AssertionError(f"exited before {marker!r}: {lines} {child.stderr.read()[-2000:]}")
        lines.append(line.rstrip("\n"))
        if lines[-1].startswith(marker):
            return lines
    raise AssertionError(f"no {marker!r} within {timeout} s: {lines}")


def _finish(child: subprocess.Popen) -> tuple[int, str, str]:
    stdout, stderr = child.communicate(timeout=180)
    return child.returncode, stdout, stderr


def _kill_group(child: subprocess.Popen, signum: int = signal.SIGKILL) -> None:
    try:
        os.killpg(child.pid, signum)
    except ProcessLookupError:
        pass


def test_sigkill_at_any_moment_leaves_the_old_or_the_new_tree(tmp_path):
    out = tmp_path / "parent" / "OUT"
    old, states, new = tree(_old_tree(out)), {}, None
    for marker, delay in MOMENTS:
        _old_tree(out)
        child = _start(out)
        try:
            _wait_for(child, marker)
            time.sleep(delay)
        finally:
            _kill_group(child)
            child.communicate(timeout=60)
        states[marker, delay] = tree(out)
        if (marker, delay) == MID_RUN:  # a stale staging folder beside the old OUT: a rerun
            assert states[MID_RUN] == old and beside(out) != ["OUT"]
            code, stdout, stderr = _finish(_start(out))
            assert code == 0, stdout + stderr
            new = tree(out)
            assert beside(out) == ["OUT"]  # the stale staging folder removed
    assert new != old and new["mine.txt"] == old["mine.txt"] and new["link-to-mine"] == old["link-to-mine"]
    assert new["sweeps/s/results.csv"] == old["sweeps/s/results.csv"]
    outcome = {moment: "old" if state == old else "new" if state == new else "neither"
               for moment, state in states.items()}
    assert "neither" not in outcome.values(), outcome
    assert outcome[MOMENTS[0]] == outcome[("before-exchange", 0.0)] == "old", outcome
    assert outcome[("after-exchange", 0.0)] == outcome[("exit 0", 0.0)] == "new", outcome


@pytest.mark.parametrize("how", ["SIGTERM to the command", "SIGINT to the group (Ctrl-C)"])
def test_interrupt_exits_130_and_leaves_out_unchanged(tmp_path, how):
    out = tmp_path / "parent" / "OUT"
    old = tree(_old_tree(out))
    child = _start(out)
    try:
        _wait_for(child, "[1/1] nb_ok_b ...")
        time.sleep(1.0)
        if how.startswith("SIGTERM"):
            child.send_signal(signal.SIGTERM)
        else:
            _kill_group(child, signal.SIGINT)
        code, stdout, stderr = _finish(child)
    finally:
        _kill_group(child)
    assert code == 130, stdout + stderr
    assert f"error: interrupted; {out} unchanged" in stderr and "Traceback" not in stderr
    assert tree(out) == old
    assert beside(out) == ["OUT"]  # the staging folder removed
