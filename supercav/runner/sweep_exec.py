"""The sweep's one executor loop (:func:`run`), its executors and the Dask handshake.

At most one task per worker is in flight, so a first Ctrl-C / SIGTERM / SIGHUP only stops
submitting: the running tasks get ``INTERRUPT_GRACE_S`` s (each finished one is a shard), a
second signal or the end of the grace stops the workers at once; then the tables and the
manifest are written and the exit is 130. Pool workers are spawned with SIGINT blocked, then
ignore it, and exit when their parent dies (a watcher thread). A dead worker is one broken pool,
not a failure per task; a failed write (ENOSPC) stops the run, one line, exit 1.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import signal
import sys
import threading
import time
from pathlib import Path

from supercav.runner import sweep as sw

SCHEDULER_TIMEOUT_S = 5.0  # each exchange with a Dask scheduler
WORKER_WAIT_S = 30.0  # for a first worker on a scheduler that has none
INTERRUPT_GRACE_S = 10.0  # for the running tasks after a first signal
MAX_WORKERS_PER_CPU = 2  # the tasks are CPU-bound: more only costs memory
WARM_UP_MODULES = {"selftest": ()}  # default: the model's
_MODEL_MODULES = ("supercav.studies.experiments", "supercav.ilc.algorithms", "supercav.vehicle.scenario",
                  "supercav.studies.section3", "supercav.studies.uncertainty")
_PROCESS_STATE = {"warm_ups": 0, "tasks": 0}  # read by the tests through client.run


def _warm_up(task: str) -> None:
    """Import what ``task`` uses before the first task, so a task's time is its own."""
    import importlib

    for module in WARM_UP_MODULES.get(task, _MODEL_MODULES):
        importlib.import_module(module)
    _PROCESS_STATE["warm_ups"] += 1


def _counted(spec, context) -> dict:
    _PROCESS_STATE["tasks"] += 1
    return sw.execute_task(spec, context)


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
    """Runs each task in ``submit``, in this process (``--workers 0``)."""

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
    """Workers of the pool and a note when ``requested`` was capped (per CPU, by the tasks).

    >>> pool_size(64, 1000, cpus=2)
    (4, '--workers 64 capped to 4 (at most 2 per CPU, 2 CPUs, 1000 tasks to run)')
    """
    cpus = cpus or os.cpu_count() or 1
    n = max(1, min(requested or cpus, MAX_WORKERS_PER_CPU * cpus, n_todo or 1))
    capped = requested and n < requested
    return n, (f"--workers {requested} capped to {n} (at most {MAX_WORKERS_PER_CPU} per CPU, {cpus} "
               f"CPUs, {n_todo} tasks to run)" if capped else None)


def n_workers(client, workers: int | None, n_tasks: int) -> int:
    """The workers a run will use (for the estimate)."""
    if client is not None:
        return len(client.scheduler_info()["workers"])
    return 0 if workers == 0 else pool_size(workers, n_tasks)[0]


class _Stop:
    """SIGINT, SIGTERM and SIGHUP counted (main thread); raising at ``raise_at`` (serial runs)."""

    def __init__(self) -> None:
        self.count, self.raise_at, self._previous = 0, None, {}

    def __enter__(self) -> "_Stop":
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if self.raise_at is not None and self.count >= self.raise_at:
            raise KeyboardInterrupt


def parse_scheduler_address(address: str) -> tuple[str, str, int]:
    """``(tcp://HOST:PORT, HOST, PORT)``, checked without the network (``HOST:PORT`` is tcp).

    >>> parse_scheduler_address("127.0.0.1:8786")
    ('tcp://127.0.0.1:8786', '127.0.0.1', 8786)
    """
    expected = "expected tcp://HOST:PORT, e.g. tcp://10.0.0.1:8786"
    scheme, sep, rest = address.strip().partition("://")
    scheme, rest = (scheme, rest) if sep else ("tcp", scheme)
    host, sep, port = rest.rpartition(":")
    if scheme.lower() != "tcp":
        raise sw.SchedulerError(f"--scheduler {address}: scheme '{scheme}://' is not supported; {expected}")
    if not sep or not host.strip("[]") or "/" in host or (":" in host and host[0] + host[-1] != "[]"):
        raise sw.SchedulerError(f"--scheduler {address}: {expected}")
    if not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        raise sw.SchedulerError(f"--scheduler {address}: port {port!r} is not an integer in [1, 65535]; {expected}")
    return f"tcp://{host}:{int(port)}", host.strip("[]"), int(port)


