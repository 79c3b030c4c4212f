"""The real command killed or interrupted: ``OUT`` is the old tree or a finished new one.

``tests/fault_run.py`` runs ``reproduce`` on the fixture notebook nb_ok_b in a
child process (its own session, so that a kill takes its kernels too) and prints markers: its
log lines and ``before-exchange`` / ``after-exchange`` around the publication. The child is
SIGKILLed at nine moments spread over the run (nine runs side by side); each time ``OUT`` must be byte-identical (bytes,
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


def _start(out: Path, *options: str) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.Popen([sys.executable, str(ROOT / "tests" / "fault_run.py"), str(out), *options],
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


def _masked(out: Path) -> dict:
    """``tree(out)`` with ``out``'s own path written as ``OUT`` (runs into other folders compare)."""
    return {rel: (content.replace(str(out).encode(), b"OUT") if isinstance(content, bytes) else content, mode)
            for rel, (content, mode) in tree(out).items()}


def _killed_at(out: Path, marker: str, delay: float, *options: str) -> dict:
    """The old tree in ``out``, a run into it SIGKILLed ``delay`` s after ``marker``; what is left."""
    _old_tree(out)
    child = _start(out, *options)
    try:
        _wait_for(child, marker)
        time.sleep(delay)
    finally:
        _kill_group(child)
        child.communicate(timeout=60)
    return _masked(out)


def test_sigkill_at_any_moment_leaves_the_old_or_the_new_tree(tmp_path):
    """Nine kill moments of the command with papermill's stand-in (tests/fault_run.py --stand-in),
    each its own run into its own OUT, side by side (threads)."""
    from concurrent.futures import ThreadPoolExecutor

    outs = [tmp_path / f"m{i}" / "OUT" for i in range(len(MOMENTS))]
    with ThreadPoolExecutor(len(MOMENTS)) as pool:
        states = dict(zip(MOMENTS, pool.map(lambda job: _killed_at(job[0], *job[1], "--stand-in"),
                                            zip(outs, MOMENTS))))
    old = _masked(_old_tree(tmp_path / "old" / "OUT"))
    mid = outs[MOMENTS.index(MID_RUN)]  # killed mid-run: the old tree and a stale staging folder beside it
    assert states[MID_RUN] == old and beside(mid) != ["OUT"]
    code, stdout, stderr = _finish(_start(mid, "--stand-in"))  # a rerun from there
    assert code == 0, stdout + stderr
    new = _masked(mid)
    assert beside(mid) == ["OUT"]  # the stale staging folder removed
    assert new != old and new["mine.txt"] == old["mine.txt"] and new["link-to-mine"] == old["link-to-mine"]
    assert new["sweeps/s/results.csv"] == old["sweeps/s/results.csv"]
    outcome = {moment: "old" if state == old else "new" if state == new else "neither"
               for moment, state in states.items()}
    assert "neither" not in outcome.values(), outcome
    assert outcome[MOMENTS[0]] == outcome[("before-exchange", 0.0)] == "old", outcome
    assert outcome[("after-exchange", 0.0)] == outcome[("exit 0", 0.0)] == "new", outcome


def test_sigkill_while_the_kernel_runs_then_a_rerun_publishes(tmp_path):
    """The real kernel killed with the command (its session) mid-notebook: the old tree; a rerun
    removes the stale staging folder and publishes the finished tree."""
    out = tmp_path / "parent" / "OUT"
    assert _killed_at(out, *MID_RUN) == _masked(_old_tree(tmp_path / "old" / "OUT"))
    assert beside(out) != ["OUT"]
    code, stdout, stderr = _finish(_start(out))
    assert code == 0, stdout + stderr
    assert beside(out) == ["OUT"] and (out / "tables" / "fx_b.csv").read_text().startswith("x,y")
    assert b"stand-in" not in (out / "tables" / "fx_b.csv").read_bytes()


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
