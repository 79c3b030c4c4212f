"""Batch regeneration of every table, figure and executed notebook.

``python -m supercav reproduce [--out DIR] [--quick] [--only NAME ...]`` runs
the registered notebooks (:data:`NOTEBOOKS`, filled by
:func:`register_notebook`, normally from ``supercav.registry``) in order with
papermill and writes into the output root (default ``<repo>/reports``)::

    tables/  figures/  data/        what the notebooks write
    notebooks/<name>.ipynb          executed copies
    README.md                       summary (see :func:`write_summary`)

Each notebook receives the parameter ``out_dir`` (an absolute path) and
writes only below it. The kernel is ipykernel running under the current
interpreter, with the repository root as working directory and first on
``PYTHONPATH``.

Atomicity policy
----------------
* **Checks first.** Unknown ``--only`` names, missing notebook files, a
  parameters cell that assigns names the spec does not know, and unknown or
  invalid overrides (:func:`supercav.nbparams.check_overrides`) stop the run
  with exit code 2 before any notebook runs or anything is written.
* **Staging.** The run works in ``<out_dir.parent>/.reproduce-staging-XXXX``
  (same filesystem as ``out_dir``), seeded with a copy of ``out_dir``'s
  current files (except ``README.md`` and ``notebooks/``), so a notebook can
  read what earlier notebooks wrote. The notebooks' ``out_dir`` parameter is
  this staging folder.
* **Per-notebook commit.** When a notebook has finished and every one of its
  expected outputs exists and is non-empty, the files it wrote (expected
  outputs, any other new or modified file, and last its executed copy) are
  moved into ``out_dir`` one by one with :func:`os.replace`.
* **Failure.** If a notebook fails (an exception in a cell, a dead kernel,
  an interrupt, a missing or empty expected output), nothing it wrote
  reaches ``out_dir``, the run stops, the staging folder is removed and the
  exit code is 1. Notebooks that completed earlier in the same run stay
  committed (each is complete and consistent on its own). Nothing else is
  written: in particular ``README.md`` is written only after *all* selected
  notebooks succeeded, so after a failure it still describes the last
  successful run. The failure message (stderr) names the notebook and, for a
  cell error, the cell's 0-based index in the source notebook (markdown cells
  counted) with the exception name and value.
* Files are never deleted from ``out_dir``; outputs a notebook no longer
  writes stay until removed by hand.

Executed copies are made reproducible before they are committed: papermill's
``start_time``/``end_time``/``duration`` fields and nbclient's timing
metadata are removed, the injected-parameters cell gets a fixed id, and the
staging path is replaced by ``out_dir`` everywhere in the notebook.

Exit codes: 0 success, 1 a notebook failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import json
import os
import platform
import re
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Callable, Iterable, Mapping, Sequence
from urllib.parse import quote

from supercav.nbparams import (
    NotebookParameterError,
    check_overrides,
    get_spec,
    load_registry,
    notebook_parameter_names,
    repo_root,
)

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_NOTEBOOK_FAILED",
    "EXIT_OK",
    "KEY_PACKAGES",
    "NOTEBOOKS",
    "STAGING_PREFIX",
    "NotebookSpec",
    "build_parser",
    "kernel_environment",
    "main",
    "normalise_executed_file",
    "normalise_executed_notebook",
    "package_versions",
    "parameter_file_hashes",
    "register_notebook",
    "render_summary",
    "reproduce",
    "select_notebooks",
    "write_summary",
]

EXIT_OK = 0
EXIT_NOTEBOOK_FAILED = 1
EXIT_BAD_INPUT = 2

#: Prefix of the staging folder created next to ``out_dir``.
STAGING_PREFIX = ".reproduce-staging-"
#: Folder (below the output root) of the executed notebooks.
EXECUTED_DIR = "notebooks"
#: Folders created in the output root for the notebooks to write into.
OUTPUT_SUBDIRS = ("tables", "figures", "data")
#: Folder of Markdown sections that notebooks contribute to the summary.
SUMMARY_SECTIONS_DIR = "summary_sections"
SUMMARY_NAME = "README.md"
KERNEL_NAME = "python3"
#: Distributions whose versions the summary records (besides Python).
KEY_PACKAGES = ("numpy", "scipy", "control", "matplotlib", "pandas", "papermill")
#: Papermill metadata fields that change on every run.
VOLATILE_PAPERMILL_KEYS = ("start_time", "end_time", "duration")
INJECTED_TAG = "injected-parameters"
FIGURE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg", ".jpeg", ".gif")
THUMBNAIL_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif", ".svg")
THUMBNAIL_WIDTH = 320

Log = Callable[[str], Any]


@dataclass(frozen=True)
class NotebookSpec:
    """A notebook of the reproduction.

    Parameters
    ----------
    name : str
        Short name, e.g. ``"01_model"``; also the executed copy's file name.
    path : str or pathlib.Path
        The ``.ipynb`` file; relative paths are relative to the repository root.
    spec_name : str
        Name of its parameter spec in :mod:`supercav.nbparams`.
    quick_parameters : dict
        Parameter overrides used with ``--quick``.
    expected_outputs : sequence of str
        Files the notebook must write, relative to the output root
        (e.g. ``"tables/model_poles_zeros.csv"``).
    description : str
        One line for the summary.
    """

    name: str
    path: Path
    spec_name: str
    quick_parameters: Mapping[str, Any] = field(default_factory=dict)
    expected_outputs: tuple[str, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or "\\" in self.name or self.name.startswith("."):
            raise ValueError(f"NotebookSpec name must be a plain file stem, got {self.name!r}")
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "quick_parameters", dict(self.quick_parameters))
        if isinstance(self.expected_outputs, str):
            raise ValueError(
                f"NotebookSpec {self.name}: expected_outputs must be a list of paths, "
                f"got the string {self.expected_outputs!r}"
            )
        outputs = tuple(_relative_output(self.name, p) for p in self.expected_outputs)
        object.__setattr__(self, "expected_outputs", outputs)

    @property
    def executed_path(self) -> str:
        """Path of the executed copy, relative to the output root."""
        return f"{EXECUTED_DIR}/{self.name}.ipynb"

    def source_path(self, repo: Path) -> Path:
        """Absolute path of the notebook file for the repository ``repo``."""
        return self.path if self.path.is_absolute() else repo / self.path


def _relative_output(name: str, path: str | os.PathLike) -> str:
    """Normalise an expected output to a relative POSIX path inside the output root."""
    posix = PurePosixPath(Path(path).as_posix())
    if posix.is_absolute() or ".." in posix.parts or not posix.parts or str(posix) == ".":
        raise ValueError(
            f"NotebookSpec {name}: expected output {str(path)!r} must be a relative path "
            "inside the output root"
        )
    return str(posix)


#: Registered notebooks, in run order.
NOTEBOOKS: list[NotebookSpec] = []


def register_notebook(spec: NotebookSpec) -> NotebookSpec:
    """Add a notebook to :data:`NOTEBOOKS` (replacing one of the same name in place).

    Parameters
    ----------
    spec : NotebookSpec
        The notebook.

    Returns
    -------
    NotebookSpec
        ``spec``.
    """
    if not isinstance(spec, NotebookSpec):
        raise TypeError(f"register_notebook: expected a NotebookSpec, got {spec!r}")
    for index, existing in enumerate(NOTEBOOKS):
        if existing.name == spec.name:
            NOTEBOOKS[index] = spec
            return spec
    NOTEBOOKS.append(spec)
    return spec


class _BadInput(Exception):
    """Invalid request, detected before anything runs (exit code 2)."""


class _NotebookFailure(Exception):
    """A notebook failed (exit code 1)."""


@dataclass(frozen=True)
class _Run:
    """One planned notebook execution."""

    notebook: NotebookSpec
    source: Path
    overrides: dict[str, Any]


# --------------------------------------------------------------------------- planning


def _split_names(only: str | Iterable[str] | None) -> list[str]:
    """Flatten repeated and comma-separated ``--only`` values."""
    if only is None:
        return []
    if isinstance(only, str):
        only = [only]
    return [token.strip() for item in only for token in item.split(",") if token.strip()]


def select_notebooks(
    notebooks: Sequence[NotebookSpec], only: str | Iterable[str] | None
) -> list[NotebookSpec]:
    """Select notebooks by exact name or name prefix, keeping run order.

    Parameters
    ----------
    notebooks : sequence of NotebookSpec
        All notebooks, in run order.
    only : str, iterable of str or None
        Names or prefixes (``"04"`` selects ``"04_case1"``); items may be
        comma-separated. ``None`` or empty selects all.

    Returns
    -------
    list of NotebookSpec

    Raises
    ------
    ValueError
        Naming the tokens that match nothing and listing the known names.
    """
    tokens = _split_names(only)
    if not tokens:
        return list(notebooks)
    unmatched = [t for t in tokens if not any(_matches(nb, t) for nb in notebooks)]
    if unmatched:
        known = ", ".join(nb.name for nb in notebooks) or "(none registered)"
        names = ", ".join(repr(t) for t in unmatched)
        raise ValueError(f"unknown notebook {names} for --only; known: {known}")
    return [nb for nb in notebooks if any(_matches(nb, t) for t in tokens)]


def _matches(notebook: NotebookSpec, token: str) -> bool:
    return notebook.name == token or notebook.name.startswith(token)


def _plan(
    notebooks: Sequence[NotebookSpec],
    only: str | Iterable[str] | None,
    quick: bool,
    parameters: Mapping[str, Mapping[str, Any]],
    repo: Path,
    out_dir: Path,
) -> list[_Run]:
    """Check the whole request and return the runs; raise _BadInput on any problem."""
    names = [nb.name for nb in notebooks]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise _BadInput(f"notebook names registered more than once: {', '.join(duplicates)}")
    try:
        selected = select_notebooks(notebooks, only)
    except ValueError as exc:
        raise _BadInput(str(exc)) from exc
    if not selected:
        raise _BadInput("no notebooks registered (is supercav/registry.py present?)")
    unknown = sorted(set(parameters) - set(names))
    if unknown:
        raise _BadInput(f"parameters given for unknown notebook(s) {unknown}; known: {names}")
    if out_dir.exists() and not out_dir.is_dir():
        raise _BadInput(f"--out {out_dir} exists and is not a directory")
    return [_plan_one(nb, quick, parameters.get(nb.name, {}), repo, out_dir) for nb in selected]


def _plan_one(
    notebook: NotebookSpec, quick: bool, extra: Mapping[str, Any], repo: Path, out_dir: Path
) -> _Run:
    """Check one notebook's file, parameters cell and overrides."""
    source = notebook.source_path(repo)
    if not source.is_file():
        raise _BadInput(f"notebook {notebook.name}: file not found: {source}")
    overrides = {**(notebook.quick_parameters if quick else {}), **dict(extra)}
    if "out_dir" in overrides:
        raise _BadInput(f"notebook {notebook.name}: parameter 'out_dir' is set by the runner")
    try:
        allowed = {spec.name for spec in get_spec(notebook.spec_name)}
        declared = notebook_parameter_names(source)
        undeclared = [n for n in declared if n not in allowed]
        if undeclared:
            raise NotebookParameterError(
                f"{source}: parameters cell assigns {undeclared}, not in spec "
                f"{notebook.spec_name}; allowed: {', '.join(sorted(allowed))}"
            )
        checked = check_overrides(notebook.spec_name, {**overrides, "out_dir": str(out_dir)})
    except NotebookParameterError as exc:
        raise _BadInput(f"notebook {notebook.name}: {exc}") from exc
    checked.pop("out_dir")
    return _Run(notebook, source, checked)


