"""Parameter sweeps: ``python -m supercav sweep data/sweeps/NAME.toml [--workers N | --scheduler
ADDRESS] [--out DIR] [--allow-long] [--quiet] [--collect]``.

A sweep is a list of small, picklable, hashable :class:`TaskSpec` (task kind, model variant,
method, condition, replicate, seed and the scenario overrides), each run by a pure task
function of :mod:`supercav.studies.sweep_tasks` that returns result rows. The same function runs

* serially in this process (``--workers 0``),
* on a :class:`concurrent.futures.ProcessPoolExecutor` (``--workers N``; the default, with
  ``N = os.cpu_count()``), or
* on a running Dask cluster through ``distributed.Client(address)`` (``--scheduler
  tcp://host:8786``).

No scheduling of our own: the pool is a :class:`concurrent.futures.Executor` and Dask gets one
``Client.submit`` per task; outcomes are recorded by the main process as they arrive. Every
worker is warmed up before its first task (the task modules imported: the pool's initializer,
``Client.run`` on each Dask worker), so task times and the progress estimate are the tasks'.

Resumable output (``OUT`` = ``--out``; default ``reports/sweeps/NAME`` for the committed sweeps
that notebook 09 reads, ``scratch/sweeps/NAME`` for any other sweep file)::

    OUT/shards/<key>.json   rows of one finished task; <key> = SHA-256 of its spec
    OUT/failed/<key>.json   the error of a task that raised (retried by the next run)
    OUT/rejected/...        shards and failure records that failed their checks, moved aside
    OUT/results.csv         all rows, in the sweep's task order (written when every task is done)
    OUT/results_partial.csv the rows of the finished tasks, while some are missing or failed
    OUT/manifest.json       what ran, when (UTC), where, how long; failed tasks

Each shard is written by the main process as its task completes, to a temporary file in the
same directory (``fsync``-ed, removed if the write fails) and then ``os.replace``-d into place,
so an interrupted run never leaves a half-written shard; a rerun runs only the tasks without
a shard. The key covers the task kind and its version, every parameter, the seed and the
SHA-256 of the scenario and vehicle files, so a changed input is never served from an old
shard.

Seeds derive from the sweep seed and the task spec (:func:`derive_seed`), never from the
order of execution: the table does not depend on the executor or the number of workers.

Guarantees
----------
* **Checked before anything is written (exit 2, one line).** The sweep file (strictly, like
  the scenarios: every axis and fixed value states its reason; unknown keys and ill-typed
  values name the file and key); ``--out`` (not a file, not below a file, writable, its
  ``shards/``, ``failed/``, ``rejected/`` real folders); the cost (below); ``--scheduler``
  (below).
* **Cost limit.** Every task is estimated by :mod:`supercav.runner.limits`' cost model
  (:func:`task_seconds`, an upper estimate) before anything runs, and the estimate is printed.
  A sweep above :data:`MAX_SWEEP_ESTIMATED_S` in all, or with one task above
  :data:`MAX_TASK_ESTIMATED_S` (the notebooks' limit), is refused with the estimate unless
  ``--allow-long`` is given. ``--workers`` is capped by the number of tasks to run and by
  :data:`MAX_WORKERS_PER_CPU` per CPU, saying so.
* **A scheduler answers in bounded time.** :func:`connect_scheduler` parses the address (tcp
  only, a port in [1, 65535]) without the network, then opens a plain TCP connection, then
  does distributed's handshake and an ``identity`` request under one deadline of
  :data:`SCHEDULER_TIMEOUT_S`: nothing listening, a silent listener, an HTTP server or a
  dashboard port, an endpoint answering junk are each one line naming the address (exit 2).
  A scheduler without workers is waited for ``--worker-wait`` s (:data:`WORKER_WAIT_S`,
  saying so), then refused naming the address and what it has.
* **Shards are untrusted input.** :meth:`ShardStore.scan` reads each shard and failure record
  of the sweep's tasks without following links, at most :data:`MAX_SHARD_BYTES`, and checks it:
  valid JSON, the known fields of their types, the key inside equal to the file name, the spec
  equal to the task's, scalar row values, the task kind's columns. A file that fails is moved
  into ``OUT/rejected/`` (never deleted, never overwriting), named in the summary and the
  manifest, and its task runs again. A failure record of a task that has a shard is stale: it
  is removed (as after a successful retry) and never listed in the manifest.
* **Interrupts.** A first Ctrl-C / SIGTERM / SIGHUP cancels the queued tasks, gives the running
  ones :data:`INTERRUPT_GRACE_S` s to finish (each finished one is written as a shard), then
  stops the pool's workers; a second one stops them at once. The run then writes
  ``results_partial.csv`` and the manifest and exits 130, within about ``INTERRUPT_GRACE_S`` +
  a few seconds of the first signal. Pool workers start with SIGINT blocked, then ignore
  it (a terminal's Ctrl-C reaches the whole process group; the main process decides). A signal during the final bookkeeping is
  noted (exit 130); one more stops it without a traceback (its files are atomic). Serially,
  the first signal stops the running task at once.
* **Failures of the executor, not of a task.** A pool whose worker died (OOM killer, ``kill``)
  is recorded once as a broken pool, not as a failure of every pending task; the message says
  that a rerun resumes. A Dask ``KilledWorker`` stays a failure of its task.
* **A write that fails** (a full disk, ``ENOSPC``) stops the run: one line, exit 1, the shards
  written so far kept, no temporary file left; the same command resumes.

Exit codes: 0 all tasks done; 1 some tasks failed (listed), the pool broke or a write failed
(a rerun resumes); 2 bad input (nothing written); 130 interrupted.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import datetime as _dt
import errno
import functools
import hashlib
import itertools
import json
import math
import os
import signal
import stat
import sys
import time
import tomllib
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable, Iterable, Iterator, Literal, Sequence

from supercav.runner.limits import MAX_ESTIMATED_S
from supercav.runner.staging import out_location_problem
from supercav.studies.sweep_tasks import TASKS, SweepParam, TaskKind, register_task
from supercav.vehicle.params import ParameterError
from supercav.validation import CHECK, Bound, Issue, Number, ValidationError, adapter, checked, errors, model

__all__ = [
    "SweepSpecError", "SchedulerError", "OutDirError", "SweepParam", "TaskKind", "TaskSpec",
    "SweepContext", "Sweep", "SweepSummary", "Scan", "Rejected", "CostEstimate", "TASKS",
    "register_task", "load_sweep", "derive_seed", "execute_task", "task_seconds",
    "estimate_sweep", "cost_problem", "ShardStore", "run_sweep", "collect", "connect_scheduler",
    "scheduler_identity", "parse_scheduler_address", "pool_size", "out_dir_problem",
    "default_out_dir", "results_table", "build_parser", "main", "MAX_TASKS", "EXIT_OK",
    "EXIT_FAILED", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
#: Largest number of tasks a sweep file may expand to (a typo in a grid must not mean a week).
MAX_TASKS = 50_000
#: Seconds allowed for each exchange with a Dask scheduler (connect, handshake, identity).
SCHEDULER_TIMEOUT_S = 5.0
#: Seconds to wait for a first worker on a scheduler that has none (``--worker-wait``).
WORKER_WAIT_S = 30.0
#: Seconds the running tasks get to finish after a first Ctrl-C / SIGTERM.
INTERRUPT_GRACE_S = 10.0
#: Most process-pool workers per CPU (the tasks are CPU-bound; more only costs memory).
MAX_WORKERS_PER_CPU = 2
FLOAT_FORMAT = "%.12g"  # as supercav.report.tables: byte-identical re-runs, rounding noise hidden
SPEC_FIELDS = ("task", "variant", "method", "condition", "replicate", "seed")


class SweepSpecError(ParameterError):
    """A sweep file is missing or invalid; the message names the file and the key."""


class SchedulerError(RuntimeError):
    """A Dask scheduler address is malformed or unreachable; the message names it."""


# --------------------------------------------------------------------------------------
# task specs and their context
# --------------------------------------------------------------------------------------
def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class TaskSpec:
    """One task: small, picklable, hashable.

    Attributes
    ----------
    task : str
        Task kind (a key of :data:`TASKS`).
    variant, method, condition : str
        Model variant, ILC method and condition (e.g. an uncertainty family); ``"-"`` when
        the task kind has no such parameter.
    replicate : int
        Draw index (0 .. replicates - 1).
    seed : int
        From :func:`derive_seed`: the sweep seed and every other field.
    overrides : tuple of (name, value)
        The other parameters (scenario overrides and task settings), sorted by name.
    context : str
        Fingerprint of the scenario and vehicle files (:attr:`SweepContext.fingerprint`).
    version : int
        The task kind's version.
    """

    task: str
    variant: str
    method: str
    condition: str
    replicate: int
    seed: int
    overrides: tuple[tuple[str, Any], ...]
    context: str
    version: int = 1

    def param(self, name: str) -> Any:
        """Value of a parameter, whether a spec field or an override."""
        if name in ("variant", "method", "condition", "replicate", "seed"):
            return getattr(self, name)
        for key, value in self.overrides:
            if key == name:
                return value
        raise KeyError(f"task {self.task!r} has no parameter {name!r}")

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in SPEC_FIELDS}
        out.update(dict(self.overrides))
        return out

    @property
    def key(self) -> str:
        """SHA-256 (hex) of the whole spec: the name of its shard."""
        return hashlib.sha256(_canonical(asdict(self)).encode()).hexdigest()


@dataclass(frozen=True)
class SweepContext:
    """What every task of a sweep reads besides its spec: the scenario and vehicle files.

    Carried as text, so a Dask worker on another machine needs only the installed package.
    """

    scenario_text: str
    vehicle_text: str
    scenario_file: str  # as written in the sweep file (relative to the repository root)
    vehicle_file: str

    @property
    def fingerprint(self) -> str:
        h = hashlib.sha256()
        for text in (self.scenario_text, self.vehicle_text):
            h.update(hashlib.sha256(text.encode()).digest())
        return h.hexdigest()[:16]


def derive_seed(sweep_seed: int, task: str, variant: str, method: str, condition: str,
                replicate: int, overrides: Sequence[tuple[str, Any]]) -> int:
    """Seed of one task: a hash of the sweep seed and the task's identity.

    Never the order of execution, so that serial, pooled and cluster runs draw the same
    numbers.

    Parameters
    ----------
    sweep_seed : int
        ``[sweep].seed``.
    task, variant, method, condition : str
    replicate : int
    overrides : sequence of (name, value)

    Returns
    -------
    int
        In ``[0, 2**63)``, for ``numpy.random.default_rng``.

    Examples
    --------
    >>> a = derive_seed(1, "t", "paper", "-", "-", 0, [("dt", 0.01)])
    >>> a == derive_seed(1, "t", "paper", "-", "-", 0, [("dt", 0.01)])
    True
    >>> a == derive_seed(1, "t", "paper", "-", "-", 1, [("dt", 0.01)])
    False
    """
    ident = _canonical([int(sweep_seed), task, variant, method, condition, int(replicate),
                        [list(kv) for kv in sorted(overrides)]])
    return int.from_bytes(hashlib.sha256(ident.encode()).digest()[:8], "big") >> 1


# --------------------------------------------------------------------------------------
# sweep files
# --------------------------------------------------------------------------------------
SWEEP_KEYS = {"name": "str", "description": "str", "task": "str", "scenario_file": "str",
              "seed": "int", "replicates": "int"}
_KIND_TEXT = {"float": "a number", "int": "an integer", "str": "a string"}
_KINDS = {"float": Number, "int": int, "str": str}


def _non_empty(v):
    return None if v.strip() else "a non-empty string"


def _name_chars(v):
    return None if v.replace("_", "").replace("-", "").isalnum() else (
        f"letters, digits, '_' or '-', got {v!r}")


def _task_known(v):
    return None if v in TASKS else f"one of {', '.join(sorted(TASKS))}, got {v!r}"


#: ``[sweep]``: the types (each key in turn), then the values (in this order: blank strings,
#: the name's characters, the task, the bounds).
_HEAD = {"name": Annotated[str, checked(_non_empty), checked(_name_chars)],
         "description": Annotated[str, checked(_non_empty)],
         "task": Annotated[str, checked(_task_known)],
         "scenario_file": Annotated[str, checked(_non_empty)],
         "seed": Annotated[int, Bound(ge=0)],
         "replicates": (Annotated[int, Bound(ge=1)], 1)}
_HEAD_MODEL = model("sweep", _HEAD)
_VALUE_ORDER = ("description", "scenario_file", "name", "task", "seed", "replicates")


def _head_key(issue: Issue) -> tuple:
    name = issue.loc[0]
    if issue.type == CHECK or issue.type.startswith("greater_than"):
        blank = name == "name" and not issue.input.strip()
        return (1, -1 if blank else _VALUE_ORDER.index(name))
    return (0, -1, name) if issue.extra else (0, list(SWEEP_KEYS).index(name))


def _head_message(issue: Issue) -> str:
    key = issue.loc[0]
    if issue.extra:
        return f"[sweep]: unknown key '{key}'; expected one of: {', '.join(sorted(SWEEP_KEYS))}"
    if issue.missing:
        return f"[sweep].{key}: missing key (expected {_KIND_TEXT[SWEEP_KEYS[key]]})"
    if issue.type == CHECK:
        return f"[sweep].{key}: expected {issue.ctx['expected']}"
    if issue.type == "greater_than_equal":
        return f"[sweep].{key}: expected an integer >= {issue.ctx['ge']}, got {issue.input}"
    return (f"[sweep].{key}: expected {_KIND_TEXT[SWEEP_KEYS[key]]}, got "
            f"{type(issue.input).__name__} {issue.input!r}")


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file, expanded into its tasks (in a fixed order)."""

    name: str
    description: str
    task: str
    path: str
    seed: int
    replicates: int
    tasks: tuple[TaskSpec, ...]
    context: SweepContext
    axes: tuple[str, ...]
    file_sha256: str

    @property
    def kind(self) -> TaskKind:
        return TASKS[self.task]


