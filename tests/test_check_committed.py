"""``reproduce --check`` compares with what is committed: git ``HEAD``'s files when OUT is the
repository's ``reports/`` (it compared with the working tree, so that a quick start that had
rewritten ``reports/`` made ``--check`` say "identical" while ``HEAD`` differed).

In a clone made a git repository, with this checkout's ``reports/`` (what the code produces, as
the other tests check): a changed table is committed (``HEAD`` now differs from what the code
produces), the table as the code produces it is written back into the working tree (what ``reproduce
--only 01`` writes there), and ``--check --only 01`` (notebook 01, the cheapest, one run) must report
the table's difference with ``HEAD``, saying that it compared with ``HEAD``; before, it compared with
the working tree and said the table was identical.
"""

import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT, clone_repository

pytestmark = pytest.mark.notebook
ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SUPERCAV_ROOT")}
TABLE = "reports/tables/model_poles_zeros.csv"


def _git(clone, *args):
    return subprocess.run(["git", "-c", "user.name=test", "-c", "user.email=test@example.org", "-c",
                           "commit.gpgsign=false", *args], cwd=clone, check=True, capture_output=True,
                          text=True, timeout=60).stdout.strip()


def _reproduce(clone, *args):
    return subprocess.run([sys.executable, "-m", "supercav", "reproduce", "--only", "01", *args], cwd=clone,
                          env=ENV, capture_output=True, text=True, timeout=600)


def test_check_reports_the_difference_with_head_not_with_the_working_tree(tmp_path):
    clone = clone_repository(tmp_path / "clone")
    shutil.copytree(ROOT / "reports", clone / "reports", dirs_exist_ok=True)
    produced = (clone / TABLE).read_bytes()
    (clone / TABLE).write_bytes(produced + b"a,committed,row\n")
    _git(clone, "init", "-q")
    _git(clone, "add", "-A")
    _git(clone, "commit", "-q", "-m", "a changed table")
    head = _git(clone, "rev-parse", "--short=12", "HEAD")
    (clone / TABLE).write_bytes(produced)  # the working tree as the code makes it; HEAD differs
    check = _reproduce(clone, "--check")
    assert check.returncode == 1, check.stdout + check.stderr
    lines = check.stderr.splitlines()
    assert lines[0].startswith("check: ") and lines[0].endswith(
        f"file(s) differ from reports/ as committed in git HEAD ({head}):"), check.stderr
    assert f"  tables/model_poles_zeros.csv: differs at byte {len(produced) + 1}, line {produced.count(10) + 1}" \
        in lines, check.stderr  # where HEAD's added row begins
    assert (clone / TABLE).read_bytes() == produced  # --check changes nothing
    assert _git(clone, "status", "--porcelain", "--", "reports") == f"M {TABLE}"  # nor the index or HEAD
