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

Atomicity policy: all or nothing
--------------------------------
* **Checks first.** Unknown ``--only`` names, missing notebook files, a
  parameters cell that assigns names the spec does not know, unknown or
  invalid overrides (:func:`supercav.nbparams.check_overrides`) and invalid
  parameter files (``vehicle_file``/``scenario_file`` values, and the vehicle
  file a scenario names, loaded with :mod:`supercav.params`) stop the run with
  exit code 2 before any notebook runs or anything is written.
* **Staging.** The run works in ``<out_dir.parent>/.reproduce-staging-XXXX``
  (same filesystem as ``out_dir``), seeded with a copy of ``out_dir``'s
  current files (except ``README.md``, ``notebooks/`` and the commit marker),
  so a notebook can read what earlier notebooks wrote. The notebooks'
  ``out_dir`` parameter is this staging folder. Nothing in ``out_dir`` is
  touched (nor is ``out_dir`` created) while notebooks run.
* **Failure.** If any notebook fails (an exception in a cell, a dead kernel,
  an interrupt, a missing or empty expected output), the run stops,
  ``out_dir`` is left byte-for-byte as it was -- including the outputs of
  notebooks that completed earlier in the same run, which are discarded --,
  the staging folder is removed and the exit code is 1. The failure message
  (stderr) names the notebook and, for a cell error, the cell's 0-based
  index in the source notebook (markdown cells counted) with the exception
  name and value.
* **Commit.** Only when every selected notebook succeeded and every expected
  output of every selected notebook exists, is non-empty and was written by
  this run (a copy seeded from ``out_dir`` does not count) in the staging
  folder, the commit starts. It is refused, with nothing moved, if
  ``out_dir`` changed while the notebooks ran (another run, a hand edit, a
  notebook writing there directly: the staged results could rest on stale
  inputs) or if a move could not succeed (a directory where a file goes, a
  file where a folder goes, no write permission). Then the marker
  ``out_dir/.regeneration-in-progress`` is written, the files the notebooks
  wrote (new or modified since seeding, grouped by notebook in run order) are
  moved into ``out_dir`` one by one with :func:`os.replace` (copy, then
  replace, across filesystems), then the executed copies, then ``README.md``
  is written (atomically), and the marker is removed last.
* **Interrupted commit.** Should the commit itself be interrupted (an
  ``OSError``, Ctrl-C, a killed process), the marker stays; it lists the
  notebooks whose outputs may now mix two runs. A later run that finds it
  logs a warning and proceeds; it removes the marker only once it has
  committed every notebook listed there (otherwise it keeps the marker with
  the notebooks still outstanding), and :func:`write_summary` puts a warning
  naming those notebooks at the top of ``README.md`` while the marker exists.
  A marker that appears or changes while a run is in progress (a concurrent
  run into the same ``out_dir``) makes that run fail before it moves anything.
* Files are never deleted from ``out_dir``; outputs a notebook no longer
  writes stay until removed by hand.

Executed copies are made reproducible before they are committed: papermill's
``start_time``/``end_time``/``duration`` fields and nbclient's timing
metadata are removed, the injected-parameters cell gets a fixed id, and the
staging path is replaced by ``out_dir`` everywhere in the notebook.