def _err(where: str, msg: str) -> SweepSpecError:
    return SweepSpecError(f"{where}: {msg}")


def _item_type(param: SweepParam) -> Any:
    kind = _KINDS[param.kind]
    return Annotated[kind, checked(param.check)] if param.check is not None else kind


@functools.cache
def _entry_model(param: SweepParam, listed: bool) -> type:
    values = ("values", Annotated[list[_item_type(param)], Bound(min_length=1)]) if listed \
        else ("value", _item_type(param))
    fields = dict([values, ("reason", Annotated[str, Bound(pattern=r"\S")])])
    if param.unit is not None:
        fields["unit"] = Literal[param.unit]
    return model(f"{param.name}_entry", fields)


def _value_message(param: SweepParam, issue: Issue, key: str) -> str:
    if issue.type == CHECK:
        return f"{key}: expected {issue.ctx['expected']}, got {issue.ctx['value']!r}"
    return f"{key}: expected {_KIND_TEXT[param.kind]}, got {type(issue.input).__name__} {issue.input!r}"


def _value(param: SweepParam, v: Any, key: str) -> Any:
    try:
        return adapter(_item_type(param)).validate_python(v)
    except ValidationError as exc:
        raise SweepSpecError(_value_message(param, errors(exc)[0], key)) from None


def _entry(raw: Any, param: SweepParam, key: str, listed: bool) -> list:
    """Values of one ``[grid]`` (listed) or ``[fixed]`` entry, checked."""
    vkey = "values" if listed else "value"
    allowed = sorted({vkey, "reason"} | ({"unit"} if param.unit is not None else set()))
    shape = "{ " + vkey + " = " + ("[...]" if listed else "...") + (
        f', unit = "{param.unit}"' if param.unit else "") + ', reason = "..." }'
    try:
        entry = _entry_model(param, listed).model_validate(raw)
    except ValidationError as exc:
        # reading order: the table, unknown keys, missing keys, reason, unit, the values
        order = ("", "extra", "missing", "reason", "unit", vkey)
        issue = min(errors(exc), key=lambda i: (
            order.index("extra" if i.extra else "missing" if i.missing else i.loc[0] if i.loc else ""),
            allowed.index(i.loc[0]) if i.missing else i.loc[0] if i.extra else i.loc[1:]))
        sub = issue.loc[0] if issue.loc else None
        if sub is None:
            message = f"{key}: expected an inline table {shape}, got {type(raw).__name__} {raw!r}"
        elif issue.extra:
            message = f"{key}: unknown key '{sub}' (allowed: {', '.join(allowed)})"
        elif issue.missing:
            message = f"{key}: missing '{sub}' (expected {shape})"
        elif sub == "reason":
            message = f"{key}.reason: expected a non-empty string saying why"
        elif sub == "unit":
            message = f"{key}.unit: expected \"{param.unit}\", got {raw['unit']!r}"
        elif len(issue.loc) == 1 and listed:
            message = f"{key}.values: expected a non-empty list, got {raw['values']!r}"
        else:
            message = _value_message(param, issue, f"{key}.{vkey}" + (
                f"[{issue.loc[1]}]" if listed else ""))
        raise SweepSpecError(message) from None
    if not listed:
        return [entry.value]
    if len(set(entry.values)) != len(entry.values):
        raise SweepSpecError(f"{key}.values: expected distinct values, got {raw['values']!r}")
    return entry.values


