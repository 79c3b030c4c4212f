"""Executed notebooks made the same on every machine (``reports/notebooks/*.ipynb``).

nbconvert's ``ClearMetadataPreprocessor`` (nbclient's timings) and ``CoalesceStreamsPreprocessor``
(a print cut into stream messages by a flush is one output), plus what only this project needs:
no machine path in any string, no papermill timings, a fixed id for the injected-parameters cell,
Python as its release series (``"3.11"``: the patch release changes no output).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Mapping

import nbformat
from nbconvert.preprocessors import ClearMetadataPreprocessor, CoalesceStreamsPreprocessor

from supercav.runner.publish import write_text

INJECTED_TAG = "injected-parameters"
#: Kept: cell tags, papermill status and the notebook's kernel, language, jupytext, papermill records.
_CLEAR = ClearMetadataPreprocessor(preserve_cell_metadata_mask={"tags", "papermill"},
                                   preserve_nb_metadata_mask={"jupytext", "kernelspec", "language_info", "papermill"})


def _replace(node: Any, pairs: list[tuple[str, str]]) -> Any:
    if isinstance(node, str):
        return functools.reduce(lambda text, pair: text.replace(*pair), pairs, node)
    if isinstance(node, list):
        return [_replace(item, pairs) for item in node]
    return {key: _replace(value, pairs) for key, value in node.items()} if isinstance(node, dict) else node


def normalise(nb: nbformat.NotebookNode, replacements: Mapping[str, str]) -> nbformat.NotebookNode:
    """A copy of ``nb`` without run-to-run noise; each key of ``replacements`` (an absolute
    path) is replaced by its value in every string, the longest key first."""
    nb, _ = _CLEAR.preprocess(nbformat.from_dict(nb), {})  # from_dict copies every container
    nb, _ = CoalesceStreamsPreprocessor().preprocess(nbformat.from_dict(nb), {})
    nb = nbformat.from_dict(_replace(nb, sorted(replacements.items(), key=lambda p: -len(p[0]))))
    language = nb.metadata.get("language_info", {})
    if isinstance(language.get("version"), str):
        language["version"] = ".".join(language["version"].split(".")[:2])
    for meta in (nb.metadata, *(cell.metadata for cell in nb.cells)):
        for key in ("start_time", "end_time", "duration"):  # papermill's timings
            meta.get("papermill", {}).pop(key, None)
    for cell in nb.cells:
        if INJECTED_TAG in cell.metadata.get("tags", []) and "id" in cell:
            cell.id = INJECTED_TAG
    return nb


def normalise_executed_file(path: Path, replacements: Mapping[str, str]) -> None:
    """Apply :func:`normalise` to the executed copy ``path`` in place (``publish.write_text``)."""
    # nbformat's layout: indent 1, sorted keys, UTF-8 unescaped; and nbformat.write's final newline
    write_text(path, nbformat.writes(normalise(nbformat.read(path, as_version=4), replacements)) + "\n")


def display_path(path: str | Path, repo: Path) -> str:
    """``path`` relative to ``repo`` (POSIX, ``"."`` for ``repo``) when inside it, else absolute."""
    absolute, root = Path(path).expanduser().resolve(), Path(repo).resolve()
    return (absolute.relative_to(root).as_posix() or ".") if absolute.is_relative_to(root) else str(absolute)