def scheduler_identity(address: str, timeout: float) -> dict:
    """The scheduler's ``identity``: a TCP connection, distributed's handshake and the request
    under one deadline, so a silent listener, an HTTP server or junk is one line, in time."""
    import asyncio
    import socket

    url, host, port = parse_scheduler_address(address)
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        why = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else exc.strerror or exc
        raise sw.SchedulerError(f"scheduler {url} is unreachable ({why})") from None

    async def identity():
        from distributed.comm import connect

        comm = await connect(url, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    prefix = f"scheduler {url} does not answer as a Dask scheduler"
    try:
        info = asyncio.run(asyncio.wait_for(identity(), timeout))
    except (TimeoutError, asyncio.TimeoutError):
        raise sw.SchedulerError(f"{prefix} (no answer to distributed's handshake within {timeout:g} s; "
                                "is it the scheduler's port?)") from None
    except (Exception, asyncio.CancelledError) as exc:  # noqa: BLE001 - junk can raise anything
        raise sw.SchedulerError(f"{prefix} (its answer is not distributed's protocol: {type(exc).__name__}: "
                                f"{(str(exc).splitlines() or [''])[0][:100]})") from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise sw.SchedulerError(f"{prefix} (it answers as {str(type(info).__name__)[:40]})")
    return info


def connect_scheduler(address: str, timeout: float | None = None, worker_wait: float | None = None):
    """A ``distributed.Client`` on a scheduler with a worker; ``SchedulerError`` within about
    ``timeout + worker_wait`` s otherwise (saying that it waits)."""
    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    worker_wait = WORKER_WAIT_S if worker_wait is None else worker_wait
    url = parse_scheduler_address(address)[0]
    info, deadline = scheduler_identity(url, timeout), time.monotonic() + worker_wait
    if info.get("n_workers", 0) < 1:
        sw._stderr(f"waiting up to {worker_wait:g} s for a worker to join the scheduler at {url} (it has none)")
    while info.get("n_workers", 0) < 1:
        if time.monotonic() >= deadline:
            raise sw.SchedulerError(f"scheduler {url} has no workers (found 0 workers, {info.get('total_threads', 0)} "
                                    f"threads after waiting {worker_wait:g} s); start some with: dask worker {url}")
        time.sleep(0.5)
        info = scheduler_identity(url, timeout)
    import distributed

    try:
        return distributed.Client(url, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:  # noqa: BLE001
        raise sw.SchedulerError(f"scheduler {url}: the client could not connect ({type(exc).__name__})") from None


class _Progress:
    """A tqdm bar on a terminal; otherwise one line per tenth of the tasks, each printed once."""

    def __init__(self, total: int, name: str, quiet: bool) -> None:
        self.total, self.name, self.done, self.quiet = total, name, 0, quiet or not total
        self.bar = None
        if not self.quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=f"sweep {name}", unit="task", file=sys.stderr, dynamic_ncols=True)

    def update(self) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        elif not self.quiet and (self.done == self.total or self.done % max(1, self.total // 10) == 0):
            sw._stderr(f"sweep {self.name}: {self.done}/{self.total} tasks")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _executor(sweep, todo, workers, client, summary):
    """The executor, how many tasks it runs at once, and whether it is a process pool."""
    if client is not None:
        client.run(_warm_up, sweep.task)  # every worker, before its first task
        threads = sum(w["nthreads"] for w in client.scheduler_info()["workers"].values())
        summary.executor = f"dask {client.scheduler.address}, {len(client.scheduler_info()['workers'])} workers"
        return client.get_executor(pure=False), max(1, threads), False
    if workers == 0:
        summary.executor = "serial"
        _warm_up(sweep.task)
        return _Serial(), 1, False
    import multiprocessing

    n, note = pool_size(workers, len(todo))
    if note:
        sw._stderr(f"note: {note}")
    summary.executor = f"process pool of {n}"
    return cf.ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
                                  initargs=(sweep.task, os.getpid())), n, True


def _loop(executor, in_flight, pooled, todo, context, record, stop: _Stop, grace: float, summary) -> None:
    """Submit while no signal came, at most ``in_flight`` at once; record outcomes as they come."""
    queue, running, deadline = iter(todo), {}, None
    while True:
        while not stop.count and len(running) < in_flight and (spec := next(queue, None)) is not None:
            with _spawn_guard(pooled):
                stop.raise_at = 1 if isinstance(executor, _Serial) else None  # serially: stop at once
                running[executor.submit(_counted, spec, context)] = spec
                stop.raise_at = None
        if not running:
            return
        done, _ = cf.wait(running, timeout=0.2, return_when=cf.FIRST_COMPLETED)
        for fut in done:
            spec = running.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:  # noqa: BLE001 - the executor's, not the task's (it never raises)
                if type(exc).__name__ != "KilledWorker":  # Dask: this task killed its workers
                    summary.broken = None if stop.count else (
                        f"the {'process pool' if pooled else 'cluster'} broke ({type(exc).__name__}: a worker died)")
                    raise KeyboardInterrupt from None
                outcome = {"key": spec.key, "spec": spec.as_dict(), "status": "failed", "rows": [], "pid": None,
                           "error": f"{type(exc).__name__}: {exc} (worker lost)", "seconds": float("nan")}
            record(outcome)
        if stop.count and deadline is None and running:
            deadline = time.monotonic() + grace
            sw._stderr(f"\ninterrupted: no more tasks start; waiting up to {grace:g} s for the {len(running)} "
                       "running task(s) (interrupt again to stop them now)")
        if running and stop.count and (stop.count >= 2 or time.monotonic() > deadline):
            raise KeyboardInterrupt


def _stop_now(executor, pooled: bool) -> None:
    """Stop the workers at once (running tasks are lost; nothing was cancelled, so the pool's
    manager marks the lost futures broken without an InvalidStateError)."""
    if pooled:
        for proc in list((getattr(executor, "_processes", None) or {}).values()):
            with contextlib.suppress(Exception):
                proc.kill()
    executor.shutdown(wait=pooled)


def run(sweep, out: Path, workers, scheduler, client, quiet, interrupt_grace) -> "sw.SweepSummary":
    """:func:`supercav.runner.sweep.run_sweep`."""
    grace = INTERRUPT_GRACE_S if interrupt_grace is None else interrupt_grace
    started, t0 = sw._utc_now(), time.perf_counter()
    own = connect_scheduler(scheduler) if scheduler is not None and client is None else None
    client = client or own
    try:
        with sw.out_write_lock(out):
            problem = sw.out_dir_problem(out)
            if problem:
                raise sw.OutDirError(problem)
            out.mkdir(parents=True, exist_ok=True)
            sw._real_dir(out / "shards", out), sw._real_dir(out / "failed", out)
            found = sw.scan(sweep, out)
    except BaseException:
        if own is not None:
            own.close()
        raise
    todo = [s for s in sweep.tasks if s.key not in found.shards]
    summary = sw.SweepSummary(sweep.name, len(sweep.tasks), n_reused=len(sweep.tasks) - len(todo),
                              rejected=found.rejected)
    progress, executor, pooled, finished = None, None, False, False

    def record(outcome: dict) -> None:
        try:
            sw.write_outcome(out, outcome)
        except OSError as exc:
            summary.write_error = (f"cannot write {exc.filename or out} ({exc.strerror or exc}); the finished "
                                   f"tasks are kept in {out / 'shards'}; free some space and rerun to resume")
            raise KeyboardInterrupt from None
        summary.n_ran += 1
        summary.task_seconds.append(outcome["seconds"])
        into = found.shards if outcome["status"] == "ok" else found.failed
        into[outcome["key"]] = sw.Outcome.model_construct(**outcome)
        if outcome["status"] == "ok":
            found.failed.pop(outcome["key"], None)
        else:
            summary.n_failed += 1
            summary.failed.append(outcome)
        progress.update()

    with _Stop() as stop:
        try:
            if todo:
                stop.raise_at = 1  # during start-up a signal stops at once
                with _spawn_guard(workers != 0 and client is None):
                    executor, in_flight, pooled = _executor(sweep, todo, workers, client, summary)
                stop.raise_at = None
                progress = _Progress(len(todo), sweep.name, quiet)
                _loop(executor, in_flight, pooled, todo, sweep.context, record, stop, grace, summary)
            finished = True
        except KeyboardInterrupt:
            summary.interrupted = stop.count > 0
            summary.in_start_up = summary.interrupted and summary.n_ran == 0
        finally:
            if progress is not None:
                progress.close()
            if executor is not None:
                (executor.shutdown(wait=True) if finished else _stop_now(executor, pooled))
            if own is not None:
                with contextlib.suppress(Exception):
                    own.close(timeout=SCHEDULER_TIMEOUT_S)
        summary.seconds = time.perf_counter() - t0
        stop.raise_at = 2 if stop.count else None  # one more signal during the bookkeeping stops it
        try:
            sw.collect(sweep, out, summary, started, found)
        except KeyboardInterrupt:
            summary.interrupted = True
        except OSError as exc:
            summary.write_error = summary.write_error or f"cannot write {exc.filename or out} ({exc.strerror})"
        summary.interrupted = summary.interrupted or stop.count > 0
    return summary