def _read_text(path: Path, where: str, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepSpecError(f"{where}: {what} {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepSpecError(f"{where}: {what} {path} cannot be read ({exc})") from None


def load_sweep(path: str | Path, root: str | Path | None = None) -> Sweep:
    """Read, validate and expand a sweep file.

    Parameters
    ----------
    path : path
        ``data/sweeps/NAME.toml``.
    root : path, optional
        Directory that ``scenario_file`` is relative to (default: the repository root).

    Returns
    -------
    Sweep

    Raises
    ------
    SweepSpecError
        Naming the file and the key: unknown section or key, wrong type, a missing reason
        or unit, an invalid scenario, more than :data:`MAX_TASKS` tasks, or a parameter
        combination the task kind rejects.
    """
    from supercav.runner.nbparams import repo_root
    from supercav.vehicle.params import scenario_from_dict, vehicle_from_dict

    path = Path(path)
    root = repo_root() if root is None else Path(root)
    where = str(path)
    if not path.is_file():
        raise SweepSpecError(f"{where}: sweep file not found")
    raw_bytes = path.read_bytes()
    try:
        raw = tomllib.loads(raw_bytes.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepSpecError(f"{where}: not valid TOML ({exc})") from None
    unknown = sorted(set(raw) - {"sweep", "grid", "fixed"})
    if unknown:
        raise _err(where, f"unknown section [{unknown[0]}]; expected [sweep], [grid], [fixed]")
    head = raw.get("sweep")
    if not isinstance(head, dict):
        raise _err(where, "missing section [sweep]")
    try:
        head = _HEAD_MODEL.model_validate(head).model_dump()
    except ValidationError as exc:
        raise _err(where, _head_message(min(errors(exc), key=_head_key))) from None
    replicates = head["replicates"]
    kind = TASKS[head["task"]]

    # scenario and vehicle: validated in full, carried as text
    scen_path = root / head["scenario_file"]
    scen_text = _read_text(scen_path, f"{where} [sweep].scenario_file", "scenario file")
    try:
        scenario = scenario_from_dict(tomllib.loads(scen_text), where=head["scenario_file"])
        veh_rel = scenario.meta["vehicle_file"]
        veh_text = _read_text(root / veh_rel, f"{head['scenario_file']} [meta].vehicle_file", "vehicle file")
        vehicle_from_dict(tomllib.loads(veh_text), where=veh_rel)
    except tomllib.TOMLDecodeError as exc:
        raise _err(where, f"[sweep].scenario_file: not valid TOML ({exc})") from None
    except SweepSpecError:
        raise
    except ParameterError as exc:
        raise _err(where, f"[sweep].scenario_file: {exc}") from None
    context = SweepContext(scen_text, veh_text, head["scenario_file"], veh_rel)

    grid, fixed = raw.get("grid", {}), raw.get("fixed", {})
    for sec, table in (("grid", grid), ("fixed", fixed)):
        if not isinstance(table, dict):
            raise _err(where, f"[{sec}]: expected a table")
        for name in sorted(table):
            if kind.param(name) is None:
                raise _err(where, f"[{sec}].{name}: unknown key for task {kind.name!r}; expected one of: "
                                  + ", ".join(p.name for p in kind.params))
    both = sorted(set(grid) & set(fixed))
    if both:
        raise _err(where, f"[fixed].{both[0]}: also in [grid]; give each parameter once")
    axes: list[tuple[str, list]] = []
    for p in kind.params:  # fixed order: the task kind's, whatever the file's order
        if p.name in grid:
            axes.append((p.name, _entry(grid[p.name], p, f"{where} [grid].{p.name}", True)))
        elif p.name in fixed:
            axes.append((p.name, _entry(fixed[p.name], p, f"{where} [fixed].{p.name}", False)))
        else:
            default = p.default(scenario) if callable(p.default) else p.default
            axes.append((p.name, [_value(p, default, f"{where} (default of {p.name})")]))
    n_tasks = math.prod(len(v) for _, v in axes) * replicates
    if n_tasks > MAX_TASKS:
        raise _err(where, f"[grid]: expands to {n_tasks} tasks; expected at most {MAX_TASKS}")

    tasks = []
    names = [n for n, _ in axes]
    check = kind.check
    for combo in itertools.product(*(v for _, v in axes)):
        params = dict(zip(names, combo))
        if check is not None:
            problem = check(params, scenario)
            if problem:
                bad, msg = problem
                sec = "grid" if bad in grid else "fixed" if bad in fixed else "sweep"
                raise _err(where, f"[{sec}].{bad}: {msg} (at {params})")
        variant = params.pop("variant", "-")
        method = params.pop("method", "-")
        condition = params.pop("condition", "-")
        overrides = tuple(sorted(params.items()))
        for rep in range(replicates):
            seed = derive_seed(head["seed"], kind.name, variant, method, condition, rep, overrides)
            tasks.append(TaskSpec(kind.name, variant, method, condition, rep, seed, overrides,
                                  context.fingerprint, kind.version))
    return Sweep(name=head["name"], description=head["description"], task=kind.name, path=where,
                 seed=head["seed"], replicates=replicates, tasks=tuple(tasks), context=context,
                 axes=tuple(n for n in grid), file_sha256=hashlib.sha256(raw_bytes).hexdigest())


# --------------------------------------------------------------------------------------
# running one task
# --------------------------------------------------------------------------------------
#: What this process did (read by the tests through ``client.run`` on Dask workers): how many
#: warm-ups, how many tasks had run when the first one happened, how many tasks in all.
_PROCESS_STATE = {"warm_ups": 0, "tasks_before_warm_up": None, "tasks": 0}


#: Modules a task kind's function imports when it first runs (default: the model's).
WARM_UP_MODULES = {"selftest": ()}
_MODEL_MODULES = ("supercav.studies.experiments", "supercav.ilc.algorithms", "supercav.vehicle.scenario",
                  "supercav.studies.section3", "supercav.studies.uncertainty")


def _warm_up(task: str | None = None) -> None:
    """Import the task kinds and the modules ``task``'s kind uses, so a task's time is its own.

    Run once in every worker before its first task: the process pool's initializer, and on
    each Dask worker through ``Client.run`` before anything is submitted.
    """
    import importlib

    for module in WARM_UP_MODULES.get(task, _MODEL_MODULES):
        importlib.import_module(module)
    if _PROCESS_STATE["tasks_before_warm_up"] is None:
        _PROCESS_STATE["tasks_before_warm_up"] = _PROCESS_STATE["tasks"]
    _PROCESS_STATE["warm_ups"] += 1


def _pool_worker_init(task: str | None = None) -> None:
    """Process-pool worker start: Ctrl-C is the main process's to handle, then warm up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _warm_up(task)


def _plain(v: Any) -> Any:
    """A plain scalar for the shard (numpy scalars to Python; NaN and inf are written as
    Python's json writes them, NaN / Infinity, and read back as floats)."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise TypeError(f"row values must be scalars, got {type(v).__name__} {v!r}")


def execute_task(spec: TaskSpec, context: SweepContext) -> dict:
    """Run one task and return its outcome; never raises for an error of the task itself.

    Returns
    -------
    dict
        ``key``, ``spec`` (as a dict), ``status`` ("ok" or "failed"), ``rows`` (list of
        dicts), ``error`` (text or None), ``seconds`` (wall time of the task), ``pid``.
    """
    _PROCESS_STATE["tasks"] += 1
    t0 = time.perf_counter()
    try:
        kind = TASKS[spec.task]
        rows = [{k: _plain(v) for k, v in row.items()} for row in kind.function(spec, context)]
        status, error = "ok", None
    except Exception as exc:  # recorded per task; the sweep goes on
        rows, status = [], "failed"
        error = f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exc(limit=8))
    return {"key": spec.key, "spec": spec.as_dict(), "status": status, "rows": rows, "error": error,
            "seconds": time.perf_counter() - t0, "pid": os.getpid()}


# --------------------------------------------------------------------------------------
# the cost of a sweep, before anything runs
# --------------------------------------------------------------------------------------
#: Largest estimated time of one task (s): the notebooks' limit (supercav.runner.limits).
MAX_TASK_ESTIMATED_S = MAX_ESTIMATED_S
#: Largest estimated total task time of a sweep (s) started without ``--allow-long``.
MAX_SWEEP_ESTIMATED_S = 24 * 3600.0
#: task kind -> (ILC runs of ``n_trials`` trials, dense N x N decompositions) in one task.
#: design_point: classical and adaptive POILC, eigenvalues of H + H^T and the stall check;
#: case2_draw / prop1_search: one adaptive run, the channel's SVD, ||Delta||_2, the check of
#: causality. Kinds not listed (and with dt, horizon, n_trials) count as (2, 3).
TASK_WORK = {"design_point": (2, 2), "case2_draw": (1, 3), "prop1_search": (1, 3)}


def task_seconds(spec: TaskSpec) -> float | None:
    """Upper estimate of one task's time (s) by :mod:`supercav.runner.limits`' cost model.

    ``n_trials`` trials of N = horizon / dt samples per ILC run (:func:`limits.trial_seconds`)
    and a few N x N decompositions (:func:`limits.decomposition_seconds`), as
    :data:`TASK_WORK` counts them; the ``selftest`` kind sleeps ``sleep_s``. ``None`` for a
    kind without ``dt``, ``horizon`` and ``n_trials`` (no estimate).

    Examples
    --------
    With N = 4000 and 5000 trials, a design point is two runs of 5000 trials at about 2.4 s
    each and two decompositions, about 6.8 h:

    >>> spec = TaskSpec("design_point", "paper", "-", "-", 0, 1,
    ...                 (("dt", 0.001), ("horizon", 4.0), ("n_trials", 5000)), "x")
    >>> round(task_seconds(spec) / 3600, 1)
    6.8
    """
    from supercav.runner.limits import decomposition_seconds, samples, trial_seconds

    if spec.task == "selftest":
        return float(spec.param("sleep_s"))
    try:
        n = samples(spec.param("horizon"), spec.param("dt"))
        trials = spec.param("n_trials")
    except KeyError:
        return None
    runs, decompositions = TASK_WORK.get(spec.task, (2, 3))
    return runs * trials * trial_seconds(n) + decompositions * decomposition_seconds(n)


@dataclass(frozen=True)
class CostEstimate:
    """:func:`estimate_sweep`'s answer: totals over every task of the sweep."""

    n_tasks: int
    total_s: float
    longest_s: float
    longest: TaskSpec | None
    n_unestimated: int

    def text(self, workers: int | None = None) -> str:
        """One line: the total, the wall time on ``workers``, the longest task."""
        where = f", about {_duration(self.total_s / workers)} on {workers} workers" \
            if workers and workers > 1 else ""
        longest = ""
        if self.longest is not None:
            p = self.longest.param
            with contextlib.suppress(KeyError):
                longest = (f"; longest task {_duration(self.longest_s)} (N = "
                           f"{round(p('horizon') / p('dt'))}, {p('n_trials')} trials)")
            longest = longest or f"; longest task {_duration(self.longest_s)}"
        none = f"; {self.n_unestimated} task(s) of a kind without a cost model not counted" \
            if self.n_unestimated else ""
        return (f"{self.n_tasks} tasks, at most about {_duration(self.total_s)} of task time in "
                f"all{where}{longest}{none} (upper estimate, supercav.runner.limits' cost model)")


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"


def estimate_sweep(sweep: Sweep) -> CostEstimate:
    """Estimate every task of ``sweep`` (:func:`task_seconds`) before anything runs."""
    total, longest_s, longest, unestimated = 0.0, 0.0, None, 0
    for spec in sweep.tasks:
        seconds = task_seconds(spec)
        if seconds is None:
            unestimated += 1
            continue
        total += seconds
        if seconds > longest_s:
            longest_s, longest = seconds, spec
    return CostEstimate(len(sweep.tasks), total, longest_s, longest, unestimated)


def cost_problem(estimate: CostEstimate) -> str | None:
    """Why a sweep is too long to start without ``--allow-long`` (None if it is not)."""
    if estimate.longest_s > MAX_TASK_ESTIMATED_S:
        return (f"one task is estimated at {_duration(estimate.longest_s)}, above the limit of "
                f"{_duration(MAX_TASK_ESTIMATED_S)} per task (the notebooks' limit)")
    if estimate.total_s > MAX_SWEEP_ESTIMATED_S:
        return (f"the tasks are estimated at {_duration(estimate.total_s)} in all, above the "
                f"limit of {_duration(MAX_SWEEP_ESTIMATED_S)}")
    return None


# --------------------------------------------------------------------------------------
# shards: written atomically, read as untrusted input
# --------------------------------------------------------------------------------------
#: Largest shard or failure record read (a real one is a few KB).
MAX_SHARD_BYTES = 16 << 20
_OUTCOME_FIELDS = frozenset({"key", "spec", "status", "rows", "error", "seconds", "pid"})


class OutDirError(OSError):
    """The output folder cannot be used (exit 2); the message names the path."""


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same directory and a rename.

    The temporary file is removed if anything fails (a full disk leaves no half file).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _read_untrusted(path: Path) -> bytes:
    """Bytes of a regular file of at most :data:`MAX_SHARD_BYTES` (no link followed)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError("not a regular file")
        if st.st_size > MAX_SHARD_BYTES:
            raise ValueError(f"larger than {MAX_SHARD_BYTES} bytes")
        with os.fdopen(os.dup(fd), "rb") as handle:
            return handle.read(MAX_SHARD_BYTES + 1)
    finally:
        os.close(fd)


def _scalar_ok(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _outcome_problem(data: Any, key: str, spec: TaskSpec, status: str) -> str | None:
    """Why ``data`` is not the outcome of ``spec`` with ``status`` (None if it is)."""
    if not isinstance(data, dict):
        return f"expected a JSON object, got {type(data).__name__}"
    if set(data) != _OUTCOME_FIELDS:
        extra, missing = sorted(set(data) - _OUTCOME_FIELDS), sorted(_OUTCOME_FIELDS - set(data))
        return f"unknown field {extra[0]!r}"[:100] if extra else f"field {missing[0]!r} missing"
    if data["key"] != key:
        return "the spec hash inside it is not its file name"
    if data["status"] != status:
        return f"status {str(data['status'])[:40]!r}, expected {status!r}"
    if data["spec"] != spec.as_dict():
        return "its spec is not the spec of the task its name hashes"
    rows = data["rows"]
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        return "rows: expected a list of objects"
    label = {"key", *spec.as_dict()}
    for row in rows:
        clash = sorted(set(row) & label)
        if clash:
            return f"a row column {clash[0]!r} repeats a spec field"
        bad = next((k for k, v in row.items() if not _scalar_ok(v)), None)
        if bad is not None:
            return f"row value {bad!r} is not a scalar"
    if len({frozenset(r) for r in rows}) > 1:
        return "its rows have different columns"
    seconds = data["seconds"]
    if not isinstance(seconds, (int, float)) or isinstance(seconds, bool) or seconds < 0 or (
            status == "ok" and not math.isfinite(seconds)):
        return f"seconds: expected a duration, got {str(seconds)[:40]}"
    if data["pid"] is not None and not (isinstance(data["pid"], int)
                                        and not isinstance(data["pid"], bool)):
        return "pid: expected an integer or null"
    if status == "ok" and data["error"] is not None:
        return "a finished task with an error"
    if status == "failed" and (not isinstance(data["error"], str) or rows):
        return "a failure record without its error (or with rows)"
    return None


@dataclass
class Rejected:
    """A file of ``OUT/shards`` or ``OUT/failed`` that failed its checks, moved aside."""

    path: str  # relative to OUT
    reason: str
    moved_to: str  # relative to OUT


@dataclass
class Scan:
    """What :meth:`ShardStore.scan` found for one sweep."""

    shards: dict[str, dict] = field(default_factory=dict)  # key -> checked shard
    failed: dict[str, dict] = field(default_factory=dict)  # key -> checked record, no shard
    rejected: list[Rejected] = field(default_factory=list)
    stale_failed: int = 0  # failure records of tasks that have a shard, removed


class ShardStore:
    """The per-task result files of one sweep output directory.

    Everything read from it is untrusted: :meth:`scan` checks each file of the sweep's tasks
    and moves what fails aside into ``OUT/rejected/`` (never deletes it).
    """

    def __init__(self, out_dir: str | Path):
        self.root = Path(out_dir)
        self.shards = self.root / "shards"
        self.failed = self.root / "failed"
        self.rejected = self.root / "rejected"

    def create(self) -> None:
        """Create ``OUT``, ``shards/`` and ``failed/``.

        Raises
        ------
        OutDirError
            If one cannot be created or is not a real folder (a link, a file).
        """
        for folder in (self.root, self.shards, self.failed):
            try:
                folder.mkdir(parents=folder is self.root, exist_ok=True)
            except OSError as exc:
                raise OutDirError(exc.errno, f"--out {self.root}: cannot create {folder}: "
                                  f"{exc.strerror or exc}") from None
            if folder is not self.root and not stat.S_ISDIR(os.lstat(folder).st_mode):
                raise OutDirError(errno.ENOTDIR, f"--out {self.root}: {folder} is not a folder")

    def _files(self, folder: Path) -> Iterator[tuple[str, Path]]:
        """(stem, path) of the ``*.json`` entries of a real folder (temporary files skipped)."""
        try:
            if not stat.S_ISDIR(os.lstat(folder).st_mode):
                return
            entries = sorted(os.listdir(folder))
        except FileNotFoundError:
            return
        for name in entries:
            if name.endswith(".json") and not name.startswith("."):
                yield name[:-5], folder / name

    def _load(self, path: Path, key: str, spec: TaskSpec, status: str) -> tuple[dict | None, str]:
        try:
            raw = _read_untrusted(path)
            data = json.loads(raw.decode("utf-8"))
        except OSError as exc:
            return None, f"cannot be read ({exc.strerror or exc})"
        except (UnicodeDecodeError, ValueError) as exc:
            return None, f"not valid JSON ({str(exc).splitlines()[0][:80]})"
        problem = _outcome_problem(data, key, spec, status)
        return (None, problem) if problem else (data, "")

    def move_aside(self, path: Path, reason: str) -> Rejected:
        """Move ``path`` into ``OUT/rejected/<its folder>/`` under a free name (never deleted)."""
        target_dir = self.rejected / path.parent.name
        target_dir.mkdir(parents=True, exist_ok=True)
        target = target_dir / path.name
        n = 0
        while os.path.lexists(target):
            n += 1
            target = target_dir / f"{path.name}.{n}"
        os.rename(path, target)
        return Rejected(path.relative_to(self.root).as_posix(), reason,
                        target.relative_to(self.root).as_posix())

    def scan(self, sweep: Sweep) -> Scan:
        """Check the shards and failure records of ``sweep``'s tasks; move bad ones aside.

        A shard counts only if it is a regular file of valid JSON whose key is its file name,
        whose spec is the task's, and whose rows have the task kind's columns (its declared
        :attr:`TaskKind.columns`, else the columns most of the sweep's shards have). Files
        of other tasks (another sweep in the same folder) are left alone. A failure record
        of a task that has a shard is removed (the shard supersedes it, as after a retry).
        """
        tasks = {spec.key: spec for spec in sweep.tasks}
        out = Scan()
        bad: list[tuple[Path, str]] = []
        for key, path in self._files(self.shards):
            if key in tasks:
                data, problem = self._load(path, key, tasks[key], "ok")
                if data is None:
                    bad.append((path, problem))
                else:
                    out.shards[key] = data
        expected = _expected_columns(sweep, out.shards)
        if expected is not None:
            for key in [k for k, d in out.shards.items()
                        if d["rows"] and frozenset(d["rows"][0]) != expected]:
                got = frozenset(out.shards.pop(key)["rows"][0])
                diff = sorted(got ^ expected)
                bad.append((self.shards / f"{key}.json",
                            f"its columns differ from the task's ({', '.join(diff[:3])})"))
        for key, path in self._files(self.failed):
            if key not in tasks:
                continue
            if key in out.shards:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                out.stale_failed += 1
                continue
            data, problem = self._load(path, key, tasks[key], "failed")
            if data is None:
                bad.append((path, problem))
            else:
                out.failed[key] = data
        out.rejected = [self.move_aside(path, problem) for path, problem in bad]
        return out

    def write(self, outcome: dict) -> None:
        """Record a task's outcome: a shard when it succeeded, a failure record otherwise."""
        text = json.dumps(outcome, indent=1) + "\n"  # rows keep the task's column order
        key = outcome["key"]
        if outcome["status"] == "ok":
            _atomic_write(self.shards / f"{key}.json", text)
            with contextlib.suppress(FileNotFoundError):
                (self.failed / f"{key}.json").unlink()
        else:
            _atomic_write(self.failed / f"{key}.json", text)


def _expected_columns(sweep: Sweep, shards: dict[str, dict]) -> frozenset | None:
    """The row columns of the sweep's task kind: declared, else those of most shards."""
    declared = getattr(sweep.kind, "columns", None)
    if declared:
        return frozenset(declared)
    counts: dict[frozenset, int] = {}
    for spec in sweep.tasks:  # sweep order: a tie goes to the columns seen first
        data = shards.get(spec.key)
        if data is not None and data["rows"]:
            cols = frozenset(data["rows"][0])
            counts[cols] = counts.get(cols, 0) + 1
    return max(counts, key=counts.__getitem__) if counts else None


def _short(key: str) -> str:
    return key[:12]


def results_table(tasks: Iterable[TaskSpec], shards: dict[str, dict]):
    """All rows of these tasks (in the given order) as one DataFrame, spec columns first.

    ``shards``: the checked shards by key (:attr:`Scan.shards`).
    """
    import pandas as pd

    store = shards
    records = []
    for spec in tasks:
        shard = store[spec.key]
        label = {"key": _short(spec.key), **spec.as_dict()}
        for row in shard["rows"]:
            clash = sorted(set(row) & set(label))
            if clash:
                raise ValueError(f"task {spec.task}: row column {clash[0]!r} repeats a spec field")
            records.append({**label, **row})
    return pd.DataFrame.from_records(records)


# --------------------------------------------------------------------------------------
# the output folder
# --------------------------------------------------------------------------------------
def out_dir_problem(out_dir: Path) -> str | None:
    """Why ``out_dir`` cannot hold a sweep's output (checked before anything is written).

    A path below a regular file, an existing non-folder, a folder (or the nearest existing
    parent) this user cannot write, or ``shards/``, ``failed/``, ``rejected/`` inside it that
    are not real folders (links are not followed into).
    """
    out_dir = Path(out_dir)
    problem = out_location_problem(out_dir)
    if problem or not out_dir.is_dir():
        return problem
    for sub in ("shards", "failed", "rejected"):
        path = out_dir / sub
        if os.path.lexists(path):
            st = os.lstat(path)
            if not stat.S_ISDIR(st.st_mode):
                kind = "a symbolic link" if stat.S_ISLNK(st.st_mode) else "not a folder"
                return f"--out {out_dir}: {path} is {kind}"
            if not os.access(path, os.R_OK | os.W_OK | os.X_OK):
                return f"--out {out_dir}: {path} is not writable (or not readable)"
    return None


def default_out_dir(sweep: Sweep, root: Path | None = None) -> Path:
    """``reports/sweeps/NAME`` for a committed sweep, else ``scratch/sweeps/NAME``.

    Committed: ``NAME`` is one of :data:`supercav.studies.sweep_report.SWEEPS` (the sweeps notebook 09
    reads) and the sweep file is the repository's ``data/sweeps/NAME.toml``. Any other sweep
    file (``smoke.toml``, a copy elsewhere) writes into the git-ignored ``scratch/``, so it can
    neither add untracked files to ``reports/`` nor overwrite a committed result.
    """
    from supercav.runner.nbparams import SCRATCH_DIR, repo_root
    from supercav.studies.sweep_report import SWEEPS

    root = repo_root() if root is None else Path(root)
    own = root / "data" / "sweeps" / f"{sweep.name}.toml"
    with contextlib.suppress(OSError):
        if sweep.name in SWEEPS and Path(sweep.path).resolve() == own.resolve():
            return root / "reports" / "sweeps" / sweep.name
    return root / SCRATCH_DIR / "sweeps" / sweep.name


# --------------------------------------------------------------------------------------
# a Dask scheduler, in bounded time
# --------------------------------------------------------------------------------------
def parse_scheduler_address(address: str) -> tuple[str, str, int]:
    """``(tcp://HOST:PORT, HOST, PORT)`` of a ``--scheduler`` value, checked (no network).

    ``HOST:PORT`` is read as tcp; IPv6 hosts go in brackets (``tcp://[::1]:8786``).

    Raises
    ------
    SchedulerError
        For another scheme, a missing host, a port that is not an integer in [1, 65535].

    Examples
    --------
    >>> parse_scheduler_address("127.0.0.1:8786")
    ('tcp://127.0.0.1:8786', '127.0.0.1', 8786)
    """
    expected = "expected tcp://HOST:PORT, e.g. tcp://10.0.0.1:8786"
    if not isinstance(address, str) or not address.strip():
        raise SchedulerError(f"--scheduler {address!r}: {expected}")
    text = address.strip()
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme.lower() != "tcp":
        raise SchedulerError(f"--scheduler {address}: scheme {scheme + '://'!r} is not supported; "
                             f"{expected} (the scheduler's port, not its dashboard)")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host or host in ("[]",):
        raise SchedulerError(f"--scheduler {address}: {expected}")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise SchedulerError(f"--scheduler {address}: port {port_text!r} is not an integer in "
                             f"[1, 65535]; {expected}")
    if "/" in host or (":" in host and not (host.startswith("[") and host.endswith("]"))):
        raise SchedulerError(f"--scheduler {address}: host {host!r} is not a host name or "
                             f"address; {expected}")
    return f"tcp://{host}:{int(port_text)}", host.strip("[]"), int(port_text)


async def _identity(address: str, timeout: float) -> Any:
    """The scheduler's ``identity`` answer (distributed's own comm and handshake)."""
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def scheduler_identity(address: str, timeout: float = None) -> dict:
    """Ask a Dask scheduler who it is; the whole exchange is bounded by ``timeout`` s.

    A plain TCP connection first (a refused or unrouted address fails at once), then
    distributed's handshake and an ``identity`` request under one deadline: a silent
    listener, an HTTP server or an endpoint answering junk cannot hang or crash the caller.

    Returns
    -------
    dict
        The scheduler's identity (``n_workers``, ``total_threads``, ...).

    Raises
    ------
    SchedulerError
        One line naming the address and what happened.
    """
    import asyncio
    import socket

    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    url, host, port = parse_scheduler_address(address)
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        why = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else (
            (exc.strerror or str(exc)).lower())
        raise SchedulerError(f"scheduler {url} is unreachable ({why})") from None
    hint = "is it the scheduler's port, not its dashboard or another service?"
    try:
        info = asyncio.run(asyncio.wait_for(_identity(url, timeout), timeout))
    except (TimeoutError, asyncio.TimeoutError):
        raise SchedulerError(f"scheduler {url} does not answer as a Dask scheduler (no answer to "
                             f"distributed's handshake within {timeout:g} s; {hint})") from None
    except (Exception, asyncio.CancelledError) as exc:  # noqa: BLE001 - junk can raise anything
        text = str(exc).splitlines()[0][:100] if str(exc) else "no message"
        raise SchedulerError(f"scheduler {url} does not answer as a Dask scheduler (its answer is "
                             f"not distributed's protocol: {type(exc).__name__}: {text}; "
                             f"{hint})") from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        what = info.get("type") if isinstance(info, dict) else type(info).__name__
        raise SchedulerError(f"scheduler {url} answers, but as {str(what)[:40]!r}, not as a Dask "
                             "scheduler")
    return info


def connect_scheduler(address: str, timeout: float | None = None, worker_wait: float | None = None,
                      log: Callable[[str], None] | None = None):
    """A ``distributed.Client`` on a running scheduler with at least one worker.

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (``host:port`` is read as tcp).
    timeout : float, optional
        Seconds for each exchange with the scheduler (default :data:`SCHEDULER_TIMEOUT_S`).
    worker_wait : float, optional
        Seconds to wait for a first worker (default :data:`WORKER_WAIT_S`); saying so first.
    log : callable, optional
        Receives the "waiting" line (default: stderr).

    Raises
    ------
    SchedulerError
        Within about ``timeout + worker_wait`` s: a malformed address, nothing listening, not
        a Dask scheduler, no worker after ``worker_wait`` s, a failed client connection.
    """
    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    worker_wait = WORKER_WAIT_S if worker_wait is None else worker_wait
    log = log or _stderr
    url = parse_scheduler_address(address)[0]
    info = scheduler_identity(url, timeout)
    if info.get("n_workers", 0) < 1:
        log(f"waiting up to {worker_wait:g} s for a worker to join the scheduler at {url} "
            "(it has none)")
        deadline = time.monotonic() + worker_wait
        while info.get("n_workers", 0) < 1 and time.monotonic() < deadline:
            time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))
            info = scheduler_identity(url, timeout)
        if info.get("n_workers", 0) < 1:
            raise SchedulerError(
                f"scheduler {url} has no workers (found {info.get('n_workers', 0)} workers, "
                f"{info.get('total_threads', 0)} threads after waiting {worker_wait:g} s); start "
                f"some with: dask worker {url} --nthreads 1")
    import distributed  # after the checks: an unreachable address is refused without it

    try:
        return distributed.Client(url, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:  # noqa: BLE001
        raise SchedulerError(f"scheduler {url}: the client could not connect ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0][:120] if str(exc) else 'no answer'})") from None


# --------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------
_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_blas_children():
    """Child processes started inside get one BLAS thread each (N workers on N cores)."""
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    os.environ.update({k: "1" for k in _BLAS_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def pool_size(requested: int | None, n_todo: int, cpus: int | None = None) -> tuple[int, str | None]:
    """Workers of the process pool, and a note when ``requested`` was capped.

    At most :data:`MAX_WORKERS_PER_CPU` per CPU (the tasks are CPU-bound: more only costs
    memory) and never more than the tasks to run. ``requested`` None: one per CPU.

    Examples
    --------
    >>> pool_size(64, 1000, cpus=2)
    (4, '--workers 64 capped to 4 (at most 2 per CPU; this machine has 2)')
    >>> pool_size(8, 3, cpus=2)
    (3, '--workers 8 capped to 3 (only 3 tasks to run)')
    """
    cpus = cpus or os.cpu_count() or 1
    n = requested if requested else cpus
    note = None
    if n > MAX_WORKERS_PER_CPU * cpus:
        n = MAX_WORKERS_PER_CPU * cpus
        note = f"--workers {requested} capped to {n} (at most {MAX_WORKERS_PER_CPU} per CPU; " \
               f"this machine has {cpus})"
    if 0 < n_todo < n:
        n = n_todo
        if requested:
            note = f"--workers {requested} capped to {n} (only {n_todo} tasks to run)"
    return max(1, n), note


class _Stop:
    """SIGINT, SIGTERM and SIGHUP counted instead of raised (main thread only).

    ``raise_at``: the count at which the handler raises KeyboardInterrupt (None: never), so
    that a serial task stops at the first signal while a pool's loop just reads the count.
    """

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self.count = 0
        self.raise_at: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> "_Stop":
        import threading

        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                signum = getattr(signal, name)
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.raise_at is not None and self.count >= self.raise_at:
            raise KeyboardInterrupt(f"signal {signum}")

    @contextlib.contextmanager
    def raising_at(self, count: int | None) -> Iterator[None]:
        previous, self.raise_at = self.raise_at, count
        try:
            if count is not None and self.count >= count:
                raise KeyboardInterrupt("signal received")
            yield
        finally:
            self.raise_at = previous


class _WriteFailed(Exception):
    """Writing a shard or failure record failed (``error``: the OSError)."""

    def __init__(self, error: OSError) -> None:
        super().__init__(str(error))
        self.error = error


class _ExecutorBroken(Exception):
    """The pool or the cluster itself failed (not one task): recorded once."""


class _PoolBackend:
    """A ``ProcessPoolExecutor`` of spawned, warmed-up workers that ignore Ctrl-C."""

    def __init__(self, n: int, task: str) -> None:
        import multiprocessing

        self.executor = cf.ProcessPoolExecutor(
            max_workers=n, mp_context=multiprocessing.get_context("spawn"),
            initializer=_pool_worker_init, initargs=(task,))

    def submit(self, spec: TaskSpec, context: SweepContext) -> cf.Future:
        return self.executor.submit(execute_task, spec, context)

    @staticmethod
    @contextlib.contextmanager
    def spawning() -> Iterator[None]:
        """SIGINT blocked while tasks are submitted: the pool spawns its workers inside
        ``submit``, and a child inherits the blocked mask, so a Ctrl-C to the process group
        cannot reach a worker before its initializer ignores it (this process gets it when
        the block ends: pending, not lost)."""
        import threading

        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    @staticmethod
    def wait(pending: set, timeout: float) -> tuple[list, set]:
        done, pending = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return list(done), set(pending)

    @staticmethod
    def outcome(fut: cf.Future, spec: TaskSpec) -> dict | None:
        if fut.cancelled():
            return None
        try:
            return fut.result()
        except cf.BrokenExecutor as exc:  # a worker process died: the pool is gone
            raise _ExecutorBroken(f"the process pool broke ({type(exc).__name__}: a worker "
                                  "process died or was killed)") from None

    @staticmethod
    def cancel_queued(pending: set) -> set:
        """Cancel what has not started; return what is still running."""
        for fut in pending:
            fut.cancel()
        return {fut for fut in pending if not fut.cancelled()}

    def stop(self, futures: list) -> None:
        """Cancel every task and stop the workers at once (running tasks are lost)."""
        for fut in futures:
            fut.cancel()
        procs = list((getattr(self.executor, "_processes", None) or {}).values())
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.terminate()
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.join(2.0)
                if proc.is_alive():
                    proc.kill()
                    proc.join(2.0)

    def close(self, cancel: bool) -> None:
        self.executor.shutdown(wait=True, cancel_futures=cancel)


class _DaskBackend:
    """Tasks submitted to a ``distributed.Client`` (the workers warmed up first)."""

    def __init__(self, client, task: str) -> None:
        self.client = client
        client.run(_warm_up, task)  # on every worker before its first task, as in the pool

    def submit(self, spec: TaskSpec, context: SweepContext):
        return self.client.submit(execute_task, spec, context, pure=False,
                                  key=f"sweep-task-{spec.key}")

    @staticmethod
    def spawning() -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()  # the workers are the cluster's

    @staticmethod
    def wait(pending: set, timeout: float) -> tuple[list, set]:
        done = [fut for fut in pending if fut.done()]
        if not done:
            time.sleep(timeout)
            done = [fut for fut in pending if fut.done()]
        return done, pending - set(done)

    @staticmethod
    def outcome(fut, spec: TaskSpec) -> dict | None:
        from distributed.scheduler import KilledWorker

        if fut.cancelled():
            return None
        try:
            return fut.result()
        except KilledWorker as exc:  # this task killed workers: a failure of the task
            return {"key": spec.key, "spec": spec.as_dict(), "status": "failed", "rows": [],
                    "error": f"{type(exc).__name__}: {exc} (worker lost)",
                    "seconds": float("nan"), "pid": None}
        except Exception as exc:  # noqa: BLE001 - the cluster itself (scheduler lost, ...)
            raise _ExecutorBroken(f"the Dask cluster failed ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None

    def cancel_queued(self, pending: set) -> set:
        processing = set()
        with contextlib.suppress(Exception):
            processing = {k for keys in self.client.processing().values() for k in keys}
        queued = [fut for fut in pending if fut.key not in processing]
        if queued:
            self.client.cancel(queued)
        return {fut for fut in pending if fut.key in processing}

    def stop(self, futures: list) -> None:
        """Cancel every task, running ones too (the workers are the cluster's, not ours)."""
        with contextlib.suppress(Exception):
            self.client.cancel(futures, force=True)

    def close(self, cancel: bool) -> None:
        pass


@dataclass
class SweepSummary:
    """What one run of a sweep did."""

    name: str
    n_tasks: int
    n_reused: int
    n_ran: int
    n_failed: int
    failed: list[dict] = field(default_factory=list)
    interrupted: bool = False
    executor: str = ""
    seconds: float = 0.0
    task_seconds: list[float] = field(default_factory=list)
    results: Path | None = None
    n_done: int = 0
    rejected: list[Rejected] = field(default_factory=list)
    stale_failed: int = 0
    broken: str | None = None  # the pool or cluster failed (once, not per task)
    write_error: str | None = None  # a shard or table could not be written (disk full, ...)
    collect_interrupted: bool = False
    out_dir: Path | None = None

    @property
    def exit_code(self) -> int:
        if self.write_error:
            return EXIT_FAILED
        if self.interrupted:
            return EXIT_INTERRUPTED
        return EXIT_FAILED if (self.n_failed or self.broken) else EXIT_OK

    def text(self) -> str:
        if self.write_error:
            return f"error: {self.write_error}"
        lines = [f"sweep {self.name}: {self.n_tasks} tasks, {self.n_reused} reused from shards, "
                 f"{self.n_ran} ran ({self.executor}), {self.n_failed} failed, {self.seconds:.1f} s"]
        ts = sorted(t for t in self.task_seconds if math.isfinite(t))  # NaN: a lost worker
        if ts:
            lines.append(f"  task wall time: mean {sum(ts) / len(ts):.3g} s, median "
                         f"{ts[len(ts) // 2]:.3g} s, max {ts[-1]:.3g} s")
        for r in self.rejected[:10]:
            lines.append(f"  moved aside {r.path} -> {r.moved_to} ({r.reason}); its task runs again")
        if len(self.rejected) > 10:
            lines.append(f"  ... and {len(self.rejected) - 10} more files moved aside into rejected/")
        for f in self.failed:
            lines.append(f"  FAILED {_short(f['key'])} {f['spec']}: {f['error'].splitlines()[0]}")
        if self.broken:
            lines.append(f"  {self.broken}; the {self.n_tasks - self.n_done} unfinished tasks are "
                         f"not recorded as failures; rerun the same command to resume (the "
                         f"{self.n_done} finished tasks are kept)")
        if self.collect_interrupted:
            lines.append("  interrupted while writing the tables: the shards are kept; rerun, or "
                         "run with --collect")
        elif self.interrupted:
            lines.append("  interrupted: finished tasks are kept in shards; rerun to resume")
        elif self.results is not None:
            lines.append(f"  wrote {self.results}")
        else:
            missing = self.n_tasks - self.n_done
            why = f"{self.n_failed} failed" if self.n_failed else f"{missing} tasks not run yet"
            lines.append(f"  results.csv not written ({why}; the {self.n_done} finished tasks are in "
                         "results_partial.csv); rerun to run the rest")
        return "\n".join(lines)


def _progress(total: int, name: str, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=f"sweep {name}", unit="task", disable=quiet, file=sys.stderr,
                smoothing=0.1, dynamic_ncols=True)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _write_error(exc: OSError, store: ShardStore, n_done: int) -> str:
    where = exc.filename or store.root
    return (f"cannot write {where} ({exc.strerror or exc}); the {n_done} finished tasks are kept "
            f"in {store.shards}; free some space (or fix the cause) and rerun the same command "
            "to resume")


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int | None = None,
              scheduler: str | None = None, client=None, quiet: bool = False,
              log: Callable[[str], None] | None = None,
              interrupt_grace: float | None = None) -> SweepSummary:
    """Run the missing tasks of a sweep and, when all are done, write ``results.csv``.

    Parameters
    ----------
    sweep : Sweep
        From :func:`load_sweep`.
    out_dir : path
        Output directory (created).
    workers : int, optional
        0: serially in this process; N >= 1: a process pool of N (default ``os.cpu_count()``),
        capped by :func:`pool_size`.
    scheduler : str, optional
        Address of a running Dask scheduler (instead of ``workers``).
    client : distributed.Client, optional
        An existing client (e.g. on a ``LocalCluster``), instead of ``scheduler``.
    quiet : bool
        No progress bar.
    log : callable, optional
        Receives notes (capped workers, the interrupt); default stderr.
    interrupt_grace : float, optional
        Seconds the running tasks get to finish after a first Ctrl-C / SIGTERM (default
        :data:`INTERRUPT_GRACE_S`).

    Returns
    -------
    SweepSummary
        ``exit_code`` 0 (all done), 1 (some failed, the pool broke, or a write failed) or 130
        (interrupted).

    Raises
    ------
    OutDirError
        If the output folder cannot be created (before any task runs).
    """
    log = log or _stderr
    grace = INTERRUPT_GRACE_S if interrupt_grace is None else interrupt_grace
    started = _utc_now()
    t0 = time.perf_counter()
    own_client = None
    if scheduler is not None and client is None:
        client = own_client = connect_scheduler(scheduler, log=log)  # before anything is written
    store = ShardStore(out_dir)
    try:
        store.create()
        try:
            scan = store.scan(sweep)
        except OSError as exc:
            raise OutDirError(exc.errno, f"--out {store.root}: cannot move a bad shard aside "
                              f"({exc.strerror or exc}: {exc.filename})") from None
    except OutDirError:
        if own_client is not None:
            own_client.close()
        raise
    todo = [s for s in sweep.tasks if s.key not in scan.shards]
    summary = SweepSummary(sweep.name, len(sweep.tasks), len(sweep.tasks) - len(todo), 0, 0,
                           rejected=scan.rejected, stale_failed=scan.stale_failed,
                           out_dir=store.root)
    bar = None

    def record(outcome: dict) -> None:
        try:
            store.write(outcome)
        except OSError as exc:
            raise _WriteFailed(exc) from exc
        summary.n_ran += 1
        summary.task_seconds.append(outcome["seconds"])
        if outcome["status"] == "ok":
            scan.shards[outcome["key"]] = outcome
            scan.failed.pop(outcome["key"], None)
        else:
            scan.failed[outcome["key"]] = outcome
            summary.n_failed += 1
            summary.failed.append(outcome)
        bar.update(1)

    with _Stop() as stop:
        try:
            if client is not None:
                n_workers = len(client.scheduler_info()["workers"])
                summary.executor = (f"dask {client.scheduler.address}, {n_workers} "
                                    f"worker{'' if n_workers == 1 else 's'}")
                backend = _DaskBackend(client, sweep.task) if todo else None  # warm-up before the bar starts
            elif workers == 0:
                summary.executor = "serial"
                backend = None
            else:
                n, note = pool_size(workers, len(todo))
                if note:
                    log(f"note: {note}")
                summary.executor = f"process pool of {n}"
                backend = None
                if todo:
                    with _single_threaded_blas_children():
                        backend = _PoolBackend(n, sweep.task)
            bar = _progress(len(todo), sweep.name, quiet)
            if backend is None:
                _warm_up(sweep.task)
                for spec in todo:
                    with stop.raising_at(1):  # a serial task stops at the first signal
                        outcome = execute_task(spec, sweep.context)
                    record(outcome)
                    if stop.count:
                        raise KeyboardInterrupt
            else:
                _run_backend(backend, todo, sweep.context, record, stop, grace, summary, log)
        except KeyboardInterrupt:
            summary.interrupted = True
        except _WriteFailed as exc:  # a shard could not be written (a full disk, ...)
            summary.write_error = _write_error(exc.error, store, len(scan.shards))
        finally:
            if bar is not None:
                bar.close()
            if own_client is not None:
                with contextlib.suppress(Exception):
                    own_client.close(timeout=SCHEDULER_TIMEOUT_S)
        summary.interrupted = summary.interrupted or stop.count > 0
        summary.seconds = time.perf_counter() - t0
        try:  # one more signal (after a first) stops the bookkeeping too (atomic files)
            with stop.raising_at(max(2, stop.count + 1)):
                collect(sweep, out_dir, summary, started, scan=scan)
        except KeyboardInterrupt:
            summary.collect_interrupted = True
        except OSError as exc:
            summary.write_error = summary.write_error or _write_error(exc, store, len(scan.shards))
        summary.interrupted = summary.interrupted or stop.count > 0  # also during the bookkeeping
    return summary


def _run_backend(backend, todo: Sequence[TaskSpec], context: SweepContext,
                 record: Callable[[dict], None], stop: _Stop, grace: float,
                 summary: SweepSummary, log: Callable[[str], None]) -> None:
    """Submit every task, record each outcome as it arrives, and stop as the signals say.

    First signal: cancel what has not started, give the running tasks ``grace`` s (their
    shards are written as they finish), then stop the workers. Second signal: stop the
    workers at once. The pool or cluster failing is recorded once (:class:`_ExecutorBroken`).
    Any exception (a full disk) stops the workers at once as well.
    """
    with backend.spawning():
        futures = {backend.submit(spec, context): spec for spec in todo}
    order = {spec.key: i for i, spec in enumerate(todo)}
    pending = set(futures)
    deadline = None
    finished = False
    try:
        while pending:
            done, pending = backend.wait(pending, 0.2)
            for fut in sorted(done, key=lambda f: order[futures[f].key]):
                try:
                    outcome = backend.outcome(fut, futures[fut])
                except _ExecutorBroken as exc:
                    if not stop.count:  # a kill of the whole group is an interrupt, not a break
                        summary.broken = str(exc)
                    pending = set()
                    break
                if outcome is not None:
                    record(outcome)
            if summary.broken:
                break
            if stop.count and deadline is None:
                pending = backend.cancel_queued(pending)
                deadline = time.monotonic() + grace
                if pending:
                    log(f"\ninterrupted: queued tasks cancelled; waiting up to {grace:g} s for the "
                        f"{len(pending)} running task(s) to finish (interrupt again to stop them now)")
            if pending and (stop.count >= 2 or (deadline is not None and time.monotonic() > deadline)):
                break
        finished = not pending and not summary.broken and not stop.count
    finally:
        if not finished:
            backend.stop(list(futures))
        backend.close(cancel=not finished)


def collect(sweep: Sweep, out_dir: str | Path, summary: SweepSummary | None = None,
            started: str | None = None, scan: Scan | None = None) -> SweepSummary:
    """Write the table and ``manifest.json`` from the shards (run nothing).

    ``results.csv`` only when every task is done; ``results_partial.csv`` (the finished tasks)
    otherwise, so that an incomplete table is never taken for the whole sweep. Called at the
    end of every run; on its own (``--collect``) after a run that was killed. Shards and
    failure records are checked (:meth:`ShardStore.scan`) unless ``scan`` holds them already.
    """
    store = ShardStore(out_dir)
    if scan is None:
        scan = store.scan(sweep)
    done = scan.shards
    if summary is None:
        summary = SweepSummary(sweep.name, len(sweep.tasks), sum(s.key in done for s in sweep.tasks),
                               0, 0, executor="collect only (no tasks run)", rejected=scan.rejected,
                               stale_failed=scan.stale_failed, out_dir=store.root)
        summary.n_failed = len(scan.failed)
    complete = all(s.key in done for s in sweep.tasks)
    full, partial = Path(out_dir) / "results.csv", Path(out_dir) / "results_partial.csv"
    finished = [s for s in sweep.tasks if s.key in done]
    summary.n_done = len(finished)
    path, stale = (full, partial) if complete else (partial, full)
    with contextlib.suppress(FileNotFoundError):
        stale.unlink()
    if finished:
        df = results_table(finished, done)
        _atomic_write(path, df.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))
    if complete:
        summary.results = path
    _write_manifest(sweep, store, summary, started or _utc_now(), complete, scan)
    return summary


def _write_manifest(sweep: Sweep, store: ShardStore, summary: SweepSummary, started: str,
                    complete: bool, scan: Scan) -> None:
    """``manifest.json``: the sweep, its inputs, when it ran, how long its tasks took.

    ``failed`` lists the failure records of this sweep's tasks that have no shard (a record
    of a task that has since succeeded, or of another sweep's task, is not listed).
    """
    secs = [scan.shards[spec.key]["seconds"] for spec in sweep.tasks if spec.key in scan.shards]
    failed = [{"key": _short(spec.key), "error": scan.failed[spec.key]["error"].splitlines()[0]}
              for spec in sorted(sweep.tasks, key=lambda s: s.key) if spec.key in scan.failed]
    manifest = {
        "sweep": sweep.name, "description": sweep.description,
        "sweep_file": Path(sweep.path).as_posix() if not Path(sweep.path).is_absolute() else Path(sweep.path).name,
        "sweep_file_sha256": sweep.file_sha256, "task": sweep.task,
        "scenario_file": sweep.context.scenario_file, "vehicle_file": sweep.context.vehicle_file,
        "inputs_fingerprint": sweep.context.fingerprint, "seed": sweep.seed,
        "n_tasks": len(sweep.tasks), "n_done": sum(s.key in scan.shards for s in sweep.tasks),
        "complete": complete, "failed": failed,
        "last_run": {"started_utc": started, "finished_utc": _utc_now(), "executor": summary.executor,
                     "ran": summary.n_ran, "reused": summary.n_reused,
                     "wall_seconds": round(summary.seconds, 3), "interrupted": summary.interrupted},
        "task_seconds": ({"sum": round(sum(secs), 3), "mean": round(sum(secs) / len(secs), 4),
                          "max": round(max(secs), 4), "n": len(secs)} if secs else None),
    }
    if summary.broken:
        manifest["last_run"]["broken"] = summary.broken
    if summary.rejected:
        manifest["last_run"]["moved_aside"] = [asdict(r) for r in summary.rejected]
    _atomic_write(store.root / "manifest.json", json.dumps(manifest, indent=1) + "\n")


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------
def _workers(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not 0 <= v <= 600:
        raise argparse.ArgumentTypeError(f"expected a number of seconds in [0, 600], got {text!r}")
    return v


def build_parser(prog: str = "python -m supercav sweep") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog, description="Run a parameter sweep (resumable; see supercav.runner.sweep).",
        epilog="Exit codes: 0 all tasks done, 1 some tasks failed (listed), the pool broke or a "
               "write failed (a rerun resumes), 2 bad input (sweep file, option, --out, "
               "unreachable scheduler or one without workers, estimate above the limit), "
               "130 interrupted.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file, e.g. data/sweeps/smoke.toml")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_workers, default=None, metavar="N",
                       help="local process pool of N workers (default: one per CPU; at most "
                            f"{MAX_WORKERS_PER_CPU} per CPU and one per task); 0 runs serially "
                            "in this process")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--worker-wait", type=_seconds, default=WORKER_WAIT_S, metavar="SECONDS",
                   help="with --scheduler: how long to wait for a first worker "
                        f"(default {WORKER_WAIT_S:g})")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default reports/sweeps/NAME for the committed sweeps, "
                        "scratch/sweeps/NAME for any other sweep file)")
    p.add_argument("--allow-long", action="store_true",
                   help=f"run even if the estimate is above {_duration(MAX_SWEEP_ESTIMATED_S)} of task "
                        f"time in all or {_duration(MAX_TASK_ESTIMATED_S)} for one task")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar, no estimate and no summary on success")
    p.add_argument("--collect", action="store_true",
                   help="run nothing: write results(_partial).csv and manifest.json from the shards "
                        "(e.g. after a run was killed)")
    return p


def main(argv: Sequence[str] | None = None, prog: str = "python -m supercav sweep") -> int:
    """``python -m supercav sweep``; returns the exit code.

    Every check that can refuse the run (the sweep file, ``--out``, the cost estimate, the
    scheduler and its workers) comes before anything is written. Ctrl-C before the tasks
    start (while the sweep file is read or the scheduler asked) is one line, exit 130.
    """
    args = build_parser(prog).parse_args(list(argv) if argv is not None else None)
    try:
        return _main(args)
    except KeyboardInterrupt:
        _stderr("error: interrupted; nothing is half-written (every file is written atomically)")
        return EXIT_INTERRUPTED


def _main(args: argparse.Namespace) -> int:
    if args.scheduler is not None:
        try:
            parse_scheduler_address(args.scheduler)  # no network: a typo is refused at once
        except SchedulerError as exc:
            _stderr(f"error: {exc}")
            return EXIT_BAD_INPUT
    try:
        sweep = load_sweep(args.sweep_file)
    except ParameterError as exc:
        _stderr(f"error: {exc}")
        return EXIT_BAD_INPUT
    out = default_out_dir(sweep) if args.out is None else Path(args.out).expanduser()
    problem = out_dir_problem(out)
    if problem:
        _stderr(f"error: {problem}")
        return EXIT_BAD_INPUT
    if args.collect:
        if not ShardStore(out).shards.is_dir():
            _stderr(f"error: {out}: no shards to collect")
            return EXIT_BAD_INPUT
        try:
            summary = collect(sweep, out)
        except OSError as exc:
            _stderr(f"error: {_write_error(exc, ShardStore(out), 0)}")
            return EXIT_FAILED
        print(summary.text().replace("0 ran (collect only (no tasks run))", "none run (--collect)"))
        return EXIT_OK
    estimate = estimate_sweep(sweep)
    too_long = cost_problem(estimate)
    if too_long and not args.allow_long:
        _stderr(f"error: {sweep.path}: {too_long}: {estimate.text()}; pass --allow-long to run it "
                "anyway, or use fewer tasks, trials or samples")
        return EXIT_BAD_INPUT
    client = None
    if args.scheduler is not None:
        try:
            client = connect_scheduler(args.scheduler, worker_wait=args.worker_wait)
        except SchedulerError as exc:
            _stderr(f"error: {exc}")
            return EXIT_BAD_INPUT
    if not args.quiet:
        n = len(client.scheduler_info()["workers"]) if client is not None else (
            0 if args.workers == 0 else pool_size(args.workers, len(sweep.tasks))[0])
        _stderr(f"estimate: {estimate.text(n)}" + (" (--allow-long)" if too_long else ""))
    try:
        summary = run_sweep(sweep, out, workers=args.workers, client=client, quiet=args.quiet)
    except OutDirError as exc:
        _stderr(f"error: {exc.strerror}")
        return EXIT_BAD_INPUT
    finally:
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=SCHEDULER_TIMEOUT_S)
    if summary.exit_code != EXIT_OK or not args.quiet:
        print(summary.text(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code
