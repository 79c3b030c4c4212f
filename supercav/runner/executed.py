"""Normalising executed notebooks: what makes an executed copy the same on every machine.

Papermill writes timings, the absolute output folder and the kernel's paths into an executed
notebook; :func:`normalise_executed_notebook` removes or relativises them so that the
committed copies in ``reports/notebooks/`` change only when a result does
(docs/reproducibility.md). Used by :mod:`supercav.runner.reproduce` after each notebook.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from supercav.runner.summary import python_series


#: Papermill metadata fields that change on every run.
VOLATILE_PAPERMILL_KEYS = ("start_time", "end_time", "duration")
INJECTED_TAG = "injected-parameters"


def _replace_strings(node: Any, old: str, new: str) -> Any:
    """Recursively replace ``old`` by ``new`` in every string of a JSON-like tree."""
    if isinstance(node, str):
        return node.replace(old, new)
    if isinstance(node, list):
        return [_replace_strings(item, old, new) for item in node]
    if isinstance(node, dict):
        return {key: _replace_strings(value, old, new) for key, value in node.items()}
    return node


def normalise_executed_notebook(
    nb: dict, staging: str, out_dir: str, input_path: str, output_path: str
) -> dict:
    """Remove run-to-run noise from an executed notebook.

    Parameters
    ----------
    nb : dict
        The executed notebook as parsed JSON.
    staging, out_dir : str
        Every occurrence of ``staging`` in a string is replaced by ``out_dir``.
    input_path, output_path : str
        Values recorded as ``metadata.papermill.input_path``/``output_path``.

    Returns
    -------
    dict
        A new notebook without papermill's ``start_time``/``end_time``/
        ``duration`` (notebook and cells) and nbclient's ``execution`` timing,
        and with the injected-parameters cell's id fixed; the kernel's
        ``language_info.version`` is kept as its release series (``"3.11"``),
        since the patch release changes no output.
    """
    nb = _replace_strings(nb, staging, out_dir)
    meta = nb.setdefault("metadata", {}).get("papermill")
    if isinstance(meta, dict):
        for key in VOLATILE_PAPERMILL_KEYS:
            meta.pop(key, None)
        meta["input_path"] = input_path
        meta["output_path"] = output_path
    language = nb["metadata"].get("language_info")
    if isinstance(language, dict) and isinstance(language.get("version"), str):
        language["version"] = python_series(language["version"])
    for cell in nb.get("cells", []):
        cell_meta = cell.setdefault("metadata", {})
        cell_meta.pop("execution", None)
        if isinstance(cell_meta.get("papermill"), dict):
            for key in VOLATILE_PAPERMILL_KEYS:
                cell_meta["papermill"].pop(key, None)
        if INJECTED_TAG in cell_meta.get("tags", []) and "id" in cell:
            cell["id"] = INJECTED_TAG
        if isinstance(cell.get("outputs"), list):
            cell["outputs"] = coalesce_streams(cell["outputs"])
    return nb


def coalesce_streams(outputs: list) -> list:
    r"""Join consecutive stream outputs of the same stream into one.

    How a cell's printed text is cut into stream messages depends on when the
    kernel flushes its output buffer, i.e. on timing: under load ``print(x)``
    may arrive as ``x`` and ``"\n"`` in two outputs. The text is the same
    either way; one output per run of a stream makes the executed copy so.

    Parameters
    ----------
    outputs : list of dict
        A code cell's outputs (nbformat 4).

    Returns
    -------
    list of dict
        The outputs, each run of ``stream`` outputs with the same ``name`` as one
        output whose ``text`` is their texts joined.

    Examples
    --------
    >>> coalesce_streams([{"output_type": "stream", "name": "stdout", "text": ["a = 1"]},
    ...                   {"output_type": "stream", "name": "stdout", "text": "\n"}])
    [{'output_type': 'stream', 'name': 'stdout', 'text': 'a = 1\n'}]
    """
    merged: list = []
    for output in outputs:
        previous = merged[-1] if merged else None
        if (isinstance(output, dict) and output.get("output_type") == "stream"
                and isinstance(previous, dict) and previous.get("output_type") == "stream"
                and previous.get("name") == output.get("name")):
            merged[-1] = {**previous, "text": _stream_text(previous) + _stream_text(output)}
        else:
            merged.append(output)
    return merged


def _stream_text(output: dict) -> str:
    text = output.get("text", "")
    return "".join(text) if isinstance(text, list) else str(text)


def normalise_executed_file(
    executed: Path, staging: Path, out_dir: Path, source: Path, repo: Path
) -> None:
    """Apply :func:`normalise_executed_notebook` to an executed copy in place."""
    import nbformat

    try:
        input_path = source.resolve().relative_to(repo).as_posix()
    except ValueError:
        input_path = source.as_posix()
    output_path = executed.relative_to(staging).as_posix()
    raw = json.loads(executed.read_text(encoding="utf-8"))
    shown = display_path(out_dir, repo)
    clean = normalise_executed_notebook(raw, str(staging), shown, input_path, output_path)
    for old, new in _machine_path_replacements(staging, out_dir, repo, shown):
        clean = _replace_strings(clean, old, new)
    nbformat.write(nbformat.from_dict(clean), str(executed))


def display_path(path: str | os.PathLike, repo: Path) -> str:
    """``path`` as recorded in outputs: relative to ``repo`` (POSIX) when inside it.

    Parameters
    ----------
    path : path-like
        A path (relative paths are taken relative to the working directory).
    repo : pathlib.Path
        Repository root.

    Returns
    -------
    str
        ``"reports"`` for ``<repo>/reports``, ``"."`` for ``repo`` itself; a path
        outside the repository stays absolute (the user chose it; it is never committed).
    """
    absolute = Path(path).expanduser().resolve()
    try:
        return absolute.relative_to(Path(repo).resolve()).as_posix() or "."
    except ValueError:
        return str(absolute)


def _machine_path_replacements(
    staging: Path, out_dir: Path, repo: Path, shown: str
) -> list[tuple[str, str]]:
    """Absolute paths of this machine to rewrite in an executed copy, most specific first.

    The staging folder (whatever its location) and ``out_dir`` become ``shown``; any other
    path inside the repository becomes repository-relative (``<repo>/data/x`` -> ``data/x``).
    Both the given and the resolved (symlink-free) spellings are replaced.
    """
    pairs: list[tuple[str, str]] = []
    for path, new in ((staging, shown), (out_dir, shown), (repo, None)):
        for spelling in dict.fromkeys((str(Path(path)), str(Path(path).resolve()))):
            if new is None:
                pairs.append((spelling.rstrip("/") + "/", ""))
            else:
                pairs.append((spelling, new))
    return [(old, new) for old, new in pairs if old and old != "/"]


# --------------------------------------------------------------------------- staging helpers


