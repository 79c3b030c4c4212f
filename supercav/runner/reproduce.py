"""``python -m supercav reproduce``: run the notebooks with papermill and publish their outputs.

Everything is checked before a notebook runs (exit 2); the notebooks run into a staging copy of
``OUT`` (:class:`~supercav.runner.publish.Staging`), which is published by one atomic exchange only
when all of them succeeded (OUT is otherwise unchanged; a SIGKILL leaves the old or the new tree);
the kernels compute deterministically (:func:`kernel_environment`). ``--quick`` never writes into
``reports/``; ``--check`` compares a never-published regeneration with the files of git ``HEAD`` when
``OUT`` is the repository's ``reports/`` (:func:`committed_reports`), else with ``OUT``. ``OUT`` may
not be a link, hold a link out of itself, or be, hold or lie inside the repository's sources
(:func:`sources_problem`). The guarantees and their tests: docs/reliability.md; exit codes:
``reproduce -h``.
"""

from __future__ import annotations

import argparse
import io
import logging
import math
import os
import platform
import re
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
import tomllib
import uuid
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import nbformat

from supercav.paths import is_repository_root, repo_root
from supercav.runner import executed, outputs_check, publish, summary
from supercav.studies import notebook_params
from supercav.validation import load_toml

__all__ = ["cpu_pinning_environment", "kernel_environment", "main", "reproduce"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
MAX_TIMEOUT_S = 4 * 3600.0  # the largest --timeout (s): no run may hang for hours
QUICK_OUT, LOCK = f"{notebook_params.SCRATCH_DIR}/quick", "requirements-lock.txt"
#: What an OUT may not be, hold or lie inside (the root: it may hold OUT, reports/, but not be it).
SOURCES = ("notebooks", "supercav", "data", ".git")
GIT_TIMEOUT_S = 60.0  # git archive of reports/ at HEAD (--check)
Log = Callable[[str], Any]

#: Variables every notebook kernel gets, overriding the caller's (see :func:`kernel_environment`).
KERNEL_ENVIRONMENT: dict[str, str] = {"MPLBACKEND": "Agg", "OPENBLAS_NUM_THREADS": "1",
                                      "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                                      "PYTHONHASHSEED": "0"}
# A caller's matplotlibrc or BLAS-core / numpy CPU-feature overrides would change outputs.
_KERNEL_ENVIRONMENT_DROPPED = ("MATPLOTLIBRC", "OPENBLAS_CORETYPE", "OPENBLAS_VERBOSE",
                               "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")


def kernel_environment(repo: Path, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of the kernels (from ``base``, default ``os.environ``): ``repo`` first on
    ``PYTHONPATH`` (the checkout reproduced is the one imported), deterministic maths."""
    env = dict(os.environ if base is None else base)
    rest = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != str(repo)]
    env["PYTHONPATH"] = os.pathsep.join([str(repo), *rest])
    env.setdefault("PYDEVD_DISABLE_FILE_VALIDATION", "1")
    # One BLAS thread (a threaded reduction's order, hence the last bits, depends on the thread
    # count) and Agg (with the inline backend the executed copies embed figures as base64).
    env.update(KERNEL_ENVIRONMENT)
    env = {k: v for k, v in env.items() if k not in _KERNEL_ENVIRONMENT_DROPPED}
    return {**env, **cpu_pinning_environment()}


#: numpy's dispatched AVX-512 code paths (its exp, log, sin, sorting ... differ in the last
#: bits from the AVX2 ones); disabled on x86-64 so that every AVX2 machine computes alike. numpy < 2.4
#: names them AVX512F ... AVX512_SPR, numpy >= 2.4 groups them as X86_V4 (plus AVX512_ICL, AVX512_SPR);
#: only the names this numpy dispatches are passed (:func:`_numpy_avx512_targets`), so it does not warn.
_NUMPY_AVX512_FEATURES = ("X86_V4", "AVX512F", "AVX512CD", "AVX512_KNL", "AVX512_KNM", "AVX512_SKX", "AVX512_CLX",
                          "AVX512_CNL", "AVX512_ICL", "AVX512_SPR")


def _numpy_avx512_targets() -> str:
    """The names of :data:`_NUMPY_AVX512_FEATURES` that this numpy dispatches, space-separated."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__ as dispatched  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__ as dispatched
    return " ".join(f for f in _NUMPY_AVX512_FEATURES if f in set(dispatched))


def cpu_pinning_environment(machine: str | None = None, cpu_flags: Iterable[str] | None = None
                            ) -> dict[str, str]:
    """Variables that make x86-64 machines with AVX2 run the same floating-point kernels.

    OpenBLAS picks its kernels by CPU model and numpy picks AVX2 or AVX-512 paths; the choices
    differ in the last bits. On x86-64 with AVX2 and FMA (``machine``, ``cpu_flags``: default
    this machine's), OpenBLAS is pinned to its Haswell kernels (which it also picks on AMD Zen)
    and numpy's AVX-512 paths are disabled; elsewhere nothing is pinned.
    """
    if (machine or platform.machine()).lower() not in ("x86_64", "amd64") or not {"avx2", "fma"} \
            <= (set(cpu_flags) if cpu_flags is not None else _cpu_flags()):
        return {}
    return {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": _numpy_avx512_targets()}


def _cpu_flags() -> set[str]:
    """The ``flags`` line of ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        lines = Path("/proc/cpuinfo").read_text(encoding="ascii", errors="replace").splitlines()
    except OSError:
        return set()
    return next((set(ln.partition(":")[2].split()) for ln in lines if ln.startswith("flags")),
                set())


def _kernel_manager_class(env: Mapping[str, str], cwd: Path, connection_dir: Path) -> type:
    """ipykernel's own spec (a ``python3`` kernelspec may name another interpreter) under
    ``sys.executable`` with ``env`` and ``cwd``, its connection file in ``connection_dir``."""
    import zmq
    from ipykernel.kernelspec import RESOURCES, get_kernel_dict
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpec

    class CurrentInterpreterKernelManager(AsyncKernelManager):
        @property
        def kernel_spec(self) -> KernelSpec:
            if self._kernel_spec is None:
                spec = get_kernel_dict()  # its log (stderr) quiet: an interrupt at shutdown logs a traceback
                self._kernel_spec = KernelSpec(resource_dir=RESOURCES, **{
                    **spec, "argv": [*spec["argv"], "--IPKernelApp.log_level=CRITICAL"]})
            return self._kernel_spec

        async def start_kernel(self, **kw: Any) -> None:
            name = uuid.uuid4().hex[:12]
            self.connection_file = str(connection_dir / f"kernel-{name}.json")
            kw.update(env=dict(env), cwd=str(cwd))
            if os.name == "posix":
                # Unix sockets in the private connection folder, not TCP ports: two kernels starting at
                # once could be handed the same free port (a ZMQError "Address already in use" in the
                # kernel), and no other process can reach them.
                self.transport, self.ip = "ipc", str(connection_dir / f"k-{name}")
            elif zmq.has("curve"):  # encrypt the kernel's TCP sockets when pyzmq can
                kw.setdefault("transport_encryption", "auto")
            with _LIVE_LOCK:
                _LIVE_KERNELS.setdefault(str(connection_dir), set()).add(self)
            await super().start_kernel(**kw)

        async def _async_interrupt_kernel(self) -> None:
            # jupyter_client interrupts a kernel before shutting it down, and ipykernel then
            # logs "KeyboardInterrupt caught in kernel": noise in a passing run.
            if not self.shutting_down:
                await super()._async_interrupt_kernel()

    return CurrentInterpreterKernelManager


class _DropDeadKernelTasks(logging.Filter):
    """Drops asyncio's "Task exception was never retrieved" for nbclient's DeadKernelError."""

    def filter(self, record: logging.LogRecord) -> bool:
        from nbclient.exceptions import DeadKernelError
        return not (record.exc_info and isinstance(record.exc_info[1], DeadKernelError))


def _quiet_abandoned_cell_tasks() -> None:
    """After an interrupt the kernel dies with the run (Ctrl-C reaches the whole group), and the
    cell's polling task, abandoned by the interrupted event loop, ends in DeadKernelError;
    asyncio would log its traceback when the task is collected, after our one-line message."""
    log = logging.getLogger("asyncio")
    if not any(isinstance(f, _DropDeadKernelTasks) for f in log.filters):
        log.addFilter(_DropDeadKernelTasks())


#: Kernel managers started by a run, by the run's connection folder: what to stop when the run
#: ends early (a notebook failed beside it, or an interrupt reached the runner only).
_LIVE_KERNELS: dict[str, set] = {}
_LIVE_LOCK = threading.Lock()
#: Notebooks run at the same time (``--jobs``): each kernel has one BLAS thread, so two fill a
#: 2-core machine; the outputs do not depend on it (each kernel is its own process).
DEFAULT_JOBS, MAX_JOBS = min(2, os.cpu_count() or 1), 8


def _stop_kernels(kernel_dir: Path) -> None:
    """Kill the kernels of the run whose connection folder is ``kernel_dir`` (their threads then
    end with nbclient's DeadKernelError within its 1-s liveness poll)."""
    with _LIVE_LOCK:
        managers = list(_LIVE_KERNELS.pop(str(kernel_dir), ()))
    for km in managers:
        process = getattr(getattr(km, "provisioner", None), "process", None)
        if process is not None and process.poll() is None:
            try:
                process.kill()
            except OSError:
                pass


class BadInput(Exception):
    """Invalid request, found before anything runs (exit 2)."""
    exit_code = EXIT_BAD_INPUT


class NotebookFailed(Exception):
    """A notebook failed (exit 1); the message names it (and the cell)."""


def select_notebooks(notebooks: Sequence[notebook_params.Notebook], only: Iterable[str] | str | None
                     ) -> list[notebook_params.Notebook]:
    """The notebooks named by ``--only`` (names or prefixes, comma-separated), in run order;
    :class:`BadInput` for an empty name or names matching nothing (the known ones listed)."""
    if only is None:
        return list(notebooks)
    tokens = [t.strip() for item in ([only] if isinstance(only, str) else only)
              for t in item.split(",")]
    if not tokens or not all(tokens):
        raise BadInput("--only: empty notebook name; give names or prefixes such as 04 "
                       "(omit --only to run every notebook)")
    unknown = [t for t in tokens if not any(nb.name.startswith(t) for nb in notebooks)]
    if unknown:
        raise BadInput(f"--only: unknown notebook {', '.join(map(repr, unknown))}; known: "
                       f"{', '.join(nb.name for nb in notebooks)}")
    return [nb for nb in notebooks if any(nb.name.startswith(t) for t in tokens)]


def _plan(notebooks: Sequence[notebook_params.Notebook], only: Any, quick: bool, repo: Path,
          out_dir: Path, timeout: float | None) -> list[tuple[notebook_params.Notebook, Path, dict]]:
    """Check the whole request; return (notebook, source file, parameters) per run."""
    selected = select_notebooks(notebooks, only)
    if timeout is not None and not (isinstance(timeout, (int, float))
                                    and 0 < timeout <= MAX_TIMEOUT_S):
        raise BadInput(f"--timeout: expected seconds in (0, {MAX_TIMEOUT_S:g}], got {timeout!r}")
    if quick and out_dir.is_relative_to((repo / "reports").resolve()):
        raise BadInput(f"--quick --out {out_dir}: a quick run never writes over the committed "
                       f"results; omit --out (default {QUICK_OUT}) or choose another folder")
    problem = sources_problem(out_dir, repo) or publish.out_problem(out_dir)
    if problem:
        raise BadInput(problem)
    if links := publish.links_out_of(out_dir):  # a notebook would write through it (or a copy carry it)
        link, target = links[0]
        raise BadInput(f"--out {out_dir}: {link} is a symbolic link to {target}, out of OUT ({len(links)} such "
                       "link(s)); a run never writes through a link out of OUT: remove it, or replace it by "
                       "the file itself")
    runs = []
    for nb in selected:
        source = repo / nb.path
        if not source.is_file():
            raise BadInput(f"notebook {nb.name}: file not found: {source}")
        values = dict(nb.quick) if quick else {}
        try:
            names = notebook_params.parameter_names_in_cell(source)
            undeclared = [n for n in names if n != "out_dir" and n not in nb.params.model_fields]
            if undeclared:
                raise BadInput(f"notebook {nb.name}: its parameters cell ({source}) assigns "
                               f"{', '.join(undeclared)}, not declared in its parameters model")
            notebook_params.check_parameters(nb, values)
            for rel in nb.data_files:  # a regular file of bounded size and nesting, valid TOML
                try:
                    load_toml(repo / rel)
                except tomllib.TOMLDecodeError as exc:
                    raise ValueError(f"{repo / rel}: not valid TOML ({exc})") from None
        except (notebook_params.NotebookParameterError, OSError, ValueError) as exc:
            named = str(exc).startswith(f"notebook {nb.name}")
            raise BadInput(str(exc) if named else f"notebook {nb.name}: {exc}") from exc
        runs.append((nb, source, values))
    return runs


def sources_problem(out_dir: Path, repo: Path) -> str | None:
    """Why ``out_dir`` would replace the repository's sources (one line), or None.

    OUT is replaced as a whole by the exchange: it may not be the repository root or one of
    :data:`SOURCES`, lie above them, or lie inside one of :data:`SOURCES` (``reports/`` and
    ``scratch/`` inside the root are fine), nor be another checkout. Compared as given and with
    links resolved.
    """
    root = Path(os.path.abspath(repo))
    sources = [root, *(root / name for name in SOURCES)]
    outs = {Path(os.path.abspath(out_dir)), Path(os.path.realpath(out_dir))}
    for source in sources:
        for real in {source, Path(os.path.realpath(source))}:
            for out in outs:
                if real.is_relative_to(out) or (source != root and out.is_relative_to(real)):
                    what = ("is" if out == real else "holds" if real.is_relative_to(out) else "lies inside")
                    return (f"--out {out_dir} {what} the repository's {'root' if source == root else source.name + '/'} "
                            f"({real}); OUT is replaced as a whole, so it may not be, hold or lie inside the "
                            "sources (the root, " + ", ".join(f"{n}/" for n in SOURCES) + "); use reports/ or "
                            "a folder outside the repository")
    if os.path.isdir(out_dir) and not os.path.islink(out_dir) and is_repository_root(out_dir):
        return (f"--out {out_dir} is a supercav-ilc checkout (pyproject.toml, data/, notebooks/); OUT is replaced "
                "as a whole: use its reports/ or a folder outside it")
    return None


def committed_reports(repo: Path, out_dir: Path, into: Path) -> tuple[Path | None, str]:
    """``reports/`` as committed in git ``HEAD``, extracted below ``into``, when ``out_dir`` is the
    repository's ``reports/``; else None. Also what is compared with, for the report."""
    if os.path.realpath(out_dir) != os.path.realpath(repo / "reports"):
        return None, f"{out_dir} as it is (OUT is not the repository's reports/, so not git HEAD)"
    def git(*args: str) -> bytes:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, timeout=GIT_TIMEOUT_S,
                              check=True).stdout

    try:
        commit = git("rev-parse", "--short=12", "HEAD").decode().strip()
        archive = git("archive", "--format=tar", "HEAD", "--", "reports")
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(into, filter="data")  # no link, device or path out of ``into``
    except (OSError, subprocess.SubprocessError, tarfile.TarError) as exc:
        why = (exc.stderr or b"").decode(errors="replace").strip().splitlines()[-1:] if isinstance(
            exc, subprocess.CalledProcessError) else [str(exc)]
        return None, (f"reports/ of the working tree (not git HEAD: git could not give it: "
                      f"{(why or ['no output'])[0][:120]})")
    return into / "reports", f"reports/ as committed in git HEAD ({commit})"


def _where(name: str, source: Path, cell_source: str, near: int = 0) -> str:
    """'notebook NAME failed in cell I of FILE': I 0-based in the source (markdown counted)."""
    try:
        found = [i for i, cell in enumerate(nbformat.read(source, as_version=4).cells) if cell.source == cell_source]
    except (OSError, ValueError, AttributeError):
        found = []
    first = next((ln.strip() for ln in cell_source.splitlines() if ln.strip()), "")
    cell = (f"cell {min(found, key=lambda i: abs(i - near))}" if found
            else "a cell (the injected parameters?)")
    return f"notebook {name} failed in {cell} of {source}" + (
        f" (starts with: {first[:100]})" if first else "")


def _drop_links_at_outputs(tree: Path, runs: Sequence[tuple[notebook_params.Notebook, Path, dict]]) -> list[str]:
    """Remove from the staging ``tree`` the links at the selected notebooks' outputs and executed
    copies, or at a folder above one (a notebook writes a file there, never through a link)."""
    dropped = []
    for nb, _, _ in runs:
        for rel in (*nb.outputs, nb.executed_path):
            for part in [*reversed(Path(rel).parents[:-1]), Path(rel)]:
                if (tree / part).is_symlink():
                    (tree / part).unlink()
                    dropped.append(part.as_posix())
    return dropped


def _snapshot(root: Path) -> dict[str, tuple]:
    """(mode, size, mtime) of every regular file below ``root`` (:func:`~.publish.snapshot`: links not followed)."""
    return {rel: key[1:] for rel, key in publish.snapshot(root).items() if key[0] == "file"}


def _missing_outputs(tree: Path, nb: notebook_params.Notebook, before: Mapping | None = None
                     ) -> list[str]:
    """Expected outputs missing, empty or (given ``before``) not rewritten by this run."""
    now = _snapshot(tree)
    return [f"{rel} (missing)" if rel not in now else f"{rel} (empty)" if now[rel][1] == 0
            else f"{rel} (not written by this run; only the previous copy exists)"
            for rel in nb.outputs
            if rel not in now or now[rel][1] == 0 or (before or {}).get(rel) == now[rel]]


def _run_notebook(nb: notebook_params.Notebook, source: Path, values: dict, tree: Path, repo: Path,
                  timeout_s: float, kernel_dir: Path) -> None:
    """Execute one notebook into ``tree`` with papermill; raise NotebookFailed on any failure."""
    import papermill
    from nbclient.exceptions import DeadKernelError
    from papermill.exceptions import PapermillExecutionError

    target = tree / nb.executed_path
    target.parent.mkdir(parents=True, exist_ok=True)
    before = _snapshot(tree)
    deadline, running = time.monotonic() + timeout_s, {"source": ""}

    def remaining(cell: Mapping) -> int:  # nbclient: the budget left for this cell
        running["source"] = cell.source
        return max(1, math.ceil(deadline - time.monotonic()))

    try:
        papermill.execute_notebook(
            str(source), str(target), parameters={**values, "out_dir": str(tree)},
            kernel_name="python3", cwd=str(repo), progress_bar=False, record_timing=False,
            kernel_manager_class=_kernel_manager_class(kernel_environment(repo), repo, kernel_dir),
            timeout_func=remaining)
    except TimeoutError as exc:  # nbclient's CellTimeoutError
        raise NotebookFailed(f"{_where(nb.name, source, running['source'])}: timed out after "
                             f"{timeout_s:g} s (its budget; --timeout SECONDS)") from exc
    except PapermillExecutionError as exc:
        if exc.ename == "KeyboardInterrupt":  # the terminal's Ctrl-C reached the kernel too
            raise KeyboardInterrupt from exc
        text = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", "\n".join(exc.traceback or []))
        tail = text.strip().splitlines()[-12:]
        raise NotebookFailed(
            f"{_where(nb.name, source, exc.source, exc.cell_index - 1)}: {exc.ename}: "
            f"{exc.evalue}" + "".join(f"\n    {line}" for line in tail)) from exc
    except DeadKernelError as exc:
        raise NotebookFailed(f"notebook {nb.name}: the kernel died ({exc})") from exc
    except KeyboardInterrupt:
        _quiet_abandoned_cell_tasks()
        raise
    except OSError:  # a full disk: reported as such
        raise
    except Exception as exc:  # papermill, nbclient or zmq errors: report, do not crash
        raise NotebookFailed(f"notebook {nb.name}: execution failed: "
                             f"{type(exc).__name__}: {exc}") from exc
    problems = _missing_outputs(tree, nb, before)
    if problems:
        raise NotebookFailed(f"notebook {nb.name} did not write its expected outputs: "
                             f"{', '.join(problems)}")


def _run_all(runs: list, tree: Path, repo: Path, timeout: float | None, kernel_dir: Path,
             jobs: int, log: Log) -> tuple | None:
    """Execute ``runs`` into ``tree``, at most ``jobs`` at a time, in order, each once the
    notebooks it reads (:attr:`Notebook.reads`, among ``runs``) have finished.

    Returns None, or ``(notebook, NotebookFailed, n_completed)`` for the first failure; the
    kernels still running are then stopped, as on an interrupt (KeyboardInterrupt re-raised
    once every kernel of the run is dead and every thread has ended)."""
    pending = list(enumerate(runs, start=1))
    names = {nb.name for nb, _, _ in runs}
    done: set[str] = set()
    running: dict = {}
    with ThreadPoolExecutor(max_workers=max(1, jobs), thread_name_prefix="notebook") as pool:
        try:
            while pending or running:
                for item in list(pending):
                    number, (nb, source, values) = item
                    if len(running) >= jobs:
                        break
                    if any(name in names and name not in done for name in nb.reads):
                        continue  # its inputs are still being computed
                    pending.remove(item)
                    log(f"[{number}/{len(runs)}] {nb.name} ...")
                    future = pool.submit(_run_notebook, nb, source, values, tree, repo,
                                         timeout if timeout is not None else nb.timeout_s, kernel_dir)
                    running[future] = (number, nb, time.perf_counter())
                if not running:  # cannot happen for the declared order (reads point backwards)
                    raise RuntimeError(f"notebooks waiting on each other: {[nb.name for _, (nb, _, _) in pending]}")
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in sorted(finished, key=lambda f: running[f][0]):
                    number, nb, started = running.pop(future)
                    label, exc = f"[{number}/{len(runs)}] {nb.name}", future.exception()
                    seconds = time.perf_counter() - started
                    if exc is None:
                        log(f"{label} ... ok ({seconds:.1f} s)")
                        done.add(nb.name)
                    elif isinstance(exc, NotebookFailed):
                        log(f"{label} ... FAILED ({seconds:.1f} s)")
                        return nb, exc, len(done)
                    else:  # KeyboardInterrupt (the kernel's), OSError: as from a serial run
                        raise exc
        finally:  # a failure or an interrupt: the other kernels stop; the pool joins the threads
            _stop_kernels(kernel_dir)
    return None


def reproduce(out_dir: str | os.PathLike, *, quick: bool = False, only: Any = None,
              timeout: float | None = None, check: bool = False,
              repo: str | os.PathLike | None = None,
              notebooks: Sequence[notebook_params.Notebook] | None = None,
              log: Log | None = None, error_log: Log | None = None, jobs: int | None = None) -> int:
    """Regenerate the selected notebooks' outputs into ``out_dir``; return the exit code.

    Parameters
    ----------
    only : str or iterable of str, optional
        Names or prefixes to run (:func:`select_notebooks`); the others' outputs are kept.
    timeout : float, optional
        Wall-clock budget of every notebook in s (default: each notebook's ``timeout_s``).
    check : bool
        Compare the regenerated tree with ``out_dir`` instead of publishing it.
    repo, notebooks : optional
        Repository root (the kernels' cwd) and notebooks in run order; default this package's.
    jobs : int, optional
        Notebooks executed at the same time (1 to ``MAX_JOBS``; default ``DEFAULT_JOBS``).
    """
    log = log or (lambda line: print(line, flush=True))  # flushed: progress shows in a pipe or a log file
    error_log = error_log or (lambda line: print(line, file=sys.stderr, flush=True))
    repo = Path(repo).resolve() if repo is not None else repo_root()
    given = Path(os.path.abspath(Path(out_dir).expanduser()))  # a link at OUT itself is refused, not followed
    out_dir = given.parent.resolve() / given.name if given.name else given
    notebooks = list(notebook_params.NOTEBOOKS if notebooks is None else notebooks)
    unchanged = f"{out_dir} unchanged"
    stage_name, stage = "staging copy", None
    try:
        if check and (quick or not out_dir.is_dir()):
            raise BadInput(f"--check compares a full run with the folder of its outputs: "
                           f"{'not with --quick' if quick else f'{out_dir} is not a folder'}")
        jobs = DEFAULT_JOBS if jobs is None else jobs
        if isinstance(jobs, bool) or not isinstance(jobs, int) or not 1 <= jobs <= MAX_JOBS:
            raise BadInput(f"--jobs: expected an integer from 1 to {MAX_JOBS} (notebooks run at the "
                           f"same time), got {jobs!r}")
        runs = _plan(notebooks, only, quick, repo, out_dir, timeout)
        with publish.Staging(out_dir) as stage, \
                tempfile.TemporaryDirectory(prefix="supercav-kernels-") as kernel_dir:
            tree = Path(stage.tree)
            for rel in _drop_links_at_outputs(tree, runs):  # links inside OUT: a file in their place
                log(f"note: {out_dir / rel} is a symbolic link; the run writes its output in its place")
            at_start = _snapshot(tree)
            failed = _run_all(runs, tree, repo, timeout, Path(kernel_dir), jobs, log)
            if failed is not None:
                nb, exc, n_done = failed
                error_log(f"error: {exc}")
                error_log(f"error: stopped at {nb.name}; {unchanged} (the outputs of the "
                          f"{n_done} notebook(s) that completed are discarded too)")
                return EXIT_FAILED
            missing = [f"{nb.name}: {p}" for nb, _, _ in runs for p in _missing_outputs(tree, nb)]
            if missing:
                error_log(f"error: expected outputs missing after all notebooks ran (removed "
                          f"by a later notebook?): {', '.join(missing)}; {unchanged}")
                return EXIT_FAILED
            # the absolute paths in the executed copies (all resolved; OUT outside the repository stays)
            shown = executed.display_path(out_dir, repo)
            for nb, _, _ in runs:
                executed.normalise_executed_file(tree / nb.executed_path,
                                                 {str(tree): shown, str(out_dir): shown, f"{repo}/": ""})
            summary.write_summary(tree, notebooks, repo, quick=quick)
            if check:
                written = sorted(rel for rel, key in _snapshot(tree).items()
                                 if at_start.get(rel) != key)
                timing = {rel for nb in notebooks for rel in nb.timing_outputs}
                head, against = committed_reports(repo, out_dir, Path(kernel_dir) / "head")
                committed = head or out_dir
                # against HEAD: the files the run wrote (the others are the working tree's, not the code's)
                diffs = outputs_check.compare_trees(tree, committed, written, timing, only_compared=head is not None)
                owned = ("tables/", "figures/", "data/", "notebooks/", f"{summary.SUMMARY_SECTIONS_DIR}/")
                listed = outputs_check.regular_files(head) if head is not None else at_start
                diffs += [f"{rel}: stale (committed, but no notebook writes it)" for rel in sorted(listed)
                          if only is None and rel not in written and rel not in summary.BENCH_OUTPUTS
                          and rel.startswith(owned)]
                report = outputs_check.format_report(diffs, len(written), shown=shown, against=against)
                note = diffs and (repo / LOCK).is_file() and outputs_check.lock_note(repo / LOCK)
                (error_log if diffs else log)(report + (f"\n{note}" if note else ""))
                return EXIT_FAILED if diffs else EXIT_OK
            stage_name = "publication"
            stage.publish()  # defers signals itself: they are taken when OUT is the new tree
        log(f"published {len(runs)} notebook(s)' outputs into {out_dir}; summary: "
            f"{out_dir / summary.SUMMARY_NAME}" + (" (--quick: not the reproduction)" * quick))
        return EXIT_OK
    except (BadInput, publish.PublishError) as exc:  # PublishError: 2 before anything ran, or 1
        error_log(f"error: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _quiet_abandoned_cell_tasks()
        published = stage is not None and stage.published  # set once the exchange is done
        error_log("error: interrupted; " + (f"after {out_dir} was published" if published
                                            else unchanged))
        return EXIT_INTERRUPTED
    except OSError as exc:  # a full disk, a vanished file: one line
        where = f" ({exc.filename})" if exc.filename else ""
        error_log(f"error: the {stage_name} failed{where}: {exc.strerror or exc}; {unchanged}")
        return EXIT_FAILED


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """Argument parser of the ``reproduce`` command."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Re-run the notebooks and regenerate reports, all or nothing.",
        epilog="Exit codes: 0 success (--check: identical), 1 a notebook failed or (--check) "
               "outputs differ, 2 bad input, 130 interrupted; OUT is unchanged unless 0.")
    parser.add_argument("--out", type=Path, metavar="OUT",
                        help=f"output folder (default: reports/, with --quick {QUICK_OUT}/)")
    parser.add_argument("--check", action="store_true",
                        help="regenerate into a staging copy and compare with OUT byte for byte "
                             "(timing outputs by structure); OUT is not changed")
    parser.add_argument("--quick", action="store_true",
                        help="each notebook's quick parameters: a smoke run, not the reproduction")
    parser.add_argument("--only", action="append", metavar="NAME",
                        help="run only these notebooks (name or prefix such as 04; repeatable or "
                             "comma-separated); the others' outputs are kept")
    parser.add_argument("--jobs", type=int, metavar="N",
                        help=f"notebooks executed at the same time, 1 to {MAX_JOBS} (default "
                             f"{DEFAULT_JOBS} here: min(2, CPUs)); the outputs do not depend on it")
    parser.add_argument("--timeout", type=float, metavar="SECONDS",
                        help=f"each notebook's wall-clock budget (at most {MAX_TIMEOUT_S:g})")
    return parser


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Entry point of ``reproduce``: SIGTERM and SIGHUP are handled like Ctrl-C (exit 130)."""
    args = build_parser(prog).parse_args(argv)
    repo = repo_root()
    out_dir = args.out or repo / (QUICK_OUT if args.quick else "reports")
    if args.quick and args.out is None:
        (repo / notebook_params.SCRATCH_DIR).mkdir(exist_ok=True)  # the git-ignored scratch folder
        print(f"--quick: writing into {out_dir} (reduced sizes, not the reproduction; "
              "--out OUT to choose)", flush=True)
    previous = {signum: signal.signal(signum, signal.default_int_handler)
                for signum in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return reproduce(out_dir, quick=args.quick, only=args.only, timeout=args.timeout,
                         check=args.check, repo=repo, jobs=args.jobs)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
