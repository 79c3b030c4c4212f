"""Parameter sweeps: ``python -m supercav sweep SWEEP.toml [--workers N | --scheduler ADDRESS]``.

A sweep file expands into :class:`TaskSpec` (shard key: SHA-256 of the spec and the inputs), each
run by a pure function of :mod:`supercav.studies.sweep_tasks` in one loop over a
``concurrent.futures`` executor: in-process, a ``ProcessPoolExecutor`` of spawned workers, or a Dask
``Client.get_executor()`` after a bounded handshake. Writes go through ``tempfile.mkstemp`` and
``os.replace`` under ``publish.out_write_lock``; shards read back are untrusted: a bad one is
refused (exit 2, one line naming it) before anything runs, written or moved. The guarantees and
their tests: ``docs/reliability.md``.
Exit: 0 done, 1 tasks failed, the pool broke or a write failed, 2 bad input, 130 interrupted.
"""
from __future__ import annotations

import argparse
import asyncio
import concurrent.futures as cf
import contextlib
import json
import math
import multiprocessing
import os
import signal
import stat
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Sequence

from pydantic import BaseModel, ConfigDict, StrictBool, StrictFloat, StrictInt, StrictStr

from supercav.report.tables import FLOAT_FORMAT  # the tables' digits: byte-identical re-runs
from supercav.runner.publish import out_write_lock, write_text  # reproduce never exchanges reports/ mid-write
from supercav.studies.sweep_tasks import (TASKS, Sweep, SweepContext, SweepSpecError, TaskSpec, estimate,
                                          load_sweep)
from supercav.validation import (Bound, InputFileError, ValidationError, checked, errors, file_kind, keys_at,
                                 one_line, read_regular_file)

