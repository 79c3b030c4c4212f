"""Compare a regenerated output tree with the committed one (``reproduce --check``).

``python -m supercav reproduce --check`` runs the notebooks exactly as ``reproduce`` does, into
its staging folder, and then compares that tree with the output folder instead of swapping it
in. Every file the run writes must be byte-identical to the committed copy, except the timing
outputs that the registry names (:attr:`supercav.runner.reproduce.NotebookSpec.timing_outputs`, and
the bench command's tables): wall-clock measurements, which are compared by structure only
(:func:`same_structure`). After a full run, a committed file that no notebook writes any more
is reported too (a stale leftover: ``reproduce`` never deletes files), except the outputs of
other commands (:data:`supercav.runner.reproduce.FOREIGN_OUTPUTS`: sweeps and bench tables).
"""

from __future__ import annotations

import csv
import io
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

__all__ = ["RESULT_PACKAGES", "Difference", "compare_trees", "environment_differences", "format_report",
           "same_structure"]


@dataclass(frozen=True)
class Difference:
    """One file that differs between the regenerated and the committed tree.

    Attributes
    ----------
    path : str
        POSIX path relative to the output root.
    kind : str
        ``"differs"`` (bytes differ), ``"structure"`` (a timing output whose structure
        differs), ``"not committed"`` (written by the run, absent from the committed tree) or
        ``"stale"`` (committed, but no notebook writes it).
    detail : str
        Where it differs (first differing line of a text file, sizes, ...).
    """

    path: str
    kind: str
    detail: str = ""


def _is_foreign(rel: str, foreign: Sequence[str]) -> bool:
    return any(rel == f or (f.endswith("/") and rel.startswith(f)) for f in foreign)


def _files(root: Path) -> set[str]:
    """Regular files below ``root`` (POSIX, relative), without top-level dot entries."""
    out = set()
    for path in root.rglob("*"):
        rel = path.relative_to(root)
        if rel.parts[0].startswith(".") or path.is_symlink() or not path.is_file():
            continue
        out.add(rel.as_posix())
    return out


def _first_difference(a: bytes, b: bytes) -> str:
    """Where two files first differ: a line number for text, sizes otherwise."""
    try:
        lines_a, lines_b = a.decode("utf-8").splitlines(), b.decode("utf-8").splitlines()
    except UnicodeDecodeError:
        return f"{len(a)} bytes regenerated, {len(b)} committed"
    for number, (x, y) in enumerate(zip(lines_a, lines_b), start=1):
        if x != y:
            return f"first at line {number}"
    return f"{len(lines_a)} lines regenerated, {len(lines_b)} committed"


def _png_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a PNG's IHDR chunk (None if ``data`` is not a PNG)."""
    if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _csv_shape(data: bytes) -> tuple[list[str], list[list[str]]]:
    rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    header, body = (rows[0], rows[1:]) if rows else ([], [])
    # numbers are the measurements; every other cell (method, implementation, ...) is structure
    return header, [[cell if not _is_number(cell) else "#" for cell in row] for row in body]


def _notebook_shape(data: bytes) -> list[tuple]:
    nb = json.loads(data.decode("utf-8"))
    shape = []
    for cell in nb.get("cells", []):
        source = cell.get("source", "")
        source = "".join(source) if isinstance(source, list) else source
        outputs = tuple((o.get("output_type"), tuple(sorted(o.get("data", {}))))
                        for o in cell.get("outputs", []))
        shape.append((cell.get("cell_type"), source, outputs))
    return shape


def same_structure(rel: str, regenerated: bytes, committed: bytes) -> str | None:
    """Compare a timing output by structure; return what differs, or None.

    CSV: the same header, the same number of rows and the same non-numeric cells (the
    numbers are the timings). PNG: a PNG of the same width and height. Executed notebook:
    the same cells (types and sources) with the same kinds of output. Any other file: it
    exists (its contents are not compared).
    """
    suffix = Path(rel).suffix.lower()
    try:
        if suffix == ".csv":
            (ha, ra), (hb, rb) = _csv_shape(regenerated), _csv_shape(committed)
            if ha != hb:
                return f"columns {ha} regenerated, {hb} committed"
            if len(ra) != len(rb):
                return f"{len(ra)} rows regenerated, {len(rb)} committed"
            for number, (x, y) in enumerate(zip(ra, rb), start=2):
                if x != y:
                    return f"non-numeric cells differ at line {number}"
            return None
        if suffix == ".png":
            sa, sb = _png_size(regenerated), _png_size(committed)
            if sa is None:
                return "the regenerated file is not a PNG"
            return None if sa == sb else f"{sa[0]}x{sa[1]} px regenerated, " + (
                f"{sb[0]}x{sb[1]} px committed" if sb else "the committed file is not a PNG")
        if suffix == ".ipynb":
            sa, sb = _notebook_shape(regenerated), _notebook_shape(committed)
            if len(sa) != len(sb):
                return f"{len(sa)} cells regenerated, {len(sb)} committed"
            for index, (x, y) in enumerate(zip(sa, sb)):
                if x != y:
                    return f"cell {index} differs in type, source or kinds of output"
            return None
    except (UnicodeDecodeError, ValueError) as exc:
        return f"cannot be read ({exc})"
    return None


