"""What ``reproduce --out OUT`` may be: not a link, holding no link out of itself, not the sources.

A link planted inside OUT was written through (a table, the ``figures`` folder, an executed
notebook copy: the file or folder outside overwritten, with ``--check`` too); ``--out`` at the
repository's root exchanged the whole checkout; a link ``--out`` was followed; a link, folder or
FIFO at OUT's lock gave exit 1 and a message about copying. Each is now refused before anything
runs (exit 2, one line naming the path) and nothing outside OUT is written. A link that stays
inside OUT, at a notebook's output, is replaced by the output (the run writes a file in its
place), never written through. The notebooks are replaced by stand-ins that write as a notebook
does (``open`` follows links), so that no kernel starts.
"""

import os
import re
from pathlib import Path

import pytest

from conftest import ROOT, Capture, beside
from supercav.runner import publish, reproduce as rp
from supercav.studies.notebook_params import NOTEBOOKS
from test_reproduce import NB_A, tree

MODEL = next(nb for nb in NOTEBOOKS if nb.name == "01_model")


def _reproduce(out, notebooks=(MODEL,), repo=ROOT, **kw):
    log, err = Capture(), Capture()
    code = rp.reproduce(out, notebooks=list(notebooks), repo=repo, log=log, error_log=err, **kw)
    return code, log, err


@pytest.fixture
def stand_in(monkeypatch):
    """Notebooks that write each of their outputs with ``open`` (following links), no kernel."""
    def write(nb, source, values, tree, repo, timeout_s, kernel_dir):
        for rel in (*nb.outputs, nb.executed_path):
            (tree / rel).parent.mkdir(parents=True, exist_ok=True)
            with open(tree / rel, "wb") as handle:
                handle.write(source.read_bytes() if rel == nb.executed_path else f"{nb.name} {rel}\n".encode())
    monkeypatch.setattr(rp, "_run_notebook", write)


@pytest.fixture
def outside(tmp_path):
    """A file and a folder outside OUT that nothing may change."""
    (tmp_path / "outside" / "folder").mkdir(parents=True)
    (tmp_path / "outside" / "v.csv").write_text("V\n")
    return tmp_path / "outside"


@pytest.mark.parametrize("check", [False, True], ids=["publish", "check"])
@pytest.mark.parametrize("planted", ["tables/model_poles_zeros.csv", "figures", "notebooks/01_model.ipynb"])
def test_a_link_out_of_out_is_refused_and_nothing_outside_is_written(tmp_path, outside, stand_in, planted, check):
    out = tmp_path / "parent" / "OUT"
    (out / "tables").mkdir(parents=True)
    (out / "notebooks").mkdir()
    target = outside / ("folder" if planted == "figures" else "v.csv")
    (out / planted).symlink_to(target)
    before, outside_before = tree(out), tree(outside)
    code, log, err = _reproduce(out, check=check)
    assert code == 2 and err.lines == [
        f"error: --out {out}: {out / planted} is a symbolic link to {target}, out of OUT (1 such link(s)); a run "
        "never writes through a link out of OUT: remove it, or replace it by the file itself"], err.text
    assert tree(outside) == outside_before and tree(out) == before and beside(out) == ["OUT"]


def test_a_link_inside_out_at_an_output_is_replaced_by_the_output(tmp_path, stand_in):
    out = tmp_path / "OUT"
    (out / "tables").mkdir(parents=True)
    (out / "mine.txt").write_text("the user's notes\n")
    (out / "tables" / "fx_a.csv").symlink_to("../mine.txt")
    (out / "latest").symlink_to("mine.txt")  # not an output: kept as a link
    code, log, err = _reproduce(out, notebooks=[NB_A])
    assert code == 0, err.text
    assert (out / "mine.txt").read_text() == "the user's notes\n"
    assert not (out / "tables" / "fx_a.csv").is_symlink() and (out / "tables" / "fx_a.csv").read_text() == \
        "nb_ok_a tables/fx_a.csv\n"
    assert os.readlink(out / "latest") == "mine.txt"
    assert f"note: {out / 'tables' / 'fx_a.csv'} is a symbolic link; the run writes its output in its place" \
        in log.lines