__all__ = ["SweepSpecError", "TaskSpec", "SweepContext", "Sweep", "SweepSummary", "load_sweep", "estimate",
           "collect", "default_out_dir", "run_sweep", "main", "connect_scheduler"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
MAX_SHARD_BYTES = 16 << 20  # a real shard is a few KB
SCHEDULER_TIMEOUT_S, WORKER_WAIT_S = 5.0, 30.0  # each exchange with a scheduler; for its first worker
HEARTBEAT_S = 2.0  # how often a Dask run asks the scheduler whether it is alive and has workers
MISSED_HEARTBEATS = 2  # unanswered in a row: the scheduler is lost (one may be a loaded machine's)
INTERRUPT_GRACE_S = 10.0  # for the running tasks after a first signal
MAX_WORKERS_PER_CPU = 2  # the tasks are CPU-bound: more only costs memory
WARM_UP_MODULES = {"selftest": ()}  # what workers import before a first task; default the model's
_MODEL_MODULES = ("supercav.studies.experiments", "supercav.ilc.trials", "supercav.vehicle.scenario",
                  "supercav.studies.section3", "supercav.studies.uncertainty")
WARM_UPS = []  # one entry per warm-up of this process (the tests read it on Dask workers)


def say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def execute_task(spec: TaskSpec, context: SweepContext) -> dict:
    """Run one task: its outcome (a shard's fields); an error of the task is recorded, not raised."""
    def _plain(v: Any) -> Any:
        v = v.item() if hasattr(v, "item") and not isinstance(v, (str, bytes)) else v
        if v is None or isinstance(v, (bool, int, float, str)):
            return v
        raise TypeError(f"row values must be scalars, got {type(v).__name__} {v!r}")
    t0, status, error = time.perf_counter(), "ok", None
    try:
        rows = [{k: _plain(v) for k, v in row.items()} for row in TASKS[spec.task].function(spec, context)]
    except Exception as exc:  # recorded per task; the sweep goes on
        rows, status, error = [], "failed", f"{type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=8)
    return {"key": spec.key, "spec": spec.as_dict(), "status": status, "rows": rows, "error": error,
            "seconds": time.perf_counter() - t0, "pid": os.getpid()}


_Scalar = StrictBool | StrictInt | StrictFloat | StrictStr | None


class Outcome(BaseModel):
    """A shard or failure record: strict types, nothing extra (NaN allowed: a lost Dask worker)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    key: Annotated[str, Bound(pattern=r"^[0-9a-f]{64}$")]
    spec: dict[str, _Scalar]
    status: Literal["ok", "failed"]
    rows: list[dict[str, _Scalar]]
    error: str | None
    seconds: Annotated[float, checked(lambda s: "a duration >= 0" if s < 0 else None)]
    pid: StrictInt | None

    def problem(self, spec: TaskSpec, status: str) -> str | None:
        """Why this is not a record of ``spec`` with ``status`` (None if it is)."""
        ok, short = self.status == "ok", spec.key[:12]
        if self.key != spec.key or self.spec != spec.as_dict():
            return f"its key or spec is not that of task {short}; expected the record of the task its name keys"
        if self.status != status:
            return f"status {self.status!r}; expected {status!r} in {'shards' if status == 'ok' else 'failed'}/"
        if ok != (self.error is None) or ok != bool(self.rows) or (ok and not math.isfinite(self.seconds)):
            return ("rows, error and seconds do not fit its status; expected rows, no error and finite seconds "
                    "in a shard, an error and no rows in a failure record")
        if len({tuple(r) for r in self.rows}) > 1 or set(self.rows[0] if ok else ()) & {"key", *self.spec}:
            return ("its rows have different columns, or a column repeats a spec field; expected the same "
                    "columns in every row, none named as a spec field")
        return rows_problem(self.rows, spec.task) if ok else None


def _missing_word(value: Any) -> str:
    return "null" if value is None else "NaN" if math.isnan(value) else repr(value)


def rows_problem(rows: list[dict], task: str) -> str | None:
    """Why ``rows`` are not a finished outcome of a ``task`` task (None if they are): not its kind's
    row count, a number that is not finite, or a missing value (NaN, null) outside the kind's
    ``missing`` columns. The text names the row (from 1), the column and what was expected."""
    kind = TASKS[task]
    if kind.n_rows is not None and len(rows) != kind.n_rows:
        return f"{len(rows)} rows; expected {kind.n_rows} (the task kind {task} declares {kind.n_rows} row(s) a task)"
    for i, row in enumerate(rows, 1):
        for column, value in row.items():
            if value is None or (isinstance(value, float) and not math.isfinite(value)):
                if column not in kind.missing:
                    return (f"row {i} column {column} is {_missing_word(value)}; expected a value, finite if a "
                            f"number (the task kind {task} declares it never missing)")
                if value is not None and not math.isnan(value):
                    return (f"row {i} column {column} is {value!r}; expected a finite number, or NaN or null "
                            f"for a missing value (the task kind {task} declares it may be missing)")
    return None


REMEDY = "remove or restore this file, then rerun (a removed shard's task runs again)"


def _refusal(out: Path, bad: list[tuple[Path, str]]) -> SweepSpecError:
    """One line naming the first bad file of ``bad`` (and how many others there are)."""
    path, problem = bad[0]
    more = f"; {len(bad) - 1} more bad file(s) in {out}" if len(bad) > 1 else ""
    return SweepSpecError(f"{path}: {problem}; {REMEDY}{more}; nothing was run, written or moved")


def scan(sweep: Sweep, out: Path, remove_stale: bool = True) -> tuple[dict[str, Outcome], dict[str, Outcome]]:
    """The valid shards and failure records (key -> Outcome) of ``sweep``'s tasks in ``out``.

    Every file ``shards/KEY.json`` and ``failed/KEY.json`` of a task of the sweep is read as
    untrusted; any that is not a valid record of its task (not a regular file, bad JSON, another
    spec, a non-finite or missing value the task kind does not allow, not its row count, a column
    or value kind unlike the other shards') raises :class:`SweepSpecError` naming it, before
    anything is written, removed or moved. The one file removed: a failure record (a regular file)
    of a task that has a valid shard, which a run killed between writing a shard and removing the
    record leaves; it is removed only when nothing else is wrong (and ``remove_stale``)."""
    def _kind(v: Any) -> str:
        return "bool" if isinstance(v, bool) else "number" if isinstance(v, (int, float)) else "string"
    tasks, shards, failed, bad, stale = {s.key: s for s in sweep.tasks}, {}, {}, [], []
    for folder, status, into in (("shards", "ok", shards), ("failed", "failed", failed)):
        for name in sorted(os.listdir(out / folder)) if (out / folder).is_dir() else ():
            key, path = name[:-5], out / folder / name
            if not name.endswith(".json") or key not in tasks:
                continue
            mode = os.lstat(path).st_mode
            if key in shards and stat.S_ISREG(mode):  # a stale failure record: superseded by its shard
                stale.append(path)
                continue
            if key in shards:
                bad.append((path, f"a failure record of a finished task that is {file_kind(mode)}; expected "
                                  "a regular file (the sweep writes no other)"))
                continue
            try:  # no link followed, size bounded; pydantic's JSON parser bounds the depth
                data = Outcome.model_validate_json(read_regular_file(path, max_bytes=MAX_SHARD_BYTES,
                                                                     follow_links=False))
                problem = data.problem(tasks[key], status)
            except ValidationError as exc:
                problem = pydantic_problem(exc, "a shard" if status == "ok" else "a failure record")
            except InputFileError as exc:
                problem = str(exc).removeprefix(f"{path}: ")[:200]
            except (OSError, ValueError) as exc:
                problem = f"cannot be read ({exc.strerror if isinstance(exc, OSError) else exc})"[:200]
            bad += [(path, problem)] if problem else []
            into.update({} if problem else {key: data})
    kinds: dict[str, Counter] = {}
    for row in (r for d in shards.values() for r in d.rows):
        for k, v in row.items():
            kinds.setdefault(k, Counter())[_kind(v)] += v is not None
    want = {k: c.most_common(1)[0][0] for k, c in kinds.items()}
    columns = Counter(tuple(sorted(d.rows[0])) for d in shards.values()).most_common(1)
    for key, d in list(shards.items()):
        wrong = [f"row {i} column {k} is a {_kind(v)} ({v!r:.40}); expected a {want[k]}, as in most of the "
                 f"{len(shards)} shards of this sweep" for i, r in enumerate(d.rows, 1) for k, v in r.items()
                 if v is not None and _kind(v) != want[k]]
        if wrong or tuple(sorted(d.rows[0])) != columns[0][0]:
            bad.append((out / "shards" / f"{key}.json", (wrong or [
                f"columns {', '.join(sorted(d.rows[0]))}; expected {', '.join(columns[0][0])}, as in most of "
                f"the {len(shards)} shards of this sweep"])[0]))
    if bad:
        raise _refusal(out, sorted(bad))
    for path in stale if remove_stale else ():
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    return shards, failed


def pydantic_problem(exc: ValidationError, what: str) -> str:
    """The first problem of ``exc`` in the one wording (:func:`supercav.validation.one_line`), for
    ``what`` read back ("a shard"), bounded; bad JSON, which has no location, as pydantic says it."""
    issue = errors(exc)[0]
    if not issue.loc:
        return f"{issue.msg}; expected {what} in JSON"[:200]
    keys = keys_at(Outcome, issue.loc) if issue.extra or issue.missing else None
    return one_line(issue, ".".join(map(str, issue.loc)), keys)[:200]


def _real_dir(path: Path, out: Path) -> Path:
    """``path`` in ``out``, created if missing; SweepSpecError unless a real folder (lstat)."""
    with contextlib.suppress(FileExistsError):
        os.mkdir(path)
    if not stat.S_ISDIR(os.lstat(path).st_mode):
        raise SweepSpecError(f"--out {out}: {path} is a link or a file, not a folder")
    return path


def out_dir_problem(out: Path) -> str | None:
    """Why ``out`` cannot hold a sweep (not a writable folder, a subfolder not real), or None."""
    folder = Path(out)
    while not os.path.lexists(folder):
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        return f"--out {out}: {folder} is not a writable folder"
    for sub in ("shards", "failed"):
        if os.path.lexists(Path(out, sub)) and not stat.S_ISDIR(os.lstat(Path(out, sub)).st_mode):
            return f"--out {out}: {Path(out, sub)} is a link or a file, not a folder"
    return None


def default_out_dir(sweep: Sweep, root: Path | None = None) -> Path:
    """``reports/sweeps/NAME`` for a committed sweep run from its own file, else ``scratch/sweeps/NAME``."""
    from supercav.paths import repo_root
    from supercav.studies.sweep_report import SWEEPS

    root = repo_root() if root is None else Path(root)
    own = root / "data" / "sweeps" / f"{sweep.name}.toml"
    committed = sweep.name in SWEEPS and own.is_file() and Path(sweep.path).resolve() == own.resolve()
    return root / ("reports" if committed else "scratch") / "sweeps" / sweep.name


@dataclass
class SweepSummary:
    """What one run did; ``exit_code`` and ``text()`` for the command line."""

    name: str
    n_tasks: int
    n_reused: int = 0
    n_ran: int = 0
    n_failed: int = 0
    n_done: int = 0
    executor: str = ""
    seconds: float = 0.0
    failed: list[dict] = field(default_factory=list)
    task_seconds: list[float] = field(default_factory=list)
    interrupted: bool = False
    broken: str | None = None  # the pool or cluster failed: once, not per task
    write_error: str | None = None
    results: Path | None = None

    @property
    def exit_code(self) -> int:
        if self.write_error or (not self.interrupted and (self.n_failed or self.broken)):
            return EXIT_FAILED
        return EXIT_INTERRUPTED if self.interrupted else EXIT_OK

    def text(self) -> str:
        if self.write_error:
            return f"error: {self.write_error}"
        ts = sorted(t for t in self.task_seconds if math.isfinite(t)) or [math.nan]
        lines = [f"sweep {self.name}: {self.n_tasks} tasks, {self.n_reused} reused from shards, {self.n_ran} "
                 f"ran ({self.executor}), {self.n_failed} failed, {self.seconds:.1f} s"]
        lines += [f"  task wall time: mean {sum(ts) / len(ts):.3g} s, median {ts[len(ts) // 2]:.3g} s, "
                  f"max {ts[-1]:.3g} s"] * math.isfinite(ts[0])
        lines += [f"  FAILED {f['key'][:12]} {f['spec']}: {f['error'].splitlines()[0]}" for f in self.failed]
        lines += [f"  {self.broken}; the unfinished tasks are not recorded as failures; rerun to resume"
                  ] * bool(self.broken)
        if self.interrupted:
            lines.append("  interrupted: finished tasks are kept in shards; rerun to resume" if self.n_ran
                         else "  interrupted during start-up, before any task finished; rerun to resume")
        else:
            lines.append(f"  wrote {self.results}" if self.results else f"  results.csv not written "
                         f"({self.n_tasks - self.n_done} tasks missing or failed; the {self.n_done} finished "
                         "are in results_partial.csv); rerun to run the rest")
        return "\n".join(lines)


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def collect(sweep: Sweep, out: str | Path, summary: SweepSummary | None = None, started: str | None = None,
            found: tuple | None = None) -> SweepSummary:
    """Write ``results.csv`` (every task done) or ``results_partial.csv``, and ``manifest.json``."""
    import pandas as pd

    out = Path(out)
    with out_write_lock(out):
        shards, failed = found or scan(sweep, out)
        finished = [s for s in sweep.tasks if s.key in shards]
        summary = summary or SweepSummary(sweep.name, len(sweep.tasks), executor="--collect: none run",
                                          n_failed=len(failed), n_reused=len(finished))
        summary.n_done, complete = len(finished), len(finished) == len(sweep.tasks)
        path, stale = (out / "results.csv", out / "results_partial.csv")[::1 if complete else -1]
        with contextlib.suppress(FileNotFoundError):
            stale.unlink()
        if finished:  # the rows in the sweep's order, spec columns first
            table = pd.DataFrame.from_records([{"key": s.key[:12], **s.as_dict(), **row}
                                               for s in finished for row in shards[s.key].rows])
            write_text(path, table.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))
        summary.results = path if complete else None
        secs, sweep_file = [shards[s.key].seconds for s in finished], Path(sweep.path)
        manifest = {"sweep": sweep.name, "description": sweep.description,
                    "sweep_file": sweep_file.name if sweep_file.is_absolute() else sweep_file.as_posix(),
                    "sweep_file_sha256": sweep.file_sha256, "task": sweep.task,
                    "scenario_file": sweep.context.scenario_file, "vehicle_file": sweep.context.vehicle_file,
                    "inputs_fingerprint": sweep.context.fingerprint, "seed": sweep.seed,
                    "n_tasks": len(sweep.tasks), "n_done": len(finished), "complete": complete,
                    "failed": [{"key": s.key[:12], "error": failed[s.key].error.splitlines()[0]}
                               for s in sorted(sweep.tasks, key=lambda s: s.key) if s.key in failed],
                    "last_run": {"started_utc": started or _utc_now(), "finished_utc": _utc_now(),
                                 "executor": summary.executor, "ran": summary.n_ran,
                                 "reused": summary.n_reused, "wall_seconds": round(summary.seconds, 3),
                                 "interrupted": summary.interrupted,
                                 **({"broken": summary.broken} if summary.broken else {})},
                    "task_seconds": {"sum": round(sum(secs), 3), "mean": round(sum(secs) / len(secs), 4),
                                     "max": round(max(secs), 4), "n": len(secs)} if secs else None}
        write_text(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return summary


def _warm_up(task: str) -> None:
    """Import what ``task`` uses before the first task, so a task's time is its own."""
    for module in WARM_UP_MODULES.get(task, _MODEL_MODULES):
        __import__(module)
    WARM_UPS.append(task)


def _worker_init(task: str, parent: int) -> None:
    """A pool worker: Ctrl-C is the main process's; exit when the parent is gone; warm up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()
    _warm_up(task)


class _Serial(cf.Executor):
    """``--workers 0``: each task runs inside ``submit``, in this process."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut = cf.Future()
        fut.set_result(fn(*args, **kwargs))
        return fut


@contextlib.contextmanager
def _spawn_guard(pooled: bool):
    """Children started inside get one BLAS thread and SIGINT blocked (until they ignore it)."""
    if not pooled or threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    os.environ.update(dict.fromkeys(saved, "1"))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)


def pool_size(requested: int | None, n_todo: int, cpus: int | None = None) -> tuple[int, str | None]:
    """Workers of the pool, and a note when ``requested`` was capped (per CPU, by the tasks)."""
    cpus = cpus or os.cpu_count() or 1
    n = max(1, min(requested or cpus, MAX_WORKERS_PER_CPU * cpus, n_todo or 1))
    return n, (f"--workers {requested} capped to {n} (at most {MAX_WORKERS_PER_CPU} per CPU, {cpus} CPUs, "
               f"{n_todo} tasks to run)" if requested and n < requested else None)


class _Stop:
    """SIGINT, SIGTERM and SIGHUP counted (main thread only); KeyboardInterrupt once ``raise_at``."""

    def __init__(self, raise_at: int | None = None) -> None:
        self.count, self.raise_at, self._previous = 0, raise_at, {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                self._previous[signum] = signal.signal(signum, self._handle)

    def close(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if self.raise_at is not None and self.count >= self.raise_at:
            raise KeyboardInterrupt


def parse_scheduler_address(address: str) -> tuple[str, str, int]:
    """``(tcp://HOST:PORT, HOST, PORT)``, checked without the network (``HOST:PORT`` is tcp)."""
    expected = "expected tcp://HOST:PORT, e.g. tcp://10.0.0.1:8786"
    scheme, sep, rest = address.strip().partition("://")
    scheme, rest = (scheme, rest) if sep else ("tcp", scheme)
    host, sep, port = rest.rpartition(":")
    if scheme.lower() != "tcp":
        raise SweepSpecError(f"--scheduler {address}: scheme '{scheme}://' is not supported; {expected}")
    if not sep or not host.strip("[]") or "/" in host or (":" in host and host[0] + host[-1] != "[]"):
        raise SweepSpecError(f"--scheduler {address}: {expected}")
    if not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        raise SweepSpecError(f"--scheduler {address}: port {port!r} is not an integer in [1, 65535]; "
                             + expected)
    return f"tcp://{host}:{int(port)}", host.strip("[]"), int(port)


def connect_scheduler(address: str, timeout: float | None = None, worker_wait: float | None = None):
    """A ``distributed.Client`` on a scheduler with a worker, or SweepSpecError in bounded time: a TCP
    connection, then distributed's handshake and an ``identity`` request under one deadline each."""
    import socket

    import distributed
    from distributed.comm import connect

    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    worker_wait = WORKER_WAIT_S if worker_wait is None else worker_wait
    url, host, port = parse_scheduler_address(address)

    async def ask():
        comm = await connect(url, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        why = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else exc.strerror or exc
        raise SweepSpecError(f"scheduler {url} is unreachable ({why})") from None
    try:
        info = asyncio.run(asyncio.wait_for(ask(), timeout))
        why = None if isinstance(info, dict) and info.get("type") == "Scheduler" else \
            f"it answers as a {type(info).__name__}"
    except TimeoutError:
        why = f"no answer to distributed's handshake within {timeout:g} s; is it the scheduler's port?"
    except (Exception, asyncio.CancelledError) as exc:  # noqa: BLE001 - junk can raise anything
        why = (f"its answer is not distributed's protocol: {type(exc).__name__}: "
               f"{(str(exc).splitlines() or [''])[0][:100]}")
    if why:
        raise SweepSpecError(f"scheduler {url} does not answer as a Dask scheduler ({why})")
    if not info.get("n_workers"):
        say(f"waiting up to {worker_wait:g} s for a worker to join the scheduler at {url} (it has none)")
    try:
        client = distributed.Client(url, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:  # noqa: BLE001
        raise SweepSpecError(f"scheduler {url}: the client could not connect ({type(exc).__name__})") \
            from None
    try:  # its timeout 0 would mean none
        client.wait_for_workers(1, timeout=max(worker_wait, 1e-3))
    except TimeoutError:
        client.close(timeout=timeout)
        raise SweepSpecError(f"scheduler {url} has no workers (found 0 workers after waiting "
                             f"{worker_wait:g} s); start some with: dask worker {url} --nthreads 1") from None
    return client


class ClusterWatch:
    """The heartbeat of a Dask run: every ``every`` s a fresh connection to the scheduler and an
    ``identity`` request under ``timeout`` s; :meth:`lost` says why the cluster is lost (no answer
    :data:`MISSED_HEARTBEATS` times in a row, or no worker for ``worker_wait`` s), else None. The client's own calls would wait forever on
    a stopped scheduler or for a worker that never comes back (a killed worker without a nanny)."""

    def __init__(self, address: str, timeout: float | None = None, worker_wait: float = WORKER_WAIT_S,
                 every: float | None = None) -> None:
        self.url, self.worker_wait = address, worker_wait
        self.timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
        self.every = HEARTBEAT_S if every is None else every
        self._next, self._no_worker_since, self._missed = time.monotonic() + self.every, None, 0

    def _identity(self) -> dict:
        from distributed.comm import connect

        async def ask():
            comm = await connect(self.url, timeout=self.timeout)
            try:
                await comm.write({"op": "identity", "reply": True})
                return await comm.read()
            finally:
                comm.abort()

        return asyncio.run(asyncio.wait_for(ask(), self.timeout))

    def lost(self) -> str | None:
        now = time.monotonic()
        if now < self._next:
            return None
        try:
            info, self._missed = self._identity(), 0
        except (Exception, asyncio.CancelledError) as exc:  # noqa: BLE001 - a timeout, a refused or reset connection
            self._missed += 1
            why = f"no answer within {self.timeout:g} s" if isinstance(exc, TimeoutError) else type(exc).__name__
            if self._missed >= MISSED_HEARTBEATS:
                return (f"the cluster was lost: the scheduler {self.url} does not answer ({why}, "
                        f"{self._missed} times in a row: stopped or gone)")
            info = {"workers": True}  # not yet counted as lost
        self._next = time.monotonic() + self.every
        workers = info.get("workers") if isinstance(info, dict) else None
        if workers:
            self._no_worker_since = None
        elif self._no_worker_since is None:
            self._no_worker_since = now
        elif now - self._no_worker_since >= self.worker_wait:
            return (f"the cluster was lost: the scheduler {self.url} has had no worker for "
                    f"{now - self._no_worker_since:.0f} s (--worker-wait {self.worker_wait:g})")
        return None


def _run_loop(executor, in_flight: int, todo, context, record, stop: _Stop, grace: float,
              summary: SweepSummary, watch: ClusterWatch | None = None) -> None:
    """``execute_task`` for each spec, ``in_flight`` at most, until a signal; KeyboardInterrupt to stop.
    Nothing is cancelled, only no more submitted: a pool never meets a cancelled future. ``watch``: a
    Dask run's heartbeat; a lost cluster stops the loop (``summary.broken``)."""
    pooled, queue, running, deadline = isinstance(executor, cf.ProcessPoolExecutor), iter(todo), {}, None
    while True:
        if watch is not None and running and not stop.count and (lost := watch.lost()):
            summary.broken = lost
            raise KeyboardInterrupt
        while not stop.count and len(running) < in_flight and (spec := next(queue, None)) is not None:
            with _spawn_guard(pooled):  # a pool spawns its workers inside submit
                stop.raise_at = 1 if isinstance(executor, _Serial) else None  # serially: stop at once
                running[executor.submit(execute_task, spec, context)] = spec
                stop.raise_at = None
        if not running:
            return
        for fut in cf.wait(running, timeout=0.2, return_when=cf.FIRST_COMPLETED)[0]:
            spec = running.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:  # noqa: BLE001 - the executor's (a task's error is in its outcome)
                if type(exc).__name__ != "KilledWorker":  # Dask: this task killed workers, its failure
                    summary.broken = None if stop.count else (f"the {'process pool' if pooled else 'cluster'}"
                                                              f" broke ({type(exc).__name__}: a worker died)")
                    raise KeyboardInterrupt from None
                outcome = {"key": spec.key, "spec": spec.as_dict(), "status": "failed", "rows": [],
                           "pid": None, "error": f"{type(exc).__name__}: {exc} (worker lost)",
                           "seconds": math.nan}
            record(outcome)
        if stop.count and not summary.n_ran:  # during start-up (nothing finished yet): stop at once
            raise KeyboardInterrupt
        if stop.count and deadline is None and running:
            deadline = time.monotonic() + grace
            say(f"\ninterrupted: no more tasks start; waiting up to {grace:g} s for the {len(running)} "
                "running task(s) (interrupt again to stop them now)")
        if running and stop.count and (stop.count >= 2 or time.monotonic() > deadline):
            raise KeyboardInterrupt


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int | None = None, client=None, quiet: bool = False,
              interrupt_grace: float | None = None, worker_wait: float | None = None) -> SweepSummary:
    """Run the missing tasks of a sweep, then write the tables and the manifest.

    ``workers``: 0 serially in this process, N a process pool (default one per CPU, capped);
    ``client``: a ``distributed.Client`` (:func:`connect_scheduler`) instead of a pool, watched by a
    :class:`ClusterWatch` (``worker_wait``: s without a worker before the cluster counts as lost);
    ``interrupt_grace``: seconds the running tasks get after a first signal."""
    from tqdm import tqdm

    out, grace = Path(out_dir), INTERRUPT_GRACE_S if interrupt_grace is None else interrupt_grace
    started, t0 = _utc_now(), time.perf_counter()
    with out_write_lock(out):
        if out_dir_problem(out):
            raise SweepSpecError(out_dir_problem(out))
        shards, failed = found = scan(sweep, out)  # a bad file refused before anything is written
        out.mkdir(parents=True, exist_ok=True)
        _real_dir(out / "shards", out), _real_dir(out / "failed", out)
    todo = [s for s in sweep.tasks if s.key not in shards]
    summary = SweepSummary(sweep.name, len(sweep.tasks), len(sweep.tasks) - len(todo))
    executor, finished, tty, watch = None, False, sys.stderr.isatty() and not quiet, None
    bar = tqdm(total=len(todo), desc=f"sweep {sweep.name}", unit="task", file=sys.stderr, disable=not tty)

    def record(outcome: dict) -> None:
        """Write a shard (its failure record removed) or a failure record; count it. Rows that a
        later run would reject (:func:`rows_problem`) make a failure: a written shard is always valid."""
        if outcome["status"] == "ok" and (problem := rows_problem(outcome["rows"], sweep.task)):
            outcome = {**outcome, "status": "failed", "rows": [],
                       "error": f"ValueError: the task returned rows the sweep cannot keep: {problem}"}
        ok, name = outcome["status"] == "ok", f"{outcome['key']}.json"
        try:
            with out_write_lock(out):
                write_text(out / ("shards" if ok else "failed") / name,
                              json.dumps(outcome, indent=1) + "\n")
                with contextlib.suppress(FileNotFoundError):
                    ok and (out / "failed" / name).unlink()
        except OSError as exc:
            summary.write_error = (f"cannot write {exc.filename or out} ({exc.strerror or exc}); the "
                                   f"finished tasks are kept in {out / 'shards'}; free some space and "
                                   "rerun to resume")
            raise KeyboardInterrupt from None
        summary.n_ran += 1
        summary.task_seconds.append(outcome["seconds"])
        (shards if ok else failed)[outcome["key"]] = Outcome.model_construct(**outcome)
        failed.pop(outcome["key"], None) if ok else summary.failed.append(outcome)
        summary.n_failed = len(summary.failed)
        bar.update(1)
        if not (quiet or tty) and (summary.n_ran == len(todo) or not summary.n_ran % max(1, len(todo) // 10)):
            say(f"sweep {sweep.name}: {summary.n_ran}/{len(todo)} tasks")  # each line once, not a bar

    with contextlib.closing(_Stop()) as stop:
        try:
            if todo:
                stop.raise_at = 1  # a signal while the executor starts stops at once
                if client is not None:
                    client.run(_warm_up, sweep.task)  # on every worker before its first task
                    info = client.scheduler_info()["workers"]
                    in_flight = max(1, sum(w["nthreads"] for w in info.values()))
                    executor, summary.executor = client.get_executor(pure=False), \
                        f"dask {client.scheduler.address}, {len(info)} worker{'s' * (len(info) != 1)}"
                    watch = ClusterWatch(client.scheduler.address, worker_wait=WORKER_WAIT_S if worker_wait
                                         is None else worker_wait)
                elif workers == 0:
                    _warm_up(sweep.task)
                    executor, in_flight, summary.executor = _Serial(), 1, "serial"
                else:  # its workers are spawned inside submit (_spawn_guard)
                    in_flight, note = pool_size(workers, len(todo))
                    note and say(f"note: {note}")
                    executor = cf.ProcessPoolExecutor(in_flight, multiprocessing.get_context("spawn"),
                                                      _worker_init, (sweep.task, os.getpid()))
                    summary.executor = f"process pool of {in_flight}"
                stop.raise_at = None
                _run_loop(executor, in_flight, todo, sweep.context, record, stop, grace, summary, watch)
            finished = True
        except KeyboardInterrupt:
            pass
        finally:
            bar.close()
            if executor is not None and not finished and isinstance(executor, cf.ProcessPoolExecutor):
                for proc in list((executor._processes or {}).values()):  # stop now: the tasks are lost
                    with contextlib.suppress(Exception):
                        proc.kill()
            if watch is not None and summary.broken:  # a lost cluster: cancelling would wait on it forever
                executor._shutdown = True
            elif executor is not None:  # a pool waits for its killed workers, Dask cancels its tasks
                executor.shutdown(wait=finished or isinstance(executor, cf.ProcessPoolExecutor))
        summary.seconds, summary.interrupted = time.perf_counter() - t0, stop.count > 0
        stop.raise_at = 2 if stop.count else None  # one more signal stops the bookkeeping (atomic files)
        try:
            collect(sweep, out, summary, started, found)
        except KeyboardInterrupt:
            pass
        except (OSError, SweepSpecError) as exc:  # a full disk; a link planted at shards/ meanwhile
            why = f"{exc.filename or out} ({exc.strerror or exc})" if isinstance(exc, OSError) else exc
            summary.write_error = summary.write_error or f"cannot write {why}"
        summary.interrupted = stop.count > 0
    return summary


def main(argv: Sequence[str] | None = None, prog: str = "python -m supercav sweep") -> int:
    """``python -m supercav sweep``; returns the exit code (every refusal comes before any write)."""
    p = argparse.ArgumentParser(prog=prog, description="Run a parameter sweep (resumable).",
                                epilog="Exit codes: 0 done, 1 tasks failed, the pool broke or a write failed "
                                "(a rerun resumes), 2 bad input, 130 interrupted.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file, e.g. data/sweeps/smoke.toml")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="process pool of N (default one per CPU; at "
                       f"most {MAX_WORKERS_PER_CPU} per CPU, one per task); 0: serially in this process")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--worker-wait", type=float, default=WORKER_WAIT_S, metavar="SECONDS",
                   help=f"with --scheduler: how long to wait for a first worker, and for one to return when the "
                   f"cluster has none left mid-run (default {WORKER_WAIT_S:g})")
    p.add_argument("--out", metavar="DIR", help="output folder (default reports/sweeps/NAME for the "
                   "committed sweeps, scratch/sweeps/NAME otherwise)")
    p.add_argument("--allow-long", action="store_true", help="run even if estimated above 24 h in all or "
                   "30 min per task")
    p.add_argument("--quiet", action="store_true", help="no progress, no estimate, no summary on success")
    p.add_argument("--collect", action="store_true", help="run nothing: write the tables and the manifest")
    args, client = p.parse_args(argv), None
    if (args.workers or 0) < 0 or not 0 <= args.worker_wait <= 600:
        p.error("expected --workers >= 0 and --worker-wait in [0, 600] s")
    stop = _Stop(raise_at=1)  # a signal before the run: one line, exit 130
    try:
        if args.scheduler is not None:
            parse_scheduler_address(args.scheduler)  # no network: a typo is refused at once
        sweep = load_sweep(args.sweep_file)
        out = default_out_dir(sweep) if args.out is None else Path(args.out).expanduser()
        if out_dir_problem(out) or (args.collect and not (out / "shards").is_dir()):
            raise SweepSpecError(out_dir_problem(out) or f"--out {out}: no shards to collect")
        if (out / "shards").is_dir() or (out / "failed").is_dir():
            scan(sweep, out, remove_stale=False)  # a bad shard: one line before the estimate or a connection
        if args.collect:
            print(collect(sweep, out).text())
            return EXIT_OK
        text, too_long = estimate(sweep)
        if too_long and not args.allow_long:
            raise SweepSpecError(f"{sweep.path}: {too_long}: {text}; pass --allow-long to run it anyway, or "
                                 "use fewer tasks, trials or samples")
        client = connect_scheduler(args.scheduler, worker_wait=args.worker_wait) if args.scheduler else None
        if not args.quiet:
            n = len(client.scheduler_info()["workers"]) if client else \
                0 if args.workers == 0 else pool_size(args.workers, len(sweep.tasks))[0]
            say(f"estimate: {estimate(sweep, n)[0]}" + (" (--allow-long)" if too_long else ""))
        summary = run_sweep(sweep, out, workers=args.workers, client=client, quiet=args.quiet,
                            worker_wait=args.worker_wait)
    except SweepSpecError as exc:
        say(f"error: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:  # a write of --collect failed (a full disk)
        say(f"error: cannot write {exc.filename or ''} ({exc.strerror or exc}); rerun to resume")
        return EXIT_FAILED
    except KeyboardInterrupt:
        say("error: interrupted during start-up, before any task ran; nothing is half-written")
        return EXIT_INTERRUPTED
    finally:
        stop.close()
        with contextlib.suppress(Exception):
            client is not None and client.close(timeout=SCHEDULER_TIMEOUT_S)
    if summary.exit_code != EXIT_OK or not args.quiet:
        print(summary.text(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code
