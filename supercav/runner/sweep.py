"""Parameter sweeps: ``python -m supercav sweep SWEEP.toml [--workers N | --scheduler ADDRESS]``.

One loop submits the tasks (:mod:`supercav.runner.sweep_store`) to a ``concurrent.futures``
executor: in-process (``--workers 0``), a ``ProcessPoolExecutor`` (default) or a Dask cluster's
``Client.get_executor()``; one task per worker is in flight. Bad input is one line, exit 2,
before anything is written (the scheduler too: a bounded handshake). A first Ctrl-C / SIGTERM /
SIGHUP stops submitting and gives the running tasks ``INTERRUPT_GRACE_S`` s; a second stops the
workers at once; the tables and manifest are then written, exit 130. Pool workers start with
SIGINT blocked, then ignore it, and exit when their parent dies. A dead worker is one broken
pool, not a failure per task; a failed write (ENOSPC) is one line, exit 1. A rerun resumes.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

from supercav.runner import sweep_store as st
from supercav.runner.sweep_store import (EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, OutDirError,
                                         SchedulerError, SweepSpecError, SweepSummary, collect, default_out_dir,
                                         estimate, load_sweep, out_dir_problem)

__all__ = ["load_sweep", "run_sweep", "collect", "connect_scheduler", "parse_scheduler_address", "pool_size", "main"]

SCHEDULER_TIMEOUT_S = 5.0  # each exchange with a Dask scheduler
WORKER_WAIT_S = 30.0  # for a first worker on a scheduler that has none
INTERRUPT_GRACE_S = 10.0  # for the running tasks after a first signal
MAX_WORKERS_PER_CPU = 2  # the tasks are CPU-bound: more only costs memory
WARM_UP_MODULES = {"selftest": ()}  # default: the model's
_MODEL_MODULES = ("supercav.studies.experiments", "supercav.ilc.algorithms", "supercav.vehicle.scenario",
                  "supercav.studies.section3", "supercav.studies.uncertainty")
WARM_UPS = []  # one entry per warm-up of this process (the tests read it on Dask workers)


def say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _warm_up(task: str) -> None:
    """Import what ``task`` uses before the first task, so a task's time is its own."""
    import importlib

    for module in WARM_UP_MODULES.get(task, _MODEL_MODULES):
        importlib.import_module(module)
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
    """Workers of the pool, and a note when ``requested`` was capped (per CPU, by the tasks).

    >>> pool_size(64, 1000, cpus=2)
    (4, '--workers 64 capped to 4 (at most 2 per CPU, 2 CPUs, 1000 tasks to run)')
    """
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
    """``(tcp://HOST:PORT, HOST, PORT)``, checked without the network (``HOST:PORT`` is tcp).

    >>> parse_scheduler_address("127.0.0.1:8786")
    ('tcp://127.0.0.1:8786', '127.0.0.1', 8786)
    """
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


def _executor(sweep, n_todo: int, workers: int | None, client, summary: SweepSummary):
    """The executor, the tasks it runs at once, whether it is a process pool (warmed up)."""
    if client is not None:
        client.run(_warm_up, sweep.task)  # on every worker before its first task
        info = client.scheduler_info()["workers"]
        summary.executor = f"dask {client.scheduler.address}, {len(info)} worker{'s' * (len(info) != 1)}"
        return client.get_executor(pure=False), max(1, sum(w["nthreads"] for w in info.values())), False
    if workers == 0:
        summary.executor = "serial"
        _warm_up(sweep.task)
        return _Serial(), 1, False
    import multiprocessing

    n, note = pool_size(workers, n_todo)
    if note:
        say(f"note: {note}")
    summary.executor = f"process pool of {n}"
    return cf.ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
                                  initargs=(sweep.task, os.getpid())), n, True


def _loop(executor, in_flight: int, pooled: bool, todo, sweep, record, stop: _Stop, grace: float,
          summary: SweepSummary) -> None:
    """Submit while no signal came, ``in_flight`` at most; record each outcome as it comes.

    Nothing is ever cancelled: after a first signal nothing more is submitted, so a pool's
    manager never meets a cancelled future when the workers are stopped (InvalidStateError)."""
    queue, running, deadline = iter(todo), {}, None
    while True:
        while not stop.count and len(running) < in_flight and (spec := next(queue, None)) is not None:
            with _spawn_guard(pooled):  # a pool spawns its workers inside submit
                stop.raise_at = 1 if isinstance(executor, _Serial) else None  # serially: stop at once
                running[executor.submit(st.execute_task, spec, sweep.context)] = spec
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


