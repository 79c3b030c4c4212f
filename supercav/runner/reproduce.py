"""Batch regeneration of every table, figure and executed notebook.

``python -m supercav reproduce [--out DIR] [--quick] [--only NAME ...]`` runs
the registered notebooks (:data:`NOTEBOOKS`, filled by
:func:`register_notebook`, normally from ``supercav.runner.registry``) in order with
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
Every run either succeeds (exit 0) or leaves ``out_dir`` byte-for-byte as it
was (exit 1 or 2). The mechanism is in :mod:`supercav.runner.staging`.

* **Checks first (exit 2).** Unknown or empty ``--only`` names, missing
  notebook files, a parameters cell that assigns names the spec does not
  know, unknown or invalid overrides (:func:`supercav.runner.nbparams.check_overrides`),
  invalid parameter files (``vehicle_file``/``scenario_file`` values, and the
  vehicle file a scenario names, loaded with :mod:`supercav.vehicle.params`), and an
  unusable output location: ``--out`` below a regular file, a parent or an
  output folder that is not writable, a symbolic link or unreadable file in
  it, a folder where a file is written (``README.md``, an expected output),
  a top-level folder to be replaced that is not writable or is a mount
  point. Nothing runs and nothing is written (``out_dir`` is not created).
* **Staging.** The run works in ``out_dir/.reproduce-staging-XXXX/tree``, a
  complete copy of ``out_dir`` (top-level dot entries and ``README.md``
  excepted; read-only files copied writable), so a notebook reads what
  earlier notebooks wrote and files the run does not produce (the user's,
  other notebooks' outputs with ``--only``) are part of the new tree. The
  notebooks' ``out_dir`` parameter is this tree; their kernels' connection
  files go to ``.reproduce-staging-XXXX/kernel``. The staging folder is
  locked by its run (``owner.json`` names the pid); a run removes the
  staging folders of dead runs it finds. Nothing in ``out_dir`` itself is
  touched while notebooks run.
* **Failure.** If any notebook fails (an exception in a cell, a dead kernel,
  an interrupt, its time budget used up, a missing or empty expected
  output), the run stops, the staging folder is removed and the exit code is
  1, with ``out_dir`` unchanged -- including the outputs of notebooks that
  completed earlier in the same run, which are discarded. The failure message
  (stderr) names the notebook and, for a cell error or a timeout, the cell's
  0-based index in the source notebook (markdown cells counted).
* **Commit.** When every notebook succeeded and every expected output exists,
  is non-empty and was written by this run, the summary ``README.md`` is
  written *into the staging tree* and original file modes are restored
  there. Then, with ``out_dir`` locked, the commit is refused (exit 1,
  nothing changed) if ``out_dir`` changed while the notebooks ran or a
  rename could fail (permissions, another filesystem); otherwise the
  top-level entries that differ are swapped in with two renames each
  (:func:`supercav.runner.staging.swap_in`), with signals deferred. Nothing that
  can fail is left after the first rename; should a rename fail anyway, the
  renames done are undone.
* **Killed during the swap.** The journal ``out_dir/.regeneration-in-progress``
  (written durably before the first rename) names the staging folder and the
  entries; the next run completes the swap from that (complete, checked)
  staging folder. A journal that cannot be read, fails its schema or would
  move anything outside ``out_dir`` stops the run (exit 1, one line naming
  it, saying how to recover by hand) with nothing moved or deleted; see
  :mod:`supercav.runner.staging`. If the staging folder it names is gone, the
  marker stays, listing the notebooks whose outputs may mix two
  runs: later runs warn, :func:`write_summary` puts a warning naming them at
  the top of ``README.md``, and the marker is removed once all of them have
  been regenerated.
* Files are never deleted from ``out_dir``; outputs a notebook no longer
  writes stay until removed by hand (a file a notebook deletes in its
  staging tree is restored).

Executed copies are made reproducible before they are committed: papermill's
``start_time``/``end_time``/``duration`` fields and nbclient's timing
metadata are removed, the injected-parameters cell gets a fixed id, and no
absolute path of the machine remains: the staging path and ``out_dir`` are
replaced everywhere in the notebook (injected cell, papermill metadata,
outputs) by ``out_dir`` relative to the repository (``reports``) when it is
inside it, and other paths inside the repository are made relative to it
(:func:`display_path`). Writers (``write_table``, ``save_figure``) display
nothing, so a cell ending in one prints no path.

Exit codes: 0 success, 1 a notebook failed (or the commit failed), 2 bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import re
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Callable, Iterable, Mapping, Sequence

from supercav.runner import staging
from supercav.runner.limits import LimitError, check_limits
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle
from supercav.runner.staging import COMMIT_MARKER, STAGING_PREFIX
from supercav.runner.nbparams import (
    NotebookParameterError,
    check_overrides,
    get_spec,
    load_registry,
    notebook_parameter_names,
    notebook_parameter_values,
    repo_root,
)
from supercav.runner.executed import (
    display_path,
    normalise_executed_file,
    normalise_executed_notebook,
)
from supercav.runner.summary import (
    BENCH_OUTPUTS,
    KEY_PACKAGES,
    SUMMARY_NAME,
    package_versions,
    parameter_file_hashes,
    read_commit_marker,
    render_summary,
    write_summary,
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
    "KERNEL_ENVIRONMENT",
    "cpu_pinning_environment",
    "kernel_environment",
    "main",
    "normalise_executed_file",
    "normalise_executed_notebook",
    "package_versions",
    "parameter_file_hashes",
    "read_commit_marker",
    "register_notebook",
    "display_path",
    "render_summary",
    "reproduce",
    "select_notebooks",
    "write_summary",
]

EXIT_OK = 0
EXIT_NOTEBOOK_FAILED = 1
EXIT_BAD_INPUT = 2

#: Default wall-clock budget of one notebook (s), when its spec gives none.
DEFAULT_TIMEOUT_S = 600.0
#: Largest accepted ``--timeout`` (s): no run may be allowed to hang for hours.
MAX_TIMEOUT_S = 4 * 3600.0
#: Folder (below the output root) of the executed notebooks.
EXECUTED_DIR = "notebooks"
#: Folders created in the output root for the notebooks to write into.
OUTPUT_SUBDIRS = ("tables", "figures", "data")
KERNEL_NAME = "python3"
#: Outputs of other commands under the output root (``sweep``, ``bench``): a check
#: (``reproduce --check``) neither compares them nor calls them stale. A trailing ``/``: a folder.
FOREIGN_OUTPUTS = ("sweeps/", *BENCH_OUTPUTS)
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
        Name of its parameter spec in :mod:`supercav.runner.nbparams`.
    quick_parameters : dict
        Parameter overrides used with ``--quick``.
    expected_outputs : sequence of str
        Files the notebook must write, relative to the output root
        (e.g. ``"tables/model_poles_zeros.csv"``).
    description : str
        One line for the summary.
    timeout_s : float
        Wall-clock budget of one execution in s (a few times its normal
        duration); ``reproduce --timeout`` overrides it.
    timing_outputs : sequence of str
        Outputs (relative to the output root) that hold wall-clock timings:
        they differ from run to run, and the summary lists them last.

    Notes
    -----
    The summary (:func:`write_summary`) groups tables and figures by the
    notebook whose ``expected_outputs`` name them, so a new notebook's
    outputs appear there once it is registered.
    """

    name: str
    path: Path
    spec_name: str
    quick_parameters: Mapping[str, Any] = field(default_factory=dict)
    expected_outputs: tuple[str, ...] = ()
    description: str = ""
    timeout_s: float = DEFAULT_TIMEOUT_S
    timing_outputs: tuple[str, ...] = ()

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
        if isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, (int, float)) \
                or not 0 < self.timeout_s <= MAX_TIMEOUT_S:
            raise ValueError(f"NotebookSpec {self.name}: timeout_s must be a number of seconds "
                             f"in (0, {MAX_TIMEOUT_S}], got {self.timeout_s!r}")
        if isinstance(self.timing_outputs, str):
            raise ValueError(f"NotebookSpec {self.name}: timing_outputs must be a list of paths")
        timing = tuple(_relative_output(self.name, p) for p in self.timing_outputs)
        object.__setattr__(self, "timing_outputs", timing)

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
        comma-separated. ``None`` selects all; an empty name is an error.

    Returns
    -------
    list of NotebookSpec

    Raises
    ------
    ValueError
        Naming the tokens that match nothing and listing the known names.
    """
    if only is not None:
        items = [only] if isinstance(only, str) else list(only)
        if not items or any(not token.strip() for item in items for token in item.split(",")):
            raise ValueError(f"--only: empty notebook name in {items!r}; give names or prefixes "
                             "such as 04 (omit --only to run every notebook)")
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
        raise _BadInput("no notebooks registered (is supercav/runner/registry.py present?)")
    unknown = sorted(set(parameters) - set(names))
    if unknown:
        raise _BadInput(f"parameters given for unknown notebook(s) {unknown}; known: {names}")
    location = staging.out_location_problem(out_dir)
    if location:
        raise _BadInput(location)
    runs = [_plan_one(nb, quick, parameters.get(nb.name, {}), repo, out_dir) for nb in selected]
    targets = [rel for run in runs
               for rel in (*run.notebook.expected_outputs, run.notebook.executed_path)]
    problems = staging.out_tree_problems(out_dir, [*targets, SUMMARY_NAME])
    if problems:
        listed = "; ".join(problems[:3]) + (f" (and {len(problems) - 3} more)"
                                            if len(problems) > 3 else "")
        raise _BadInput(f"--out {out_dir} cannot be regenerated: {listed}")
    return runs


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
    specs = get_spec(notebook.spec_name)
    values = {spec.name: checked.get(spec.name, cell_values.get(spec.name, spec.default))
              for spec in specs if spec.name != "out_dir"}
    try:
        check_limits(notebook.spec_name, values, repo)
    except LimitError as exc:
        raise _BadInput(f"notebook {notebook.name}: {exc}") from exc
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


#: Variables every notebook kernel gets, overriding the caller's (see :func:`kernel_environment`).
KERNEL_ENVIRONMENT: dict[str, str] = {
    "MPLBACKEND": "Agg",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "PYTHONHASHSEED": "0",
}
# A caller's matplotlibrc location or a BLAS core / numpy CPU-feature override would change
# the output too (cpu_pinning_environment sets the last two where it pins the kernels).
_KERNEL_ENVIRONMENT_DROPPED = ("MATPLOTLIBRC", "OPENBLAS_CORETYPE", "OPENBLAS_VERBOSE",
                               "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")


def kernel_environment(repo: Path, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of the notebook kernels: ``repo`` first on ``PYTHONPATH``.

    With the package installed (``pip install -e .``) kernels import it anyway; the path
    makes sure they import the ``supercav`` of the checkout being reproduced, the one whose
    notebooks and data they run (another checkout, or a non-editable install, may be the
    one installed).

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
    # Whatever the caller's environment, every kernel computes and draws the same way:
    # one BLAS thread (a multithreaded reduction sums in an order that depends on the
    # thread count, which changes the last bits of every table) and the Agg backend
    # (with the inline backend the executed copies embed every figure as base64).
    env.update(KERNEL_ENVIRONMENT)
    for name in _KERNEL_ENVIRONMENT_DROPPED:
        env.pop(name, None)
    env.update(cpu_pinning_environment())
    return env


#: numpy's dispatched AVX-512 code paths (its exp, log, sin, sorting ... differ in the last
#: bits from the AVX2 ones); disabled on x86-64 so that every AVX2 machine computes alike.
_NUMPY_AVX512_FEATURES = ("AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX "
                          "AVX512_CNL AVX512_ICL AVX512_SPR")


def cpu_pinning_environment(machine: str | None = None, cpu_flags: Iterable[str] | None = None
                            ) -> dict[str, str]:
    """Variables that make x86-64 machines with AVX2 run the same floating-point kernels.

    OpenBLAS picks its kernels by CPU model at run time (Haswell, Zen, SkylakeX, ...), and
    numpy picks AVX2 or AVX-512 code paths; the choices differ in the last bits. On an x86-64
    CPU with AVX2 and FMA the kernels are pinned to OpenBLAS's Haswell kernels (which it also
    picks on AMD Zen) and numpy's AVX-512 paths are disabled, so results are the same on every
    such machine. Elsewhere nothing is pinned (and results may differ in the last bits).

    Parameters
    ----------
    machine : str, optional
        ``platform.machine()``; given in tests.
    cpu_flags : iterable of str, optional
        The CPU's flags; default: read from ``/proc/cpuinfo`` (Linux).

    Returns
    -------
    dict
        ``OPENBLAS_CORETYPE`` and ``NPY_DISABLE_CPU_FEATURES``, or nothing.

    Examples
    --------
    >>> cpu_pinning_environment("x86_64", {"avx2", "fma"})["OPENBLAS_CORETYPE"]
    'Haswell'
    >>> cpu_pinning_environment("aarch64", set())
    {}
    """
    machine = (machine or platform.machine()).lower()
    if machine not in ("x86_64", "amd64"):
        return {}
    flags = set(cpu_flags) if cpu_flags is not None else _cpu_flags()
    if not {"avx2", "fma"} <= flags:
        return {}
    return {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": _NUMPY_AVX512_FEATURES}


def _cpu_flags() -> set[str]:
    """The ``flags`` line of ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def _kernel_manager_class(
    env: Mapping[str, str], cwd: Path, connection_dir: Path | None = None
) -> type:
    """Kernel manager running ipykernel under ``sys.executable`` with ``env`` and ``cwd``.

    A ``python3`` kernelspec found on the Jupyter path may point at another
    interpreter; ipykernel's own spec (``sys.executable -m ipykernel_launcher``)
    is used instead so the kernel sees the runner's packages. With
    ``connection_dir``, the connection file (it holds the session key) is
    written there instead of the shared temporary folder: the runner removes
    that folder on every exit it survives, and the next run removes the
    folder of a run that was killed.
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
            if connection_dir is not None and not self.connection_file:
                self.connection_file = str(connection_dir / f"kernel-{uuid.uuid4()}.json")
            kw["env"] = dict(env)
            kw["cwd"] = str(cwd)
            if zmq.has("curve"):  # encrypt the kernel's TCP sockets when pyzmq can
                kw.setdefault("transport_encryption", "auto")
            await super().start_kernel(**kw)

        async def _async_interrupt_kernel(self) -> None:
            # jupyter_client interrupts every kernel before it asks it to shut down, and
            # ipykernel logs "KeyboardInterrupt caught in kernel" when that SIGINT lands in
            # its event loop: noise in a passing run. At shutdown the notebook has finished
            # (or failed and been reported); the shutdown request, then a kill, follow anyway.
            if self.shutting_down:
                return
            await super()._async_interrupt_kernel()

    return CurrentInterpreterKernelManager


class NotebookTimeout(Exception):
    """A notebook used up its wall-clock budget; ``cell_source`` is the cell then running."""

    def __init__(self, timeout_s: float, cell_source: str) -> None:
        super().__init__(f"timed out after {timeout_s:g} s")
        self.timeout_s = timeout_s
        self.cell_source = cell_source


def _execute_notebook(
    source: Path,
    executed: Path,
    parameters: dict,
    repo: Path,
    *,
    timeout_s: float | None = None,
    kernel_dir: Path | None = None,
) -> None:
    """Run one notebook with papermill, writing the executed copy to ``executed``.

    ``timeout_s`` is the budget of the whole notebook: each cell may run for
    what is left of it (nbclient's ``timeout_func``), so the cell that uses
    it up is stopped and named (:class:`NotebookTimeout`).
    """
    import papermill

    running: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    if timeout_s is not None:
        deadline = time.monotonic() + timeout_s

        def remaining(cell: Any) -> int:
            running["source"] = cell.get("source", "")
            return max(1, math.ceil(deadline - time.monotonic()))

        extra["timeout_func"] = remaining
    try:
        papermill.execute_notebook(
            str(source),
            str(executed),
            parameters=parameters,
            kernel_name=KERNEL_NAME,
            cwd=str(repo),
            progress_bar=False,
            kernel_manager_class=_kernel_manager_class(kernel_environment(repo), repo, kernel_dir),
            record_timing=False,
            **extra,
        )
    except TimeoutError as exc:  # nbclient's CellTimeoutError
        if timeout_s is None:
            raise
        raise NotebookTimeout(timeout_s, running.get("source", "")) from exc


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


def _cell_index_of(source: Path, cell_source: str) -> int | None:
    """0-based index of the first cell of ``source`` with exactly this source text."""
    try:
        cells = json.loads(source.read_text(encoding="utf-8")).get("cells", [])
    except (OSError, ValueError):
        return None
    for index, cell in enumerate(cells):
        text = cell.get("source", "")
        if ("".join(text) if isinstance(text, list) else text) == cell_source:
            return index
    return None


def _describe_timeout(run: _Run, exc: NotebookTimeout) -> str:
    index = _cell_index_of(run.source, exc.cell_source)
    where = (f"in cell {index} of {run.source}" if index is not None
             else f"in a cell of {run.source} (the injected parameters?)")
    first = next((ln.strip() for ln in exc.cell_source.splitlines() if ln.strip()), "")
    starts = f"; the cell starts with: {first[:100]}" if first else ""
    return (f"notebook {run.notebook.name} timed out {where} after {exc.timeout_s:g} s "
            f"(its budget; raise it with --timeout SECONDS){starts}")


def _run_notebook(
    run: _Run,
    staging: Path,
    out_dir: Path,
    repo: Path,
    before: Mapping[str, tuple[int, int]] | None = None,
    *,
    timeout_s: float | None = None,
    kernel_dir: Path | None = None,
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
    options: dict[str, Any] = {}
    if timeout_s is not None:
        options["timeout_s"] = timeout_s
    if kernel_dir is not None:
        options["kernel_dir"] = kernel_dir
    try:
        _execute_notebook(run.source, executed, {**run.overrides, "out_dir": str(staging)}, repo,
                          **options)
    except NotebookTimeout as exc:
        raise _NotebookFailure(_describe_timeout(run, exc)) from exc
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


def _stat_key(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_size, stat.st_mtime_ns


def _changed_files(root: Path, snapshot: Mapping[str, tuple[int, int]]) -> list[str]:
    """Output files (not executed copies, not the summary) new or modified since ``snapshot``."""
    return [
        rel for rel, key in staging.snapshot(root).items()
        if not rel.startswith(f"{EXECUTED_DIR}/") and rel != SUMMARY_NAME
        and snapshot.get(rel) != key
    ]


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
    timeout: float | None = None,
    check: bool = False,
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
        ``supercav.runner.registry``.
    log : callable
        Receives progress lines.
    parameters : mapping, optional
        Extra overrides per notebook name (applied after the quick ones).
    error_log : callable, optional
        Receives error messages; default: print to stderr.
    timeout : float, optional
        Wall-clock budget of every notebook in s (default: each notebook's
        ``timeout_s``). A notebook still running when it is used up fails the
        run, naming the notebook and the cell.
    check : bool
        Regenerate into the staging folder as usual, then compare the result with
        ``out_dir`` instead of swapping it in (:mod:`supercav.runner.outputs_check`): every file
        written must be byte-identical to its copy in ``out_dir`` except the timing outputs
        (compared by structure), and after a full run no committed file may be left that no
        notebook writes. ``out_dir`` is never changed. Returns 1, listing the files, if any
        differ.

    Returns
    -------
    int
        0 success (with ``check``: identical), 1 a notebook failed, the commit was
        refused or (``check``) the outputs differ, 2 bad input
        (nothing ran). After 1 or 2, ``out_dir`` is byte-for-byte as it was
        (except that a run first completes a swap that a killed run left
        half-done, see :func:`supercav.runner.staging.recover`).
    """
    error_log = error_log or _print_stderr
    repo = Path(repo).resolve() if repo is not None else repo_root()
    out_dir = Path(out_dir).expanduser().resolve()
    if notebooks is None:
        load_registry()
        notebooks = list(NOTEBOOKS)
    try:
        if check and quick:
            raise _BadInput("--check compares with the committed outputs of a full run; "
                            "--quick outputs cannot be checked against them")
        if check and not out_dir.is_dir():
            raise _BadInput(f"--check: {out_dir} is not a folder of committed outputs")
        if check and os.path.lexists(out_dir / COMMIT_MARKER):
            raise _BadInput(f"--check: {out_dir / COMMIT_MARKER} exists (an interrupted "
                            "regeneration); run `python -m supercav reproduce` to complete it first")
        plan = _plan(notebooks, only, quick, parameters or {}, repo, out_dir)
        if timeout is not None and not (isinstance(timeout, (int, float))
                                        and 0 < timeout <= MAX_TIMEOUT_S):
            raise _BadInput(f"--timeout: expected a number of seconds in (0, {MAX_TIMEOUT_S}], "
                            f"got {timeout!r}")
        created = _create_out_dir(out_dir)
    except _BadInput as exc:
        error_log(f"error: {exc}")
        return EXIT_BAD_INPUT
    unchanged = f"nothing was changed in {out_dir}"
    stage: staging.Staging | None = None
    keep_staging = False
    try:
        with staging.locked(out_dir):
            interrupted = staging.recover(out_dir, error_log)  # JournalError: nothing moved
            staging.clean_stale(out_dir, error_log)
            if interrupted is not None:
                error_log(
                    f"warning: {out_dir / COMMIT_MARKER} exists: a previous run was interrupted "
                    f"while committing its outputs into {out_dir}; the outputs of "
                    f"{', '.join(interrupted)} there may mix two runs. Proceeding; the marker is "
                    "removed once all of them have been regenerated."
                )
            stage = staging.Staging.create(out_dir)
            marker_at_start = staging.marker_bytes(out_dir)
            out_at_start = staging.snapshot(out_dir)
            stage.seed()
        tree = stage.tree
        for sub in (*OUTPUT_SUBDIRS, EXECUTED_DIR):
            (tree / sub).mkdir(exist_ok=True)
        code = _run_all(plan, stage, out_dir, repo, log, error_log, timeout)
        if code != EXIT_OK:
            return code
        names = [run.notebook.name for run in plan]
        outstanding = [name for name in interrupted or [] if name not in names]
        try:
            stage.restore()
            write_summary(tree, notebooks, repo, interrupted=outstanding)
        except Exception as exc:  # noqa: BLE001 - any failure here must leave out_dir alone
            error_log(f"error: cannot build the summary in the staging folder "
                      f"({type(exc).__name__}: {exc}); {unchanged}")
            return EXIT_NOTEBOOK_FAILED
        written = _changed_files(tree, out_at_start)
        if check:  # every file the run wrote, executed copies and summary included
            rewritten = [rel for rel, key in staging.snapshot(tree).items()
                         if out_at_start.get(rel) != key]
            return _check_outputs(tree, out_dir, repo, rewritten, plan, notebooks, log, error_log)
        with staging.locked(out_dir):
            code = _check_before_swap(out_dir, stage, out_at_start, marker_at_start, error_log)
            if code is not None:
                return code
            entries = staging.changed_entries(out_dir, tree, out_at_start)
            problems = staging.swap_problems(out_dir, tree, entries)
            if problems:
                error_log(f"error: cannot commit into {out_dir}: {'; '.join(problems)}; "
                          f"{unchanged}")
                return EXIT_NOTEBOOK_FAILED
            try:
                received = staging.swap_in(out_dir, stage, entries, names, outstanding,
                                           marker_at_start)
            except staging.SwapBroken as exc:
                keep_staging = True
                error_log(f"error: replacing the contents of {out_dir} failed ({exc}); "
                          f"{out_dir / COMMIT_MARKER} and {stage.path} are kept: the next run "
                          "completes the replacement")
                return EXIT_NOTEBOOK_FAILED
            except OSError as exc:
                error_log(f"error: replacing the contents of {out_dir} failed ({exc}); the "
                          f"renames done were undone; {unchanged}")
                return EXIT_NOTEBOOK_FAILED
        created.clear()
        log(f"committed {len(written)} output file(s) and {len(plan)} executed notebook(s) "
            f"into {out_dir}")
        if outstanding:
            error_log(
                f"warning: the outputs of {', '.join(outstanding)} in {out_dir} may still mix "
                f"two runs (the interrupted commit); {out_dir / COMMIT_MARKER} is kept until "
                "they are regenerated"
            )
        if received:
            error_log("warning: a signal arrived while the results were being swapped in; the "
                      "swap was completed first")
        log(f"summary: {out_dir / SUMMARY_NAME}")
        return EXIT_OK
    except KeyboardInterrupt:
        error_log(f"error: interrupted; {unchanged}; {SUMMARY_NAME} not updated")
        return EXIT_NOTEBOOK_FAILED
    except staging.JournalError as exc:  # an untrusted, unreadable or unfinishable journal
        error_log(f"error: {exc}")
        return EXIT_NOTEBOOK_FAILED
    except staging.OutChanged as exc:
        error_log(f"error: {out_dir} changed while this run was reading it ({exc}: another "
                  f"run or an editor?); {unchanged}")
        return EXIT_NOTEBOOK_FAILED
    except OSError as exc:
        where = f" {exc.filename}" if exc.filename else ""
        error_log(f"error: staging failed at{where}: {exc.strerror or exc}; {unchanged}")
        return EXIT_NOTEBOOK_FAILED
    finally:
        if stage is not None:
            stage.release() if keep_staging else stage.close()
        for folder in reversed(created):  # created by this run, and the run failed: remove
            with contextlib.suppress(OSError):
                folder.rmdir()


def _check_outputs(tree: Path, out_dir: Path, repo: Path, written: Sequence[str],
                   plan: Sequence[_Run], notebooks: Sequence[NotebookSpec], log: Log,
                   error_log: Log) -> int:
    """Compare a run's staging tree with ``out_dir`` (``reproduce --check``); 0 if identical."""
    from supercav.runner.outputs_check import compare_trees, format_report

    timing = {rel for nb in notebooks for rel in nb.timing_outputs}
    complete = {run.notebook.name for run in plan} == {nb.name for nb in notebooks}
    differences = compare_trees(tree, out_dir, written, timing, complete=complete,
                                foreign=FOREIGN_OUTPUTS)
    lines = format_report(differences, display_path(out_dir, repo), len(written),
                          sorted(timing & set(written)))
    for line in lines:
        (error_log if differences else log)(line)
    return EXIT_NOTEBOOK_FAILED if differences else EXIT_OK


def _create_out_dir(out_dir: Path) -> list[Path]:
    """Create ``out_dir`` and its missing parents; return those created (outermost first)."""
    missing = []
    folder = out_dir
    while not os.path.lexists(folder):
        missing.append(folder)
        folder = folder.parent
    created = []
    for folder in reversed(missing):
        try:
            folder.mkdir()
        except OSError as exc:
            for made in reversed(created):
                with contextlib.suppress(OSError):
                    made.rmdir()
            raise _BadInput(f"--out {out_dir}: cannot create {folder}: "
                            f"{exc.strerror or exc}") from exc
        created.append(folder)
    return created


def _run_all(
    plan: Sequence[_Run],
    stage: staging.Staging,
    out_dir: Path,
    repo: Path,
    log: Log,
    error_log: Log,
    timeout: float | None,
) -> int:
    """Run every notebook into the staging tree and check the expected outputs."""
    tree = stage.tree
    for number, run in enumerate(plan, start=1):
        label = f"[{number}/{len(plan)}] {run.notebook.name}"
        log(f"{label} ...")
        started = time.perf_counter()
        before = staging.snapshot(tree)
        budget = timeout if timeout is not None else run.notebook.timeout_s
        try:
            _run_notebook(run, tree, out_dir, repo, before, timeout_s=budget,
                          kernel_dir=stage.kernel_dir)
        except _NotebookFailure as exc:
            log(f"{label} ... FAILED ({time.perf_counter() - started:.1f} s)")
            error_log(f"error: {exc}")
            error_log(
                f"error: stopped at {run.notebook.name}; nothing was written to {out_dir} "
                f"(all or nothing: the outputs of the {number - 1} notebook(s) that "
                f"completed in this run are discarded too); {SUMMARY_NAME} not updated"
            )
            return EXIT_NOTEBOOK_FAILED
        log(f"{label} ... ok ({time.perf_counter() - started:.1f} s)")
    problems = [
        f"{run.notebook.name}: {problem}"
        for run in plan
        for problem in _missing_outputs(tree, run.notebook.expected_outputs)
    ]
    if problems:
        error_log(
            "error: expected outputs missing or empty after all notebooks ran (removed or "
            f"emptied by a later notebook?): {', '.join(problems)}; nothing was written "
            f"to {out_dir}; {SUMMARY_NAME} not updated"
        )
        return EXIT_NOTEBOOK_FAILED
    return EXIT_OK


def _check_before_swap(
    out_dir: Path,
    stage: staging.Staging,
    out_at_start: Mapping[str, tuple[int, int]],
    marker_at_start: bytes | None,
    error_log: Log,
) -> int | None:
    """Refuse the swap if ``out_dir`` changed while the notebooks ran (None: go ahead)."""
    nothing = f"nothing was changed in {out_dir}; {SUMMARY_NAME} not updated"
    if staging.marker_bytes(out_dir) != marker_at_start:
        error_log(
            f"error: {out_dir / COMMIT_MARKER} appeared or changed while this run was in "
            f"progress (another run committing into {out_dir}?); {nothing}"
        )
        return EXIT_NOTEBOOK_FAILED
    now = staging.snapshot(out_dir)
    changed = sorted(rel for rel in {*now, *out_at_start} if now.get(rel) != out_at_start.get(rel))
    if changed:
        listed = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
        error_log(
            f"error: {out_dir} changed while this run was in progress ({listed}): another run, "
            "an editor, or a notebook writing there instead of into its out_dir parameter; the "
            f"staged results may rest on stale inputs; {nothing}"
        )
        return EXIT_NOTEBOOK_FAILED
    return None


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """Argument parser of the ``reproduce`` command."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Re-run the notebooks and regenerate tables, figures and the summary.",
        epilog="Exit codes: 0 success (with --check: identical), 1 a notebook failed (or, with "
               "--check, outputs differ: listed; or interrupted), 2 bad input.",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="output root (default: <repo>/reports)"
    )
    parser.add_argument(
        "--check", action="store_true",
        help="regenerate into a scratch copy and compare with the output root instead of "
             "replacing it: byte-identical except the timing outputs (compared by structure); "
             "lists what differs (exit 1); the output root is not changed",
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
    parser.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="wall-clock budget of each notebook (default: per notebook, a few times its "
             f"normal duration; at most {MAX_TIMEOUT_S:g})",
    )
    return parser


def _interrupt_on_sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


#: Signals handled like Ctrl-C by :func:`main` (so that the clean-up runs).
INTERRUPT_SIGNALS = ("SIGTERM", "SIGHUP")


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point of ``reproduce``; returns the exit code.

    SIGTERM and SIGHUP are handled like Ctrl-C (a clean failure: staging and
    the kernel's connection file removed, ``out_dir`` untouched).
    """
    import signal
    import threading

    args = build_parser(prog).parse_args(argv)
    out_dir = args.out if args.out is not None else repo_root() / "reports"
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for name in INTERRUPT_SIGNALS:
            signum = getattr(signal, name)
            previous[signum] = signal.signal(signum, _interrupt_on_sigterm)
    try:
        return reproduce(out_dir, quick=args.quick, only=args.only, timeout=args.timeout,
                         check=args.check)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
