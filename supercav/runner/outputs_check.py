"""The comparison of ``reproduce --check``: a regenerated tree against the committed ``reports/``
(git ``HEAD``'s files when OUT is the repository's ``reports/``, else OUT as it is).

Byte for byte, except the timing outputs (wall-clock), compared by structure: a CSV's header,
row count and non-numeric cells, a PNG's pixel size, a notebook's cell sources and output types.
Links are never followed. Bytes match in the environment of ``requirements-lock.txt`` only.
"""

from __future__ import annotations

import csv
import importlib.metadata
import io
import json
import re
import struct
from pathlib import Path
from typing import Iterable, Sequence

#: A number as the tables write it (the measurements of a timing CSV; other cells are structure).
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|[-+]?(nan|inf)", re.IGNORECASE)


def regular_files(root: Path) -> set[str]:
    """Regular files below ``root`` (relative POSIX paths), no top-level dot entries, no links."""
    return {p.relative_to(root).as_posix() for p in root.rglob("*")
            if not p.relative_to(root).parts[0].startswith(".") and not p.is_symlink() and p.is_file()}


def _where(new: bytes, old: bytes) -> str:
    """Where two files first differ: the byte offset, and the line for UTF-8 text."""
    at = next((i for i, (a, b) in enumerate(zip(new, old)) if a != b), min(len(new), len(old)))
    try:
        new.decode("utf-8"), old.decode("utf-8")
    except UnicodeDecodeError:
        return f"differs at byte {at + 1} ({len(new)} bytes regenerated, {len(old)} committed)"
    return f"differs at byte {at + 1}, line {new.count(10, 0, at) + 1}"


def _structure(rel: str, data: bytes) -> object:
    """What a timing output must keep from run to run (see the module docstring)."""
    suffix = Path(rel).suffix.lower()
    if suffix == ".csv":
        rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
        body = [["#" if _NUMBER.fullmatch(cell) else cell for cell in row] for row in rows[1:]]
        return {"header": rows[0] if rows else [], "rows": len(body), "cells": body}
    if suffix == ".png":
        is_png = data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
        return {"pixels": struct.unpack(">II", data[16:24])} if is_png else "not a PNG"
    if suffix == ".ipynb":
        cells = json.loads(data.decode("utf-8")).get("cells", [])
        return {"cells": [(c.get("cell_type"), "".join(c.get("source", "")),
                           [o.get("output_type") for o in c.get("outputs", [])]) for c in cells]}
    return "a file"  # any other timing output: it exists


def _structure_difference(rel: str, new: bytes, old: bytes) -> str | None:
    try:
        a, b = _structure(rel, new), _structure(rel, old)
    except (ValueError, TypeError, AttributeError, RecursionError, csv.Error) as exc:  # untrusted files
        return f"cannot be read ({type(exc).__name__}: {str(exc)[:80]})"
    key = next((k for k in a if a[k] != b[k]), None) if type(a) is type(b) is dict else None
    a, b = (a[key], b[key]) if key else (a, b)
    return None if a == b else f"timing output of another structure: {key or 'file'} {a!r:.80} regenerated, {b!r:.80} committed"


def compare_trees(regenerated: Path, committed: Path, compared: Iterable[str], timing: set[str],
                  only_compared: bool = False) -> list[str]:
    """One line per difference between ``regenerated`` and ``committed`` (empty: the same).

    ``compared`` (relative POSIX paths) and every file of ``regenerated`` are compared (only
    ``compared`` with ``only_compared``; a committed file in neither is left alone); the paths in
    ``timing`` by structure only.
    """
    new_files, old_files = regular_files(regenerated), regular_files(committed)
    lines = []
    for rel in sorted(set(compared) | (set() if only_compared else new_files)):
        if rel not in new_files:
            lines.append(f"{rel}: missing (committed, but the run did not write it)"
                         if rel in old_files else f"{rel}: missing (the run did not write it)")
        elif rel not in old_files:
            lines.append(f"{rel}: extra (written by the run, not committed)")
        else:
            new, old = (regenerated / rel).read_bytes(), (committed / rel).read_bytes()
            problem = _structure_difference(rel, new, old) if rel in timing else (
                None if new == old else _where(new, old))
            if problem:
                lines.append(f"{rel}: {problem}")
    return lines


def format_report(differences: Sequence[str], n_compared: int, *, shown: str = "reports",
                  against: str | None = None) -> str:
    """What ``reproduce --check`` prints (one line per difference); ``against``: what was
    compared with, said in the first line (default ``shown``)."""
    if not differences:
        return f"check: {n_compared} file(s) identical to {against or shown} (timing outputs by structure)"
    return "\n".join([f"check: {len(differences)} of {n_compared} file(s) differ from {against or shown}:",
                      *(f"  {line}" for line in differences),
                      f"  regenerate with `python -m supercav reproduce` and review `git diff {shown}`"])


def lock_note(lock_file: Path) -> str | None:
    """One line when installed versions differ from ``lock_file`` (``name==version`` lines)."""
    differ = []
    for line in lock_file.read_text(encoding="utf-8").splitlines():
        match = re.match(r"^([A-Za-z0-9_.-]+)(?:\[[^]]*\])?==([^\s;#]+)", line)
        try:
            installed = importlib.metadata.version(match[1]) if match else None
        except importlib.metadata.PackageNotFoundError:
            installed = "none"
        if match and installed != match[2]:
            differ.append(f"{match[1]} {installed} (locked {match[2]})")
    return (f"note: byte-identity holds in the environment of {lock_file.name}; here "
            + ", ".join(differ[:3]) + (f" and {len(differ) - 3} more" if len(differ) > 3 else "")) if differ else None