def test_links_out_of_out_are_found_through_other_links_and_when_dangling(tmp_path, outside):
    out = tmp_path / "OUT"
    (out / "a").mkdir(parents=True)
    (out / "inside").symlink_to("a")
    (out / "a" / "up").symlink_to("../..")  # relative, but out of OUT
    (out / "dangling_out").symlink_to("../nowhere/new.csv")  # a write would create it outside
    (out / "absolute").symlink_to(out / "a")  # from the staging copy, into the published OUT
    (out / "a" / "fine").symlink_to("../inside")
    assert sorted(p.name for p, _ in publish.links_out_of(out)) == ["absolute", "dangling_out", "up"]


def _fake_repository(root: Path) -> Path:
    """A folder that :func:`supercav.paths.is_repository_root` takes for a checkout."""
    for folder in ("data/vehicles", "notebooks", "supercav", "reports"):
        (root / folder).mkdir(parents=True)
    (root / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (root / "notebooks" / "01_model.ipynb").write_text("the source notebook\n")
    (root / "README.md").write_text("uncommitted edits\n")
    return root


@pytest.mark.parametrize("where, what", [(".", "is the repository's root"),
                                         ("notebooks", "is the repository's notebooks/"),
                                         ("data/new", "lies inside the repository's data/"),
                                         ("supercav/x/y", "lies inside the repository's supercav/"),
                                         ("..", "holds the repository's root")])
@pytest.mark.parametrize("quick", [False, True], ids=["full", "quick"])
def test_out_at_the_repository_sources_is_refused(tmp_path, where, what, quick):
    repo = _fake_repository(tmp_path / "repo")
    before = tree(tmp_path)
    out = Path(os.path.normpath(repo / where))
    code, log, err = _reproduce(out, repo=repo, quick=quick)
    assert code == 2 and len(err.lines) == 1 and err.lines[0].startswith(f"error: --out {out} {what} ("), err.text
    assert "may not be, hold or lie inside the sources" in err.lines[0]
    assert tree(tmp_path) == before  # README.md and the source notebook untouched, nothing created


def test_out_at_another_checkout_is_refused(tmp_path):
    """``cd /tmp && reproduce --out <clone>`` with another checkout's package: the clone is not its repo."""
    clone = _fake_repository(tmp_path / "clone")
    before = tree(tmp_path)
    code, log, err = _reproduce(clone, quick=True)
    assert code == 2 and err.lines == [f"error: --out {clone} is a supercav-ilc checkout (pyproject.toml, data/, "
                                       "notebooks/); OUT is replaced as a whole: use its reports/ or a folder outside it"]
    assert tree(tmp_path) == before


def test_a_link_out_is_refused_not_followed(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "mine.txt").write_text("mine\n")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    before = tree(tmp_path)
    code, log, err = _reproduce(tmp_path / "link")
    assert code == 2 and err.lines == [f"error: --out {tmp_path / 'link'} is a symbolic link, not a folder"]
    assert tree(tmp_path) == before


@pytest.mark.parametrize("lock", [".OUT.lock", ".OUT.write.lock"])
@pytest.mark.parametrize("kind", ["symbolic link", "folder", "special file"])
def test_a_lock_that_is_not_a_regular_file_is_refused_naming_it(tmp_path, outside, lock, kind):
    out = tmp_path / "OUT"
    out.mkdir()
    path = tmp_path / lock
    {"symbolic link": lambda: path.symlink_to(outside / "v.csv"), "folder": path.mkdir,
     "special file": lambda: os.mkfifo(path)}[kind]()
    before = tree(tmp_path)
    expected = f"--out {out}: its lock {path} is a {kind}, not a regular file (remove it; a run creates it)"
    with pytest.raises(publish.PublishError, match=f"^{re.escape(expected)}$") as info:
        publish.Staging(out).__enter__()
    assert info.value.exit_code == 2
    code, log, err = _reproduce(out)
    assert code == 2 and err.lines == [f"error: {expected}"]
    assert tree(tmp_path) == before
