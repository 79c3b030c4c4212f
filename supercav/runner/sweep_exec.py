"""The sweeps' executors and their one loop (:mod:`supercav.runner.sweep` uses them).

In-process (``--workers 0``), a ``ProcessPoolExecutor`` of spawned workers, or a Dask cluster's
``Client.get_executor()`` after a bounded handshake. At most one task per worker is in flight,
so a first signal only stops submitting (nothing is ever cancelled: no InvalidStateError when a
pool is stopped). Pool workers start with SIGINT blocked, then ignore it, and exit when their
parent process is gone.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import os
import signal
import sys
import threading
import time

__all__ = ["SchedulerError", "connect_scheduler", "parse_scheduler_address", "pool_size", "make_executor",
           "run_loop", "stop_now"]

SCHEDULER_TIMEOUT_S = 5.0  # each exchange with a Dask scheduler
WORKER_WAIT_S = 30.0  # for a first worker on a scheduler that has none
INTERRUPT_GRACE_S = 10.0  # for the running tasks after a first signal
MAX_WORKERS_PER_CPU = 2  # the tasks are CPU-bound: more only costs memory
WARM_UP_MODULES = {"selftest": ()}  # default: the model's
_MODEL_MODULES = ("supercav.studies.experiments", "supercav.ilc.algorithms", "supercav.vehicle.scenario",
                  "supercav.studies.section3", "supercav.studies.uncertainty")
WARM_UPS = []  # one entry per warm-up of this process (the tests read it on Dask workers)


class SchedulerError(RuntimeError):
    """A Dask scheduler address is malformed, unreachable or has no workers; names it."""


def say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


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
    """SIGINT, SIGTERM and SIGHUP counted (main thread only); raising once ``raise_at`` is reached."""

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
    """``(tcp://HOST:PORT, HOST, PORT)``, checked without the network (``HOST:PORT`` is tcp)."""
    expected = "expected tcp://HOST:PORT, e.g. tcp://10.0.0.1:8786"
    scheme, sep, rest = address.strip().partition("://")
    scheme, rest = (scheme, rest) if sep else ("tcp", scheme)
    host, sep, port = rest.rpartition(":")
    if scheme.lower() != "tcp":
        raise SchedulerError(f"--scheduler {address}: scheme '{scheme}://' is not supported; {expected}")
    if not sep or not host.strip("[]") or "/" in host or (":" in host and host[0] + host[-1] != "[]"):
        raise SchedulerError(f"--scheduler {address}: {expected}")
    if not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        raise SchedulerError(f"--scheduler {address}: port {port!r} is not an integer in [1, 65535]; {expected}")
    return f"tcp://{host}:{int(port)}", host.strip("[]"), int(port)


def _identity(url: str, host: str, port: int, timeout: float) -> dict:
    """The scheduler's ``identity``: a TCP connection, then distributed's handshake and the
    request under one deadline (a silent listener, an HTTP server or junk cannot hang us)."""
    import asyncio
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        why = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else exc.strerror or exc
        raise SchedulerError(f"scheduler {url} is unreachable ({why})") from None

    async def ask():
        from distributed.comm import connect

        comm = await connect(url, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    prefix = f"scheduler {url} does not answer as a Dask scheduler"
    try:
        info = asyncio.run(asyncio.wait_for(ask(), timeout))
    except (TimeoutError, asyncio.TimeoutError):
        raise SchedulerError(f"{prefix} (no answer to distributed's handshake within {timeout:g} s; is it "
                             "the scheduler's port?)") from None
    except (Exception, asyncio.CancelledError) as exc:  # noqa: BLE001 - junk can raise anything
        raise SchedulerError(f"{prefix} (its answer is not distributed's protocol: {type(exc).__name__}: "
                             f"{(str(exc).splitlines() or [''])[0][:100]})") from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise SchedulerError(f"{prefix} (it answers as a {type(info).__name__})")
    return info


def connect_scheduler(address: str, timeout: float | None = None, worker_wait: float | None = None):
    """A ``distributed.Client`` on a scheduler that has a worker, or SchedulerError within about
    ``timeout + worker_wait`` s (saying that it waits)."""
    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    worker_wait = WORKER_WAIT_S if worker_wait is None else worker_wait
    parsed = parse_scheduler_address(address)
    url, info, deadline = parsed[0], _identity(*parsed, timeout), time.monotonic() + worker_wait
    if info.get("n_workers", 0) < 1:
        say(f"waiting up to {worker_wait:g} s for a worker to join the scheduler at {url} (it has none)")
    while info.get("n_workers", 0) < 1:
        if time.monotonic() >= deadline:
            raise SchedulerError(f"scheduler {url} has no workers (found 0 workers after waiting {worker_wait:g} "
                                 f"s); start some with: dask worker {url} --nthreads 1")
        time.sleep(0.5)
        info = _identity(*parsed, timeout)
    import distributed

    try:
        return distributed.Client(url, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:  # noqa: BLE001
        raise SchedulerError(f"scheduler {url}: the client could not connect ({type(exc).__name__})") from None


def make_executor(task: str, n_todo: int, workers: int | None, client):
    """The executor (its workers warmed up for ``task``), its label, the tasks it runs at once,
    whether it is a process pool."""
    if client is not None:
        client.run(_warm_up, task)  # on every worker before its first task
        info = client.scheduler_info()["workers"]
        return (client.get_executor(pure=False), f"dask {client.scheduler.address}, {len(info)} "
                f"worker{'s' * (len(info) != 1)}", max(1, sum(w["nthreads"] for w in info.values())), False)
    if workers == 0:
        _warm_up(task)
        return _Serial(), "serial", 1, False
    import multiprocessing

    n, note = pool_size(workers, n_todo)
    if note:
        say(f"note: {note}")
    return cf.ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
                                  initargs=(task, os.getpid())), f"process pool of {n}", n, True


def run_loop(executor, in_flight: int, pooled: bool, todo, fn, context, record, stop: _Stop, grace: float,
             summary) -> None:
    """``fn(spec, context)`` for each spec while no signal came, ``in_flight`` at most; ``record`` each
    outcome as it comes (``summary``: ``n_ran`` read, ``broken`` set). KeyboardInterrupt to stop.

    Nothing is ever cancelled: after a first signal nothing more is submitted, so a pool's
    manager never meets a cancelled future when the workers are stopped (InvalidStateError)."""
    queue, running, deadline = iter(todo), {}, None
    while True:
        while not stop.count and len(running) < in_flight and (spec := next(queue, None)) is not None:
            with _spawn_guard(pooled):  # a pool spawns its workers inside submit
                stop.raise_at = 1 if isinstance(executor, _Serial) else None  # serially: stop at once
                running[executor.submit(fn, spec, context)] = spec
                stop.raise_at = None
        if not running:
            return
        for fut in cf.wait(running, timeout=0.2, return_when=cf.FIRST_COMPLETED)[0]:
            spec = running.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:  # noqa: BLE001 - the executor's (a task's error is in its outcome)
                if type(exc).__name__ != "KilledWorker":  # Dask: this task killed workers, its failure
                    summary.broken = None if stop.count else f"the {'process pool' if pooled else 'cluster'} " \
                                                             f"broke ({type(exc).__name__}: a worker died)"
                    raise KeyboardInterrupt from None
                outcome = {"key": spec.key, "spec": spec.as_dict(), "status": "failed", "rows": [], "pid": None,
                           "error": f"{type(exc).__name__}: {exc} (worker lost)", "seconds": math.nan}
            record(outcome)
        if stop.count and not summary.n_ran:  # during start-up (nothing finished yet): stop at once
            raise KeyboardInterrupt
        if stop.count and deadline is None and running:
            deadline = time.monotonic() + grace
            say(f"\ninterrupted: no more tasks start; waiting up to {grace:g} s for the {len(running)} running "
                "task(s) (interrupt again to stop them now)")
        if running and stop.count and (stop.count >= 2 or time.monotonic() > deadline):
            raise KeyboardInterrupt


def stop_now(executor, pooled: bool) -> None:
    """Stop the workers at once: a pool's are killed (their tasks are lost), Dask's tasks cancelled."""
    for proc in list((getattr(executor, "_processes", None) or {}).values()) if pooled else ():
        with contextlib.suppress(Exception):
            proc.kill()
    executor.shutdown(wait=pooled)