def compare_trees(
    regenerated: Path,
    committed: Path,
    written: Iterable[str],
    timing: Iterable[str] = (),
    *,
    complete: bool = False,
    foreign: Sequence[str] = (),
) -> list[Difference]:
    """Differences between the files a run wrote and the committed output tree.

    Parameters
    ----------
    regenerated : pathlib.Path
        The run's tree (the staging tree).
    committed : pathlib.Path
        The output folder it is compared with (``reports/``).
    written : iterable of str
        Relative paths the run wrote; only these are compared (the rest of the regenerated
        tree is a copy of ``committed``).
    timing : iterable of str
        Timing outputs: compared by :func:`same_structure`.
    complete : bool
        The run regenerated every notebook: a committed file it did not write is stale.
    foreign : sequence of str
        Outputs of other commands (a trailing ``/`` marks a folder): never compared or flagged.

    Returns
    -------
    list of Difference
        Sorted by path; empty when the committed tree is what the code produces.
    """
    timing = set(timing)
    written = {rel for rel in written if not _is_foreign(rel, foreign)}
    committed_files = {rel for rel in _files(committed) if not _is_foreign(rel, foreign)}
    found: list[Difference] = []
    for rel in sorted(written):
        new_path, old_path = regenerated / rel, committed / rel
        if rel not in committed_files:
            found.append(Difference(rel, "not committed", "written by the run, absent from the committed tree"))
            continue
        new, old = new_path.read_bytes(), old_path.read_bytes()
        if rel in timing:
            problem = same_structure(rel, new, old)
            if problem:
                found.append(Difference(rel, "structure", problem))
        elif new != old:
            found.append(Difference(rel, "differs", _first_difference(new, old)))
    if complete:
        for rel in sorted(committed_files - written):
            found.append(Difference(rel, "stale", "committed, but no notebook writes it"))
    return sorted(found, key=lambda d: d.path)


def format_report(differences: Sequence[Difference], shown: str, n_compared: int,
                  timing_compared: Sequence[str]) -> list[str]:
    """Lines that say what a check found (one per differing file)."""
    if not differences:
        timing_note = (f"; timing outputs compared by structure: {', '.join(sorted(timing_compared))}"
                       if timing_compared else "")
        return [f"check: the regenerated outputs are identical to {shown} ({n_compared} file(s) "
                f"compared{timing_note})"]
    lines = [f"check: {len(differences)} file(s) of {shown} differ from what the code produces "
             "(a result not committed, or not reproducible):"]
    lines += [f"  {d.path}: {d.kind}" + (f" ({d.detail})" if d.detail else "") for d in differences]
    lines.append(f"  regenerate with `python -m supercav reproduce` and review `git diff {shown}`")
    return lines


#: Packages whose version can change a committed output: numerics (numpy, scipy, control,
#: pandas), figures (matplotlib and the libraries it renders and encodes with) and the executed
#: copies (papermill, nbclient, nbformat, ipykernel, IPython, jupyter_client).
RESULT_PACKAGES = ("numpy", "scipy", "control", "pandas", "matplotlib", "pillow", "contourpy",
                   "kiwisolver", "fonttools", "pyparsing", "papermill", "nbclient", "nbformat",
                   "ipykernel", "ipython", "jupyter-client")


def _normalise(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def environment_differences(lock_file: str | Path, packages: Iterable[str] = RESULT_PACKAGES) -> list[str]:
    """How this environment differs from the lock file in the packages that shape the outputs.

    The committed ``reports/`` are byte-reproducible in the environment of
    ``requirements-lock.txt``; with another version of one of :data:`RESULT_PACKAGES`, tables
    may differ in the last digits and figures by a pixel, so a byte comparison says nothing.

    Returns
    -------
    list of str
        ``"numpy 2.5.0 installed, 2.4.6 locked"`` per differing package (empty: same).
    """
    import importlib.metadata

    pins = {}
    for line in Path(lock_file).read_text(encoding="utf-8").splitlines():
        name, sep, version = line.split("#", 1)[0].strip().partition("==")
        if sep:
            pins[_normalise(name)] = version.strip()
    problems = []
    for package in packages:
        locked = pins.get(_normalise(package))
        if locked is None:
            continue
        try:
            installed = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            installed = "none"
        if installed != locked:
            problems.append(f"{package} {installed} installed, {locked} locked")
    return problems