Exit codes: 0 success, 1 a notebook failed (or the commit failed), 2 bad input.
"""

from __future__ import annotations

import argparse
import errno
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

from supercav.params import ParameterError, load_scenario, load_vehicle
from supercav.report import markdown_table
from supercav.nbparams import (
    NotebookParameterError,
    check_overrides,
    get_spec,
    load_registry,
    notebook_parameter_names,
    notebook_parameter_values,
    repo_root,
)

__all__ = [
    "COMMIT_MARKER",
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
    "read_commit_marker",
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
#: Marker file in ``out_dir`` that exists only while outputs are being moved into it.
COMMIT_MARKER = ".regeneration-in-progress"
#: Prefix of the temporary files :func:`write_summary` creates in ``out_dir``.
SUMMARY_TMP_PREFIX = ".README-"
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
        cell_values = notebook_parameter_values(source)
    except NotebookParameterError as exc:
        raise _BadInput(f"notebook {notebook.name}: {exc}") from exc
    checked.pop("out_dir")
    for name, check in PARAMETER_FILE_CHECKS.items():
        if name not in allowed:
            continue
        default = next(spec.default for spec in get_spec(notebook.spec_name) if spec.name == name)
        value = checked.get(name, cell_values.get(name, default))
        if not isinstance(value, str):
            continue  # a parameters-cell value of another type fails in the notebook's check
        try:
            check(_resolve(repo, value), repo)
        except ParameterError as exc:
            raise _BadInput(f"notebook {notebook.name}: parameter {name!r}: {exc}") from exc
    return _Run(notebook, source, checked)


def _resolve(repo: Path, value: str) -> Path:
    """A notebook path parameter as the notebooks resolve it (relative: to the repository)."""
    path = Path(value).expanduser()
    return path if path.is_absolute() else repo / path


def _check_vehicle_file(path: Path, repo: Path) -> None:
    load_vehicle(path)


def _check_scenario_file(path: Path, repo: Path) -> None:
    scenario = load_scenario(path)
    vehicle = _resolve(repo, scenario.meta["vehicle_file"])
    try:
        load_vehicle(vehicle)
    except ParameterError as exc:
        raise ParameterError(f"{path} [meta].vehicle_file names an invalid vehicle file: {exc}") from exc


#: Notebook parameters naming parameter files, loaded (strictly) before anything runs.
PARAMETER_FILE_CHECKS: dict[str, Callable[[Path, Path], None]] = {
    "vehicle_file": _check_vehicle_file,
    "scenario_file": _check_scenario_file,
}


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


def _run_notebook(
    run: _Run,
    staging: Path,
    out_dir: Path,
    repo: Path,
    before: Mapping[str, tuple[int, int]] | None = None,
) -> None:
    """Execute one notebook into ``staging``; raise _NotebookFailure on any failure.

    ``before`` is the staging snapshot taken just before: an expected output
    that is unchanged since then (a copy seeded from ``out_dir``) was not
    written by this run and counts as missing.
    """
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
    problems = _missing_outputs(staging, run.notebook.expected_outputs, before)
    if problems:
        raise _NotebookFailure(
            f"notebook {name} did not write its expected outputs: " + ", ".join(problems)
        )
    try:
        normalise_executed_file(executed, staging, out_dir, run.source, repo)
    except (OSError, ValueError) as exc:
        raise _NotebookFailure(f"notebook {name}: cannot read its executed copy: {exc}") from exc


def _missing_outputs(
    root: Path, expected: Iterable[str], before: Mapping[str, tuple[int, int]] | None = None
) -> list[str]:
    """Describe expected outputs that are missing, empty or (with ``before``) not rewritten."""
    problems = []
    for rel in expected:
        path = root / rel
        if not path.is_file():
            problems.append(f"{rel} (missing)")
        elif path.stat().st_size == 0:
            problems.append(f"{rel} (empty)")
        elif before is not None and before.get(rel) == _stat_key(path):
            problems.append(f"{rel} (not written by this run; only the previous run's copy exists)")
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


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {rel: _stat_key(root / rel) for rel in _files_below(root)}


def _is_runner_file(rel: str) -> bool:
    """Files of the runner itself in the output root: summary, marker, temporary files."""
    return rel == SUMMARY_NAME or ("/" not in rel and rel.startswith("."))


def _seed_staging(out_dir: Path, staging: Path) -> dict[str, tuple[int, int]]:
    """Copy ``out_dir``'s outputs into ``staging``; return the staging snapshot."""
    for rel in _files_below(out_dir):
        if _is_runner_file(rel) or rel.startswith(f"{EXECUTED_DIR}/"):
            continue
        target = staging / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(out_dir / rel, target)
    for sub in (*OUTPUT_SUBDIRS, EXECUTED_DIR):
        (staging / sub).mkdir(exist_ok=True)
    return _snapshot(staging)


def _changed_files(staging: Path, snapshot: Mapping[str, tuple[int, int]]) -> list[str]:
    """Output files (not executed copies) new or modified in ``staging`` since ``snapshot``."""
    return [
        rel
        for rel in _files_below(staging)
        if not rel.startswith(f"{EXECUTED_DIR}/") and not _is_runner_file(rel)
        and snapshot.get(rel) != _stat_key(staging / rel)
    ]


def _commit_order(
    plan: Sequence[_Run], written: Mapping[str, list[str]], changed: Iterable[str]
) -> list[str]:
    """Changed files grouped by the first notebook (in run order) that wrote them."""
    pending = dict.fromkeys(changed)
    ordered = []
    for run in plan:
        for rel in written.get(run.notebook.name, []):
            if rel in pending:
                ordered.append(rel)
                del pending[rel]
    return [*ordered, *pending]