def _stop_now(executor, pooled: bool) -> None:
    """Stop the workers at once: a pool's are killed (their tasks are lost), Dask's tasks cancelled."""
    for proc in list((getattr(executor, "_processes", None) or {}).values()) if pooled else ():
        with contextlib.suppress(Exception):
            proc.kill()
    executor.shutdown(wait=pooled)


def run_sweep(sweep, out_dir: str | Path, workers: int | None = None, scheduler: str | None = None,
              client=None, quiet: bool = False, interrupt_grace: float | None = None) -> SweepSummary:
    """Run the missing tasks of a sweep, then write the tables and the manifest.

    Parameters
    ----------
    workers : int, optional
        0: serially in this process; N: a process pool of N (default one per CPU), capped.
    scheduler, client : optional
        A Dask scheduler's address, or a ``distributed.Client``, instead of a pool.
    interrupt_grace : float, optional
        Seconds the running tasks get after a first signal (default :data:`INTERRUPT_GRACE_S`).

    Raises
    ------
    OutDirError, SchedulerError
        Before any task runs.
    """
    out, grace = Path(out_dir), INTERRUPT_GRACE_S if interrupt_grace is None else interrupt_grace
    started, t0 = st._utc_now(), time.perf_counter()
    own = connect_scheduler(scheduler) if scheduler is not None and client is None else None
    client = client or own
    try:
        with st.out_write_lock(out):
            if out_dir_problem(out):
                raise OutDirError(out_dir_problem(out))
            out.mkdir(parents=True, exist_ok=True)
            st._real_dir(out / "shards", out), st._real_dir(out / "failed", out)
            shards, failed, rejected = found = st.scan(sweep, out)
    except BaseException:
        own is not None and own.close()
        raise
    todo = [s for s in sweep.tasks if s.key not in shards]
    summary = SweepSummary(sweep.name, len(sweep.tasks), n_reused=len(sweep.tasks) - len(todo), rejected=rejected)
    executor, pooled, finished, tty = None, False, False, sys.stderr.isatty() and not quiet
    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc=f"sweep {sweep.name}", unit="task", file=sys.stderr, disable=not tty)

    def record(outcome: dict) -> None:
        try:
            st.write_outcome(out, outcome)
        except OSError as exc:
            summary.write_error = (f"cannot write {exc.filename or out} ({exc.strerror or exc}); the finished tasks "
                                   f"are kept in {out / 'shards'}; free some space and rerun to resume")
            raise KeyboardInterrupt from None
        summary.n_ran += 1
        summary.task_seconds.append(outcome["seconds"])
        (shards if outcome["status"] == "ok" else failed)[outcome["key"]] = st.Outcome.model_construct(**outcome)
        if outcome["status"] == "ok":
            failed.pop(outcome["key"], None)
        else:
            summary.n_failed += 1
            summary.failed.append(outcome)
        bar.update(1)
        if not quiet and not tty and (summary.n_ran == len(todo) or summary.n_ran % max(1, len(todo) // 10) == 0):
            say(f"sweep {sweep.name}: {summary.n_ran}/{len(todo)} tasks")  # each line once, not a bar

    with _Stop() as stop:
        try:
            if todo:
                stop.raise_at = 1  # a signal while the executor starts stops at once
                with _spawn_guard(workers != 0 and client is None):
                    executor, in_flight, pooled = _executor(sweep, len(todo), workers, client, summary)
                stop.raise_at = None
                _loop(executor, in_flight, pooled, todo, sweep, record, stop, grace, summary)
            finished = True
        except KeyboardInterrupt:
            summary.interrupted = stop.count > 0
        finally:
            bar.close()
            if executor is not None:
                executor.shutdown(wait=True) if finished else _stop_now(executor, pooled)
            if own is not None:
                with contextlib.suppress(Exception):
                    own.close(timeout=SCHEDULER_TIMEOUT_S)
        summary.seconds, summary.interrupted = time.perf_counter() - t0, summary.interrupted or stop.count > 0
        stop.raise_at = 2 if stop.count else None  # one more signal stops the bookkeeping (atomic files)
        try:
            collect(sweep, out, summary, started, found)
        except KeyboardInterrupt:
            pass
        except OSError as exc:
            summary.write_error = summary.write_error or f"cannot write {exc.filename or out} ({exc.strerror})"
        summary.interrupted = summary.interrupted or stop.count > 0
    return summary


def _number(kind: type, high: float = math.inf):
    def parse(text: str):
        with contextlib.suppress(ValueError):
            if 0 <= kind(text) <= high:
                return kind(text)
        raise argparse.ArgumentTypeError(f"expected a number in [0, {high}], got {text!r}")
    return parse


def main(argv: Sequence[str] | None = None, prog: str = "python -m supercav sweep") -> int:
    """``python -m supercav sweep``; returns the exit code (every refusal comes before any write)."""
    p = argparse.ArgumentParser(prog=prog, description="Run a parameter sweep (resumable).", epilog="Exit codes: "
                                "0 done, 1 tasks failed, the pool broke or a write failed (a rerun resumes), 2 bad "
                                "input, 130 interrupted.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file, e.g. data/sweeps/smoke.toml")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_number(int), metavar="N", help="process pool of N (default one per "
                       f"CPU; at most {MAX_WORKERS_PER_CPU} per CPU, one per task); 0: serially in this process")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--worker-wait", type=_number(float, 600), default=WORKER_WAIT_S, metavar="SECONDS",
                   help=f"with --scheduler: how long to wait for a first worker (default {WORKER_WAIT_S:g})")
    p.add_argument("--out", metavar="DIR", help="output folder (default reports/sweeps/NAME for the committed "
                   "sweeps, scratch/sweeps/NAME otherwise)")
    p.add_argument("--allow-long", action="store_true", help="run even if estimated above 24 h in all or 30 min "
                   "per task")
    p.add_argument("--quiet", action="store_true", help="no progress, no estimate, no summary on success")
    p.add_argument("--collect", action="store_true", help="run nothing: write the tables and the manifest")
    args, client = p.parse_args(argv), None
    stop = _Stop().__enter__()  # a signal before the run: one line, exit 130
    stop.raise_at = 1
    try:
        if args.scheduler is not None:
            parse_scheduler_address(args.scheduler)  # no network: a typo is refused at once
        sweep = load_sweep(args.sweep_file)
        out = default_out_dir(sweep) if args.out is None else Path(args.out).expanduser()
        if out_dir_problem(out) or (args.collect and not (out / "shards").is_dir()):
            raise OutDirError(out_dir_problem(out) or f"--out {out}: no shards to collect")
        if args.collect:
            print(collect(sweep, out).text())
            return EXIT_OK
        text, too_long = estimate(sweep)
        if too_long and not args.allow_long:
            raise SweepSpecError(f"{sweep.path}: {too_long}: {text}; pass --allow-long to run it anyway, or use "
                                 "fewer tasks, trials or samples")
        client = connect_scheduler(args.scheduler, worker_wait=args.worker_wait) if args.scheduler else None
        if not args.quiet:
            n = len(client.scheduler_info()["workers"]) if client else 0 if args.workers == 0 else pool_size(
                args.workers, len(sweep.tasks))[0]
            say(f"estimate: {estimate(sweep, n)[0]}" + (" (--allow-long)" if too_long else ""))
        summary = run_sweep(sweep, out, workers=args.workers, client=client, quiet=args.quiet)
    except (SweepSpecError, SchedulerError, OutDirError) as exc:
        say(f"error: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:  # a write of --collect failed (a full disk)
        say(f"error: cannot write {exc.filename or ''} ({exc.strerror or exc}); rerun to resume")
        return EXIT_FAILED
    except KeyboardInterrupt:
        say("error: interrupted during start-up, before any task ran; nothing is half-written")
        return EXIT_INTERRUPTED
    finally:
        stop.__exit__()
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=SCHEDULER_TIMEOUT_S)
    if summary.exit_code != EXIT_OK or not args.quiet:
        print(summary.text(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code
