"""``reproduce --check``'s comparison: bytes for results, structure for timing outputs.

The full regeneration against the committed reports/ is CI's ``python -m supercav reproduce
--check``; these tests pin down what the comparison reports on small trees.
"""

import importlib.metadata
import io
import json
from pathlib import Path

from supercav.runner import outputs_check as oc


def _png(width: int, height: int, red: int = 0) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (width, height), (red, 0, 0)).save(buf, format="PNG")
    return buf.getvalue()


def _tree(root: Path, files: dict) -> Path:
    for rel, data in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return root


def _notebook(source: str, outputs: list) -> str:
    return json.dumps({"cells": [{"cell_type": "code", "source": source, "outputs": outputs}]})


FILES = {"tables/a.csv": "x,y\n1,2\n3,4\n", "README.md": "# r\n", "figures/f.png": _png(4, 3)}


def test_identical_trees_have_no_differences(tmp_path):
    new, old = _tree(tmp_path / "new", FILES), _tree(tmp_path / "old", FILES)
    (new / ".hidden").write_text("a private file of the run")  # dot entries are not outputs
    assert oc.compare_trees(new, old, FILES, set()) == []
    assert oc.format_report([], 3) == "check: 3 file(s) identical to reports (timing outputs by structure)"


def test_a_changed_byte_a_missing_and_an_extra_file_are_each_one_line(tmp_path):
    old = _tree(tmp_path / "old", {**FILES, "tables/gone.csv": "a\n", "tables/user.txt": "mine"})
    new = _tree(tmp_path / "new", {**FILES, "tables/a.csv": "x,y\n1,2\n3,5\n", "tables/new.csv": "b\n"})
    (new / "figures" / "f.png").write_bytes(FILES["figures/f.png"][:-1] + b"\0")
    lines = oc.compare_trees(new, old, [*FILES, "tables/gone.csv"], set())
    png_at = len(FILES["figures/f.png"])  # the last byte, counted from 1 as cmp does
    assert lines == [
        f"figures/f.png: differs at byte {png_at} ({png_at} bytes regenerated, {png_at} committed)",
        "tables/a.csv: differs at byte 11, line 3",
        "tables/gone.csv: missing (committed, but the run did not write it)",
        "tables/new.csv: extra (written by the run, not committed)"]  # tables/user.txt: left alone
    report = oc.format_report(lines, 5)
    assert report.splitlines()[0] == "check: 4 of 5 file(s) differ from reports:"
    assert "  tables/a.csv: differs at byte 11, line 3" in report.splitlines()


def test_a_link_in_the_regenerated_tree_is_not_followed(tmp_path):
    old = _tree(tmp_path / "old", FILES)
    new = _tree(tmp_path / "new", {k: v for k, v in FILES.items() if k != "README.md"})
    (tmp_path / "outside.md").write_text("# r\n")
    (new / "README.md").symlink_to(tmp_path / "outside.md")
    assert oc.compare_trees(new, old, FILES, set()) == ["README.md: missing (committed, but the run did not write it)"]


def test_timing_outputs_are_compared_by_structure(tmp_path):
    timing = {"tables/t.csv", "figures/t.png", "notebooks/t.ipynb"}
    committed = {"tables/t.csv": "n,method,seconds\n10,dense,0.52\n20,sparse,1.5e-3\n",
                 "figures/t.png": _png(8, 6),
                 "notebooks/t.ipynb": _notebook("x = 1", [{"output_type": "stream", "text": "0.5 s"}])}
    old = _tree(tmp_path / "old", committed)
    other_numbers = {"tables/t.csv": "n,method,seconds\n10,dense,0.61\n20,sparse,2.25e-3\n",
                     "figures/t.png": _png(8, 6, red=200),
                     "notebooks/t.ipynb": _notebook("x = 1", [{"output_type": "stream", "text": "0.7 s"}])}
    new = _tree(tmp_path / "same", other_numbers)
    assert oc.compare_trees(new, old, timing, timing) == []
    assert len(oc.compare_trees(new, old, timing, set())) == 3  # as results, each differs
    other_structure = {"tables/t.csv": "n,implementation,seconds\n10,dense,0.52\n20,sparse,1.5e-3\n",
                       "figures/t.png": _png(9, 6),
                       "notebooks/t.ipynb": _notebook("x = 2", [{"output_type": "stream", "text": "0.5 s"}])}
    lines = oc.compare_trees(_tree(tmp_path / "other", other_structure), old, timing, timing)
    assert [line.split(":")[0] for line in lines] == ["figures/t.png", "notebooks/t.ipynb", "tables/t.csv"]
    assert all("timing output of another structure" in line for line in lines)
    assert "header ['n', 'implementation', 'seconds'] regenerated" in lines[2]
    assert "(9, 6) regenerated, (8, 6) committed" in lines[0]
    fewer_rows = {"tables/t.csv": "n,method,seconds\n10,dense,0.52\n"}
    (line,) = oc.compare_trees(_tree(tmp_path / "fewer", fewer_rows), old, ["tables/t.csv"], timing)
    assert "rows 1 regenerated, 2 committed" in line
    method = {"tables/t.csv": "n,method,seconds\n10,dense,0.52\n20,dense,1.5e-3\n"}
    (line,) = oc.compare_trees(_tree(tmp_path / "method", method), old, ["tables/t.csv"], timing)
    assert "cells" in line  # a non-numeric cell is structure


def test_lock_note_names_the_packages_that_differ(tmp_path):
    lock = tmp_path / "requirements-lock.txt"
    numpy = importlib.metadata.version("numpy")
    lock.write_text(f"# header\nnumpy=={numpy}\ndask[distributed]==0.0.1\nscipy==0.0.1\n-e .\n")
    note = oc.lock_note(lock)
    assert note == ("note: byte-identity holds in the environment of requirements-lock.txt; here "
                    f"dask {importlib.metadata.version('dask')} (locked 0.0.1), "
                    f"scipy {importlib.metadata.version('scipy')} (locked 0.0.1)")
    lock.write_text(f"numpy=={numpy}\n")
    assert oc.lock_note(lock) is None


def test_an_unreadable_timing_output_is_one_line_not_a_traceback(tmp_path):
    timing = {"notebooks/t.ipynb", "tables/t.csv"}
    old = _tree(tmp_path / "old", {"notebooks/t.ipynb": _notebook("x", []), "tables/t.csv": "a\n1\n"})
    new = _tree(tmp_path / "new", {"notebooks/t.ipynb": "[" * 100_000, "tables/t.csv": b"a\n\xff\n"})
    lines = oc.compare_trees(new, old, timing, timing)
    assert lines[0].startswith("notebooks/t.ipynb: cannot be read (RecursionError")
    assert lines[1].startswith("tables/t.csv: cannot be read (UnicodeDecodeError")