def _commit_obstacles(out_dir: Path, moves: Iterable[str]) -> list[str]:
    """Problems that would stop a move part-way (checked before anything is moved)."""
    problems = []
    if out_dir.exists() and not os.access(out_dir, os.W_OK | os.X_OK):
        problems.append(f"{out_dir} is not writable")
    for rel in moves:
        target = out_dir / rel
        if target.is_dir():
            problems.append(f"{rel} is a directory")
        for parent in PurePosixPath(rel).parents:
            folder = out_dir / parent
            if str(parent) != "." and folder.exists() and not folder.is_dir():
                problems.append(f"{parent.as_posix()} is not a directory")
    return list(dict.fromkeys(problems))


def _move(source: Path, target: Path) -> None:
    """``os.replace``; across filesystems (``out_dir`` a mount point): copy, then replace."""
    try:
        os.replace(source, target)
    except OSError as exc:
        if exc.errno != errno.EXDEV:
            raise
        tmp = target.with_name(f".{target.name}.reproduce-tmp")
        try:
            shutil.copy2(source, tmp)
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise


# --------------------------------------------------------------------------- commit marker


def _marker_bytes(out_dir: Path) -> bytes | None:
    """Raw content of the commit marker, or None if there is none."""
    try:
        return (out_dir / COMMIT_MARKER).read_bytes()
    except FileNotFoundError:
        return None
    except OSError:  # a directory or an unreadable file: present, content unknown
        return b"<unreadable>"


def read_commit_marker(
    out_dir: str | os.PathLike, notebooks: Sequence[NotebookSpec] = ()
) -> list[str] | None:
    """Notebooks listed by ``out_dir``'s commit marker (see the module docstring).

    Parameters
    ----------
    out_dir : path-like
        Output root.
    notebooks : sequence of NotebookSpec
        All known notebooks: an unreadable or malformed marker lists them all.

    Returns
    -------
    list of str or None
        ``None`` when there is no marker (the last commit completed).
    """
    raw = _marker_bytes(Path(out_dir))
    if raw is None:
        return None
    try:
        names = json.loads(raw.decode("utf-8"))["notebooks"]
        if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
            return names
    except (ValueError, KeyError, TypeError):
        pass
    return [nb.name for nb in notebooks] or ["(unknown notebooks)"]