# --------------------------------------------------------------------------- execution


def kernel_environment(repo: Path, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of the notebook kernels: ``repo`` first on ``PYTHONPATH``.

    Parameters
    ----------
    repo : pathlib.Path
        Repository root.
    base : mapping, optional
        Starting environment; default ``os.environ``.

    Returns
    -------
    dict
        The environment (also silences the debugger's frozen-modules warning).
    """
    env = dict(os.environ if base is None else base)
    rest = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != str(repo)]
    env["PYTHONPATH"] = os.pathsep.join([str(repo), *rest])
    env.setdefault("PYDEVD_DISABLE_FILE_VALIDATION", "1")
    return env


def _kernel_manager_class(env: Mapping[str, str], cwd: Path) -> type:
    """Kernel manager running ipykernel under ``sys.executable`` with ``env`` and ``cwd``.

    A ``python3`` kernelspec found on the Jupyter path may point at another
    interpreter; ipykernel's own spec (``sys.executable -m ipykernel_launcher``)
    is used instead so the kernel sees the runner's packages.
    """
    import zmq
    from ipykernel.kernelspec import RESOURCES, get_kernel_dict
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpec

    class CurrentInterpreterKernelManager(AsyncKernelManager):
        @property
        def kernel_spec(self) -> KernelSpec:
            if self._kernel_spec is None:
                self._kernel_spec = KernelSpec(resource_dir=RESOURCES, **get_kernel_dict())
            return self._kernel_spec

        async def start_kernel(self, **kw: Any) -> None:
            kw["env"] = dict(env)
            kw["cwd"] = str(cwd)
            if zmq.has("curve"):  # encrypt the kernel's TCP sockets when pyzmq can
                kw.setdefault("transport_encryption", "auto")
            await super().start_kernel(**kw)

    return CurrentInterpreterKernelManager


def _execute_notebook(source: Path, executed: Path, parameters: dict, repo: Path) -> None:
    """Run one notebook with papermill, writing the executed copy to ``executed``."""
    import papermill

    papermill.execute_notebook(
        str(source),
        str(executed),
        parameters=parameters,
        kernel_name=KERNEL_NAME,
        cwd=str(repo),
        progress_bar=False,
        kernel_manager_class=_kernel_manager_class(kernel_environment(repo), repo),
        record_timing=False,
    )


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _source_cell_index(source: Path, executed_index: int, cell_source: str) -> int:
    """Map a cell index of the executed notebook back to the source notebook."""
    try:
        cells = json.loads(source.read_text(encoding="utf-8")).get("cells", [])
    except (OSError, ValueError):
        return executed_index
    for candidate in (executed_index - 1, executed_index):
        if 0 <= candidate < len(cells):
            text = cells[candidate].get("source", "")
            if ("".join(text) if isinstance(text, list) else text) == cell_source:
                return candidate
    return executed_index


def _describe_cell_error(run: _Run, exc: Any) -> str:
    """Message for a PapermillExecutionError: notebook, cell, exception, traceback tail."""
    index = _source_cell_index(run.source, exc.cell_index, exc.source)
    lines = [
        f"notebook {run.notebook.name} failed in cell {index} of {run.source}: "
        f"{exc.ename}: {exc.evalue}"
    ]
    first = next((ln.strip() for ln in exc.source.splitlines() if ln.strip()), "")
    if first:
        lines.append(f"  cell {index} starts with: {first[:100]}")
    traceback = _ANSI.sub("", "\n".join(exc.traceback or [])).strip().splitlines()
    if traceback:
        lines.append("  traceback (last lines):")
        lines.extend(f"    {ln}" for ln in traceback[-12:])
    return "\n".join(lines)


def _run_notebook(run: _Run, staging: Path, out_dir: Path, repo: Path) -> None:
    """Execute one notebook into ``staging``; raise _NotebookFailure on any failure."""
    from nbclient.exceptions import DeadKernelError
    from papermill.exceptions import PapermillExecutionError

    name = run.notebook.name
    executed = staging / run.notebook.executed_path
    executed.parent.mkdir(parents=True, exist_ok=True)
    try:
        _execute_notebook(run.source, executed, {**run.overrides, "out_dir": str(staging)}, repo)
    except PapermillExecutionError as exc:
        raise _NotebookFailure(_describe_cell_error(run, exc)) from exc
    except DeadKernelError as exc:
        raise _NotebookFailure(f"notebook {name}: the kernel died ({exc})") from exc
    except KeyboardInterrupt as exc:
        raise _NotebookFailure(f"notebook {name}: interrupted") from exc
    except Exception as exc:  # papermill/nbclient/zmq errors: report, do not crash
        raise _NotebookFailure(
            f"notebook {name}: execution failed: {type(exc).__name__}: {exc}"
        ) from exc
    problems = _missing_outputs(staging, run.notebook.expected_outputs)
    if problems:
        raise _NotebookFailure(
            f"notebook {name} did not write its expected outputs: " + ", ".join(problems)
        )
    try:
        normalise_executed_file(executed, staging, out_dir, run.source, repo)
    except (OSError, ValueError) as exc:
        raise _NotebookFailure(f"notebook {name}: cannot read its executed copy: {exc}") from exc


def _missing_outputs(root: Path, expected: Iterable[str]) -> list[str]:
    """Describe expected outputs that are missing or empty below ``root``."""
    problems = []
    for rel in expected:
        path = root / rel
        if not path.is_file():
            problems.append(f"{rel} (missing)")
        elif path.stat().st_size == 0:
            problems.append(f"{rel} (empty)")
    return problems


# --------------------------------------------------------------------------- executed copies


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
        and with the injected-parameters cell's id fixed.
    """
    nb = _replace_strings(nb, staging, out_dir)
    meta = nb.setdefault("metadata", {}).get("papermill")
    if isinstance(meta, dict):
        for key in VOLATILE_PAPERMILL_KEYS:
            meta.pop(key, None)
        meta["input_path"] = input_path
        meta["output_path"] = output_path
    for cell in nb.get("cells", []):
        cell_meta = cell.setdefault("metadata", {})
        cell_meta.pop("execution", None)
        if isinstance(cell_meta.get("papermill"), dict):
            for key in VOLATILE_PAPERMILL_KEYS:
                cell_meta["papermill"].pop(key, None)
        if INJECTED_TAG in cell_meta.get("tags", []) and "id" in cell:
            cell["id"] = INJECTED_TAG
    return nb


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
    clean = normalise_executed_notebook(raw, str(staging), str(out_dir), input_path, output_path)
    nbformat.write(nbformat.from_dict(clean), str(executed))


# --------------------------------------------------------------------------- staging and commit


def _stat_key(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_size, stat.st_mtime_ns


def _files_below(root: Path) -> list[str]:
    """Regular files (not symlinks) below ``root``, as sorted relative POSIX paths."""
    found = []
    for folder, _dirs, files in os.walk(root):
        for file in files:
            path = Path(folder) / file
            if path.is_file() and not path.is_symlink():
                found.append(path.relative_to(root).as_posix())
    return sorted(found)


def _seed_staging(out_dir: Path, staging: Path) -> dict[str, tuple[int, int]]:
    """Copy ``out_dir``'s outputs into ``staging``; return the staging snapshot."""
    for rel in _files_below(out_dir):
        if rel == SUMMARY_NAME or rel.startswith(f"{EXECUTED_DIR}/"):
            continue
        target = staging / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(out_dir / rel, target)
    for sub in (*OUTPUT_SUBDIRS, EXECUTED_DIR):
        (staging / sub).mkdir(exist_ok=True)
    return {rel: _stat_key(staging / rel) for rel in _files_below(staging)}


def _written_files(staging: Path, snapshot: Mapping[str, tuple[int, int]], executed: str) -> list[str]:
    """Files new or modified since ``snapshot``; the executed copy last."""
    changed = [
        rel
        for rel in _files_below(staging)
        if rel != executed and snapshot.get(rel) != _stat_key(staging / rel)
    ]
    return [*changed, executed]


def _commit(
    files: Iterable[str], staging: Path, out_dir: Path, snapshot: dict[str, tuple[int, int]]
) -> None:
    """Move ``files`` from staging into ``out_dir``; keep copies for later notebooks."""
    for rel in files:
        source, target = staging / rel, out_dir / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(source, target)
        if rel.startswith(f"{EXECUTED_DIR}/"):
            snapshot.pop(rel, None)
            continue
        shutil.copy2(target, source)
        snapshot[rel] = _stat_key(source)


# --------------------------------------------------------------------------- summary


def package_versions(packages: Iterable[str] = KEY_PACKAGES) -> dict[str, str]:
    """Versions of Python and the given distributions (``"not installed"`` if absent)."""
    versions = {"python": platform.python_version()}
    for name in packages:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def parameter_file_hashes(repo: Path) -> dict[str, str]:
    """SHA-256 of every parameter file ``data/**/*.toml`` of ``repo``, by relative path (sorted)."""
    files = [p for p in (repo / "data").rglob("*.toml") if p.is_file()]
    return {
        rel: hashlib.sha256((repo / rel).read_bytes()).hexdigest()
        for rel in sorted(p.relative_to(repo).as_posix() for p in files)
    }


def _link(rel: str) -> str:
    return quote(rel, safe="/-_.~")


def _title(stem: str) -> str:
    words = stem.replace("_", " ").replace("-", " ").strip()
    return words[:1].upper() + words[1:]


def _injected_parameters(executed: Path) -> dict[str, Any]:
    """Parameters recorded in an executed copy (without ``out_dir``)."""
    try:
        meta = json.loads(executed.read_text(encoding="utf-8"))["metadata"]["papermill"]
        params = dict(meta.get("parameters", {}))
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    params.pop("out_dir", None)
    return params


def _notebook_section(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    lines = ["## Notebooks", "", "| Notebook | Description | Executed copy | Overrides |",
             "|---|---|---|---|"]
    for nb in notebooks:
        executed = out_dir / nb.executed_path
        if executed.is_file():
            link = f"[{nb.executed_path}]({_link(nb.executed_path)})"
            params = _injected_parameters(executed)
            overrides = ", ".join(f"`{k}={v!r}`" for k, v in sorted(params.items())) or "none"
        else:
            link, overrides = "not run", ""
        description = nb.description.replace("|", "\\|")
        lines.append(f"| {nb.name} | {description} | {link} | {overrides} |")
    return [*lines, ""]


def _summary_sections(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    folder = out_dir / SUMMARY_SECTIONS_DIR
    if not folder.is_dir():
        return []
    ordered = [folder / f"{nb.name}.md" for nb in notebooks]
    others = sorted(p for p in folder.glob("*.md") if p not in ordered)
    lines = []
    for path in [p for p in ordered if p.is_file()] + others:
        rel = path.relative_to(out_dir).as_posix()
        lines += [f"<!-- from {rel} -->", path.read_text(encoding="utf-8").strip(), ""]
    return lines


def _figure_entries(out_dir: Path, figures: Sequence[str]) -> list[str]:
    """Markdown for figures (relative paths), one entry per stem."""
    by_stem: dict[str, list[str]] = {}
    for rel in sorted(figures):
        by_stem.setdefault(str(PurePosixPath(rel).with_suffix("")), []).append(rel)
    lines = []
    for stem, files in by_stem.items():
        thumb = next((f for s in THUMBNAIL_SUFFIXES for f in files if f.endswith(s)), None)
        formats = " · ".join(f"[{PurePosixPath(f).suffix[1:]}]({_link(f)})" for f in files)
        lines.append(f"- **{PurePosixPath(stem).name}** ({formats})")
        if thumb is not None:
            lines += ["", f'  [<img src="{_link(thumb)}" alt="{PurePosixPath(stem).name}" '
                          f'width="{THUMBNAIL_WIDTH}">]({_link(thumb)})', ""]
    return lines


def _figures_section(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    present = [
        f"figures/{rel}"
        for rel in _files_below(out_dir / "figures")
        if rel.lower().endswith(FIGURE_SUFFIXES)
    ] if (out_dir / "figures").is_dir() else []
    lines, claimed = ["## Figures", ""], set()
    for nb in notebooks:
        own = [rel for rel in nb.expected_outputs if rel in present]
        claimed.update(own)
        if own:
            lines += [f"### {nb.name}", "", *_figure_entries(out_dir, own), ""]
    others = [rel for rel in present if rel not in claimed]
    if others:
        lines += ["### Other figures", "", *_figure_entries(out_dir, others), ""]
    if len(lines) == 2:
        lines += ["(none)", ""]
    return lines


def _tables_section(out_dir: Path) -> list[str]:
    lines = ["## Tables", ""]
    tables = sorted((out_dir / "tables").glob("*.md")) if (out_dir / "tables").is_dir() else []
    for path in tables:
        rel = path.relative_to(out_dir).as_posix()
        lines += [f"### {_title(path.stem)}", "", f"Source: [{rel}]({_link(rel)})", "",
                  path.read_text(encoding="utf-8").strip(), ""]
    if not tables:
        lines += ["(none)", ""]
    return lines


def _environment_section(repo: Path) -> list[str]:
    lines = ["## Environment", "", "| Package | Version |", "|---|---|"]
    lines += [f"| {name} | {version} |" for name, version in package_versions().items()]
    lines += ["", "## Parameter files", ""]
    hashes = parameter_file_hashes(repo)
    if hashes:
        lines += ["| File | SHA-256 |", "|---|---|"]
        lines += [f"| `{rel}` | `{digest}` |" for rel, digest in hashes.items()]
    else:
        lines.append("(no data/**/*.toml files)")
    return [*lines, ""]


def render_summary(out_dir: Path, notebooks: Sequence[NotebookSpec], repo: Path) -> str:
    """Return the summary Markdown for ``out_dir`` (see :func:`write_summary`)."""
    lines = [
        "# Reproduction report",
        "",
        "Generated by `python -m supercav reproduce`; regenerate rather than edit.",
        "",
        *_notebook_section(out_dir, notebooks),
        *_summary_sections(out_dir, notebooks),
        *_figures_section(out_dir, notebooks),
        *_tables_section(out_dir),
        *_environment_section(repo),
    ]
    text = re.sub(r"\n{3,}", "\n\n", "\n".join(lines))
    return text.rstrip() + "\n"


def write_summary(
    out_dir: str | os.PathLike, notebooks: Sequence[NotebookSpec], repo: str | os.PathLike | None = None
) -> Path:
    """Write ``<out_dir>/README.md`` describing the outputs present in ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Output root.
    notebooks : sequence of NotebookSpec
        The notebooks to describe (all known ones, whether run now or earlier);
        each is listed with its executed copy and injected overrides if present.
    repo : path-like, optional
        Repository root (for ``data/**/*.toml``); default :func:`repo_root`.

    Returns
    -------
    pathlib.Path
        The summary file.

    Notes
    -----
    Sections: notebooks; ``summary_sections/<name>.md`` contributed by the
    notebooks (in notebook order, then any others sorted); a figure index
    grouped by notebook (thumbnails linked to the files); every
    ``tables/*.md`` inline; package versions; SHA-256 of ``data/**/*.toml``.
    The content is deterministic: no timestamps, sorted listings, relative
    links. The file is replaced atomically.
    """
    out_dir = Path(out_dir)
    repo = Path(repo) if repo is not None else repo_root()
    text = render_summary(out_dir, notebooks, repo)
    target = out_dir / SUMMARY_NAME
    fd, tmp = tempfile.mkstemp(prefix=".README-", suffix=".md", dir=out_dir)
    with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
    os.replace(tmp, target)
    return target


# --------------------------------------------------------------------------- driver


def _print_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def reproduce(
    out_dir: str | os.PathLike,
    quick: bool = False,
    only: str | Iterable[str] | None = None,
    repo: str | os.PathLike | None = None,
    notebooks: Sequence[NotebookSpec] | None = None,
    log: Log = print,
    *,
    parameters: Mapping[str, Mapping[str, Any]] | None = None,
    error_log: Log | None = None,
) -> int:
    """Regenerate the outputs of the selected notebooks into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Output root (created if needed).
    quick : bool
        Use each notebook's ``quick_parameters``.
    only : str, iterable of str or None
        Names or prefixes to run (see :func:`select_notebooks`).
    repo : path-like, optional
        Repository root: kernel working directory, first ``PYTHONPATH``
        entry, base of relative notebook paths; default :func:`repo_root`.
    notebooks : sequence of NotebookSpec, optional
        Notebooks in run order; default :data:`NOTEBOOKS` after importing
        ``supercav.registry``.
    log : callable
        Receives progress lines.
    parameters : mapping, optional
        Extra overrides per notebook name (applied after the quick ones).
    error_log : callable, optional
        Receives error messages; default: print to stderr.

    Returns
    -------
    int
        0 success, 1 a notebook failed, 2 bad input (nothing ran). See the
        module docstring for what is left in ``out_dir`` after a failure.
    """
    error_log = error_log or _print_stderr
    repo = Path(repo).resolve() if repo is not None else repo_root()
    out_dir = Path(out_dir).expanduser().resolve()
    if notebooks is None:
        load_registry()
        notebooks = list(NOTEBOOKS)
    try:
        plan = _plan(notebooks, only, quick, parameters or {}, repo, out_dir)
    except _BadInput as exc:
        error_log(f"error: {exc}")
        return EXIT_BAD_INPUT
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir.parent))
    try:
        snapshot = _seed_staging(out_dir, staging)
        for number, run in enumerate(plan, start=1):
            label = f"[{number}/{len(plan)}] {run.notebook.name}"
            log(f"{label} ...")
            started = time.perf_counter()
            try:
                _run_notebook(run, staging, out_dir, repo)
            except _NotebookFailure as exc:
                log(f"{label} ... FAILED ({time.perf_counter() - started:.1f} s)")
                error_log(f"error: {exc}")
                error_log(
                    f"error: stopped at {run.notebook.name}; none of its files were written to "
                    f"{out_dir}; {SUMMARY_NAME} not updated; "
                    f"{number - 1} of {len(plan)} notebook(s) completed"
                )
                return EXIT_NOTEBOOK_FAILED
            try:
                _commit(_written_files(staging, snapshot, run.notebook.executed_path),
                        staging, out_dir, snapshot)
            except OSError as exc:
                error_log(
                    f"error: moving the outputs of {run.notebook.name} into {out_dir} failed "
                    f"part-way ({exc}); its files there may be incomplete; "
                    f"{SUMMARY_NAME} not updated"
                )
                return EXIT_NOTEBOOK_FAILED
            log(f"{label} ... ok ({time.perf_counter() - started:.1f} s)")
        summary = write_summary(out_dir, notebooks, repo)
        log(f"summary: {summary}")
        return EXIT_OK
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """Argument parser of the ``reproduce`` command."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Re-run the notebooks and regenerate tables, figures and the summary.",
        epilog="Exit codes: 0 success, 1 a notebook failed, 2 bad input.",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="output root (default: <repo>/reports)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="use each notebook's quick parameters"
    )
    parser.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="run only these notebooks (name or prefix such as 04; repeatable or comma-separated)",
    )
    return parser


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point of ``reproduce``; returns the exit code."""
    args = build_parser(prog).parse_args(argv)
    out_dir = args.out if args.out is not None else repo_root() / "reports"
    return reproduce(out_dir, quick=args.quick, only=args.only)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