def _write_marker(out_dir: Path, names: Sequence[str], exclusive: bool) -> None:
    """Write the commit marker listing ``names``; ``exclusive``: fail if one exists."""
    text = json.dumps(
        {
            "what": "python -m supercav reproduce is moving outputs into this folder, or was "
                    "interrupted while doing so: the outputs of these notebooks may mix two "
                    "runs until they are regenerated",
            "notebooks": list(names),
            "pid": os.getpid(),
            "host": platform.node(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
        indent=1,
    ) + "\n"
    path = out_dir / COMMIT_MARKER
    if exclusive:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        return
    fd, tmp = tempfile.mkstemp(prefix=COMMIT_MARKER + "-", dir=out_dir)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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
    lines, rows = ["## Notebooks", ""], []
    for nb in notebooks:
        executed = out_dir / nb.executed_path
        if executed.is_file():
            link = f"[{nb.executed_path}]({_link(nb.executed_path)})"
            params = _injected_parameters(executed)
            overrides = ", ".join(f"`{k}={v!r}`" for k, v in sorted(params.items())) or "none"
        else:
            link, overrides = "not run", ""
        rows.append([nb.name, nb.description, link, overrides])
    lines.append(markdown_table(["Notebook", "Description", "Executed copy", "Overrides"], rows).rstrip("\n"))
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
    lines = ["## Environment", "", markdown_table(["Package", "Version"], package_versions().items()).rstrip("\n")]
    lines += ["", "## Parameter files", ""]
    hashes = parameter_file_hashes(repo)
    if hashes:
        lines.append(markdown_table(["File", "SHA-256"], ([f"`{rel}`", f"`{digest}`"] for rel, digest
                                                         in hashes.items())).rstrip("\n"))
    else:
        lines.append("(no data/**/*.toml files)")
    return [*lines, ""]


def _interrupted_section(names: Sequence[str]) -> list[str]:
    if not names:
        return []
    listed = ", ".join(f"`{n}`" for n in names)
    return [
        f"> **Warning: this folder may be inconsistent.** A regeneration was interrupted while "
        f"moving its outputs here (marker `{COMMIT_MARKER}`). The outputs of {listed} may mix "
        "two runs. Re-run `python -m supercav reproduce` for them before relying on them.",
        "",
    ]


def render_summary(
    out_dir: Path,
    notebooks: Sequence[NotebookSpec],
    repo: Path,
    *,
    interrupted: Sequence[str] | None = None,
) -> str:
    """Return the summary Markdown for ``out_dir`` (see :func:`write_summary`)."""
    if interrupted is None:
        interrupted = read_commit_marker(out_dir, notebooks) or []
    lines = [
        "# Reproduction report",
        "",
        "Generated by `python -m supercav reproduce`; regenerate rather than edit.",
        "",
        *_interrupted_section(interrupted),
        *_notebook_section(out_dir, notebooks),
        *_summary_sections(out_dir, notebooks),
        *_figures_section(out_dir, notebooks),
        *_tables_section(out_dir),
        *_environment_section(repo),
    ]
    text = re.sub(r"\n{3,}", "\n\n", "\n".join(lines))
    return text.rstrip() + "\n"


def write_summary(
    out_dir: str | os.PathLike,
    notebooks: Sequence[NotebookSpec],
    repo: str | os.PathLike | None = None,
    *,
    interrupted: Sequence[str] | None = None,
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
    interrupted : sequence of str, optional
        Notebooks whose outputs may mix two runs (an interrupted commit);
        default: those listed by ``out_dir``'s commit marker, if any. When
        non-empty, a warning naming them opens the summary.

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
    text = render_summary(out_dir, notebooks, repo, interrupted=interrupted)
    target = out_dir / SUMMARY_NAME
    fd, tmp = tempfile.mkstemp(prefix=SUMMARY_TMP_PREFIX, suffix=".md", dir=out_dir)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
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
        0 success, 1 a notebook failed or the commit was refused or failed,
        2 bad input (nothing ran). See the module docstring for what is left
        in ``out_dir`` after a failure (in short: nothing changed, unless the
        commit itself broke off, which the commit marker records).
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
    marker_at_start = _marker_bytes(out_dir)
    out_at_start = _snapshot(out_dir) if out_dir.is_dir() else {}
    interrupted = read_commit_marker(out_dir, notebooks)
    if interrupted is not None:
        error_log(
            f"warning: {out_dir / COMMIT_MARKER} exists: a previous run was interrupted while "
            f"committing its outputs into {out_dir}; the outputs of {', '.join(interrupted)} "
            "there may mix two runs. Proceeding; the marker is removed once all of them have "
            "been regenerated."
        )
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    for old in sorted(out_dir.parent.glob(STAGING_PREFIX + "*")):
        error_log(
            f"warning: found the staging folder {old}, left by a run that was killed (or one "
            "still running into the same parent folder); remove it if no run is active"
        )
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir.parent))
    try:
        try:
            seed = _seed_staging(out_dir, staging)
            written: dict[str, list[str]] = {}
            for number, run in enumerate(plan, start=1):
                label = f"[{number}/{len(plan)}] {run.notebook.name}"
                log(f"{label} ...")
                started = time.perf_counter()
                before = _snapshot(staging)
                try:
                    _run_notebook(run, staging, out_dir, repo, before)
                except _NotebookFailure as exc:
                    log(f"{label} ... FAILED ({time.perf_counter() - started:.1f} s)")
                    error_log(f"error: {exc}")
                    error_log(
                        f"error: stopped at {run.notebook.name}; nothing was written to {out_dir} "
                        f"(all or nothing: the outputs of the {number - 1} notebook(s) that "
                        f"completed in this run are discarded too); {SUMMARY_NAME} not updated"
                    )
                    return EXIT_NOTEBOOK_FAILED
                written[run.notebook.name] = _changed_files(staging, before)
                log(f"{label} ... ok ({time.perf_counter() - started:.1f} s)")
            problems = [
                f"{run.notebook.name}: {problem}"
                for run in plan
                for problem in _missing_outputs(staging, run.notebook.expected_outputs)
            ]
            if problems:
                error_log(
                    "error: expected outputs missing or empty after all notebooks ran (removed or "
                    f"emptied by a later notebook?): {', '.join(problems)}; nothing was written "
                    f"to {out_dir}; {SUMMARY_NAME} not updated"
                )
                return EXIT_NOTEBOOK_FAILED
            files = _commit_order(plan, written, _changed_files(staging, seed))
        except KeyboardInterrupt:
            error_log(f"error: interrupted; nothing was written to {out_dir}; "
                      f"{SUMMARY_NAME} not updated")
            return EXIT_NOTEBOOK_FAILED
        except OSError as exc:
            error_log(f"error: the staging folder {staging} failed ({exc}); nothing was written "
                      f"to {out_dir}; {SUMMARY_NAME} not updated")
            return EXIT_NOTEBOOK_FAILED
        return _commit_all(plan, files, staging, out_dir, notebooks, repo, marker_at_start,
                           out_at_start, interrupted or [], log, error_log)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _commit_all(
    plan: Sequence[_Run],
    files: Sequence[str],
    staging: Path,
    out_dir: Path,
    notebooks: Sequence[NotebookSpec],
    repo: Path,
    marker_at_start: bytes | None,
    out_at_start: Mapping[str, tuple[int, int]],
    interrupted: Sequence[str],
    log: Log,
    error_log: Log,
) -> int:
    """Move every staged output, then the executed copies, then write the summary."""
    names = [run.notebook.name for run in plan]
    outstanding = [name for name in interrupted if name not in names]
    marker = out_dir / COMMIT_MARKER
    moves = [*files, *(run.notebook.executed_path for run in plan)]
    nothing = f"nothing was moved; {SUMMARY_NAME} not updated"
    concurrent = (
        f"error: {marker} appeared or changed while this run was in progress (another run "
        f"committing into {out_dir}?); {nothing}"
    )
    if _marker_bytes(out_dir) != marker_at_start:
        error_log(concurrent)
        return EXIT_NOTEBOOK_FAILED
    now = _snapshot(out_dir) if out_dir.is_dir() else {}
    changed = sorted(rel for rel in {*now, *out_at_start} if now.get(rel) != out_at_start.get(rel))
    if changed:
        listed = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
        error_log(
            f"error: {out_dir} changed while this run was in progress ({listed}): another run, "
            "an editor, or a notebook writing there instead of into its out_dir parameter; the "
            f"staged results may rest on stale inputs; {nothing}"
        )
        return EXIT_NOTEBOOK_FAILED
    problems = _commit_obstacles(out_dir, moves)
    if problems:
        error_log(f"error: cannot commit into {out_dir}: {'; '.join(problems)}; {nothing}")
        return EXIT_NOTEBOOK_FAILED
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_marker(out_dir, list(dict.fromkeys([*interrupted, *names])),
                      exclusive=marker_at_start is None)
    except FileExistsError:
        error_log(concurrent)
        return EXIT_NOTEBOOK_FAILED
    except (OSError, KeyboardInterrupt) as exc:
        if marker_at_start is None:  # ours, if it got created: nothing was moved
            marker.unlink(missing_ok=True)
        error_log(f"error: cannot write {marker} ({exc!r}); {nothing}")
        return EXIT_NOTEBOOK_FAILED
    moved = 0
    try:
        for rel in moves:
            target = out_dir / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            _move(staging / rel, target)
            moved += 1
        summary = write_summary(out_dir, notebooks, repo, interrupted=outstanding)
        if outstanding:
            _write_marker(out_dir, outstanding, exclusive=False)
        else:
            marker.unlink()
    except (OSError, KeyboardInterrupt) as exc:
        what = "was interrupted" if isinstance(exc, KeyboardInterrupt) else f"failed ({exc})"
        error_log(
            f"error: moving the outputs into {out_dir} {what} after {moved} of {len(moves)} "
            f"file(s); the files there may now mix two runs; {marker} is left in place (the "
            "next run warns about it); re-run to restore a consistent state"
        )
        return EXIT_NOTEBOOK_FAILED
    log(f"committed {len(files)} output file(s) and {len(plan)} executed notebook(s) "
        f"into {out_dir}")
    if outstanding:
        error_log(
            f"warning: the outputs of {', '.join(outstanding)} in {out_dir} may still mix two "
            f"runs (the interrupted commit); {marker} is kept until they are regenerated"
        )
    log(f"summary: {summary}")
    return EXIT_OK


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


def _interrupt_on_sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point of ``reproduce``; returns the exit code.

    SIGTERM is handled like Ctrl-C (a clean failure: staging removed, ``out_dir``
    untouched, or the commit marker left if the commit itself was cut short).
    """
    import signal
    import threading

    args = build_parser(prog).parse_args(argv)
    out_dir = args.out if args.out is not None else repo_root() / "reports"
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _interrupt_on_sigterm)
    try:
        return reproduce(out_dir, quick=args.quick, only=args.only)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
