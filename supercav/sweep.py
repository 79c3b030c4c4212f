"""Parameter sweeps: ``python -m supercav sweep data/sweeps/NAME.toml [--workers N | --scheduler
ADDRESS] [--out DIR] [--quiet]``.

A sweep is a list of small, picklable, hashable :class:`TaskSpec` (task kind, model variant,
method, condition, replicate, seed and the scenario overrides), each run by a pure task
function of :mod:`supercav.sweep_tasks` that returns result rows. The same function runs

* serially in this process (``--workers 0``),
* on a :class:`concurrent.futures.ProcessPoolExecutor` (``--workers N``; the default, with
  ``N = os.cpu_count()``), or
* on a running Dask cluster through ``distributed.Client(address).get_executor()``
  (``--scheduler tcp://host:8786``).

No scheduling of our own: every executor is a :class:`concurrent.futures.Executor`, and
results are collected with :func:`concurrent.futures.as_completed`.

Resumable output (``OUT`` = ``--out``, default ``reports/sweeps/NAME``)::

    OUT/shards/<key>.json   rows of one finished task; <key> = SHA-256 of its spec
    OUT/failed/<key>.json   the error of a task that raised (retried by the next run)
    OUT/results.csv         all rows, in the sweep's task order (written when every task is done)
    OUT/results_partial.csv the rows of the finished tasks, while some are missing or failed
    OUT/manifest.json       what ran, when (UTC), where, how long; failed tasks

Each shard is written by the main process as its task completes, to a temporary file in the
same directory and then ``os.replace``-d into place, so an interrupted run (Ctrl-C, a killed
worker, a lost cluster) never leaves a half-written shard; a rerun runs only the tasks without
a shard. The key covers the task kind and its version, every parameter, the seed and the
SHA-256 of the scenario and vehicle files, so a changed input is never served from an old
shard.

Seeds derive from the sweep seed and the task spec (:func:`derive_seed`), never from the
order of execution: the table does not depend on the executor or the number of workers.

Sweep files (``data/sweeps/*.toml``) are validated strictly, like the scenarios: every axis
and fixed value states its reason, unknown keys and ill-typed values are errors that name the
file and key (exit code 2), and nothing is written before the whole file has been checked.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import datetime as _dt
import hashlib
import itertools
import json
import math
import os
import signal
import sys
import time
import tomllib
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from .params import ParameterError

__all__ = [
    "SweepSpecError", "SchedulerError", "SweepParam", "TaskKind", "TaskSpec", "SweepContext",
    "Sweep", "SweepSummary", "TASKS", "register_task", "load_sweep", "derive_seed",
    "execute_task", "ShardStore", "run_sweep", "collect", "connect_scheduler", "results_table",
    "build_parser", "main", "MAX_TASKS", "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
#: Largest number of tasks a sweep file may expand to (a typo in a grid must not mean a week).
MAX_TASKS = 50_000
#: Seconds allowed to reach a Dask scheduler before the address is reported unreachable.
SCHEDULER_TIMEOUT_S = 5.0
FLOAT_FORMAT = "%.12g"  # as supercav.report: byte-identical re-runs, rounding noise hidden
SPEC_FIELDS = ("task", "variant", "method", "condition", "replicate", "seed")


class SweepSpecError(ParameterError):
    """A sweep file is missing or invalid; the message names the file and the key."""


class SchedulerError(RuntimeError):
    """A Dask scheduler address is malformed or unreachable; the message names it."""


# --------------------------------------------------------------------------------------
# task kinds and their parameters
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepParam:
    """One parameter of a task kind, as a sweep file may set it.

    Parameters
    ----------
    name : str
        Key in ``[grid]`` or ``[fixed]``.
    kind : {"float", "int", "str"}
    unit : str or None
        Unit the file must state (``None``: a plain value such as a name or a count).
    default : object or callable
        Value when the file does not set it; a callable ``default(scenario)`` reads it from
        the scenario (so that the spec, and hence its key, holds the value used).
    check : callable, optional
        ``check(value) -> str | None``: what was expected, when the value is bad.
    doc : str
    """

    name: str
    kind: str
    unit: str | None
    default: Any
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


@dataclass(frozen=True)
class TaskKind:
    """A pure task function and the parameters it takes.

    ``function(spec, context) -> list[dict]``: rows of plain scalars (str, int, float,
    bool). ``version`` enters every task key: bump it when the function's output changes, so
    old shards are not reused. ``check(params, scenario)`` returns ``(name, what is wrong)``
    for a parameter combination the function cannot run (checked when the file is loaded).
    """

    name: str
    function: Callable[["TaskSpec", "SweepContext"], list[dict]]
    params: tuple[SweepParam, ...]
    version: int = 1
    doc: str = ""
    check: Callable[[dict, Any], tuple[str, str] | None] | None = None

    def param(self, name: str) -> SweepParam | None:
        return next((p for p in self.params if p.name == name), None)


TASKS: dict[str, TaskKind] = {}


def register_task(kind: TaskKind) -> TaskKind:
    """Add a task kind to :data:`TASKS` (the names a sweep file's ``task`` may use)."""
    TASKS[kind.name] = kind
    return kind


def _load_task_kinds() -> None:
    from . import sweep_tasks  # noqa: F401  (registers the task kinds)


def _warm_up() -> None:
    """Import the task kinds and the modules they use, so a task's time is its own work."""
    _load_task_kinds()
    from . import experiments, ilc, scenario  # noqa: F401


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


def _type_ok(kind: str, v: Any) -> bool:
    if kind == "float":
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "str":
        return isinstance(v, str)
    raise AssertionError(kind)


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


def _value(param: SweepParam, v: Any, key: str) -> Any:
    if not _type_ok(param.kind, v):
        raise SweepSpecError(f"{key}: expected {_KIND_TEXT[param.kind]}, got {type(v).__name__} {v!r}")
    v = float(v) if param.kind == "float" else v
    if param.check is not None:
        problem = param.check(v)
        if problem:
            raise SweepSpecError(f"{key}: expected {problem}, got {v!r}")
    return v


def _entry(raw: Any, param: SweepParam, key: str, listed: bool) -> list:
    """Values of one ``[grid]`` (listed) or ``[fixed]`` entry, checked."""
    vkey = "values" if listed else "value"
    allowed = {vkey, "reason"} | ({"unit"} if param.unit is not None else set())
    shape = "{ " + vkey + " = " + ("[...]" if listed else "...") + (
        f', unit = "{param.unit}"' if param.unit else "") + ', reason = "..." }'
    if not isinstance(raw, dict):
        raise SweepSpecError(f"{key}: expected an inline table {shape}, got {type(raw).__name__} {raw!r}")
    extra = sorted(set(raw) - allowed)
    if extra:
        raise SweepSpecError(f"{key}: unknown key '{extra[0]}' (allowed: {', '.join(sorted(allowed))})")
    for sub in sorted(allowed):
        if sub not in raw:
            raise SweepSpecError(f"{key}: missing '{sub}' (expected {shape})")
    if not isinstance(raw["reason"], str) or not raw["reason"].strip():
        raise SweepSpecError(f"{key}.reason: expected a non-empty string saying why")
    if param.unit is not None and raw["unit"] != param.unit:
        raise SweepSpecError(f"{key}.unit: expected \"{param.unit}\", got {raw['unit']!r}")
    if listed:
        values = raw["values"]
        if not isinstance(values, list) or not values:
            raise SweepSpecError(f"{key}.values: expected a non-empty list, got {values!r}")
        out = [_value(param, v, f"{key}.values[{i}]") for i, v in enumerate(values)]
        if len(set(out)) != len(out):
            raise SweepSpecError(f"{key}.values: expected distinct values, got {values!r}")
        return out
    return [_value(param, raw["value"], f"{key}.value")]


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
    from .nbparams import repo_root
    from .params import scenario_from_dict, vehicle_from_dict

    _load_task_kinds()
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
    extra = sorted(set(head) - set(SWEEP_KEYS))
    if extra:
        raise _err(where, f"[sweep]: unknown key '{extra[0]}'; expected one of: {', '.join(sorted(SWEEP_KEYS))}")
    for key, kind in SWEEP_KEYS.items():
        if key == "replicates" and key not in head:
            continue
        if key not in head:
            raise _err(where, f"[sweep].{key}: missing key (expected {_KIND_TEXT[kind]})")
        if not _type_ok(kind, head[key]):
            raise _err(where, f"[sweep].{key}: expected {_KIND_TEXT[kind]}, got "
                              f"{type(head[key]).__name__} {head[key]!r}")
    for key in ("name", "description", "scenario_file"):
        if not head[key].strip():
            raise _err(where, f"[sweep].{key}: expected a non-empty string")
    if not head["name"].replace("_", "").replace("-", "").isalnum():
        raise _err(where, f"[sweep].name: expected letters, digits, '_' or '-', got {head['name']!r}")
    if head["task"] not in TASKS:
        raise _err(where, f"[sweep].task: expected one of {', '.join(sorted(TASKS))}, got {head['task']!r}")
    if head["seed"] < 0:
        raise _err(where, f"[sweep].seed: expected an integer >= 0, got {head['seed']}")
    replicates = head.get("replicates", 1)
    if replicates < 1:
        raise _err(where, f"[sweep].replicates: expected an integer >= 1, got {replicates}")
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
    _load_task_kinds()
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
# shards
# --------------------------------------------------------------------------------------
def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same directory and a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class ShardStore:
    """The per-task result files of one sweep output directory."""

    def __init__(self, out_dir: str | Path):
        self.root = Path(out_dir)
        self.shards = self.root / "shards"
        self.failed = self.root / "failed"

    def create(self) -> None:
        self.shards.mkdir(parents=True, exist_ok=True)
        self.failed.mkdir(parents=True, exist_ok=True)

    def done(self) -> set[str]:
        """Keys with a complete shard (temporary files are ignored)."""
        if not self.shards.is_dir():
            return set()
        return {p.stem for p in self.shards.glob("*.json")}

    def read(self, key: str) -> dict:
        return json.loads((self.shards / f"{key}.json").read_text(encoding="utf-8"))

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


def _short(key: str) -> str:
    return key[:12]


def results_table(tasks: Iterable[TaskSpec], store: ShardStore):
    """All rows of these tasks (in the given order) as one DataFrame, spec columns first."""
    import pandas as pd

    records = []
    for spec in tasks:
        shard = store.read(spec.key)
        label = {"key": _short(spec.key), **spec.as_dict()}
        for row in shard["rows"]:
            clash = sorted(set(row) & set(label))
            if clash:
                raise ValueError(f"task {spec.task}: row column {clash[0]!r} repeats a spec field")
            records.append({**label, **row})
    df = pd.DataFrame.from_records(records)
    return df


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


def connect_scheduler(address: str, timeout: float = SCHEDULER_TIMEOUT_S):
    """A ``distributed.Client`` on a running scheduler, or :class:`SchedulerError` in ``timeout`` s.

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (``host:port`` is read as tcp).
    timeout : float
        Seconds to wait for the connection.
    """
    import distributed

    if not isinstance(address, str) or not address.strip():
        raise SchedulerError(f"scheduler address {address!r}: expected tcp://host:port")
    if "://" not in address:
        address = "tcp://" + address
    try:
        return distributed.Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"scheduler {address} is unreachable ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'no answer'} "
                             f"within {timeout:g} s)") from None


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

    @property
    def exit_code(self) -> int:
        if self.interrupted:
            return EXIT_INTERRUPTED
        return EXIT_FAILED if self.n_failed else EXIT_OK

    def text(self) -> str:
        lines = [f"sweep {self.name}: {self.n_tasks} tasks, {self.n_reused} reused from shards, "
                 f"{self.n_ran} ran ({self.executor}), {self.n_failed} failed, {self.seconds:.1f} s"]
        ts = sorted(t for t in self.task_seconds if math.isfinite(t))  # NaN: a lost worker
        if ts:
            lines.append(f"  task wall time: mean {sum(ts) / len(ts):.3g} s, median "
                         f"{ts[len(ts) // 2]:.3g} s, max {ts[-1]:.3g} s")
        for f in self.failed:
            lines.append(f"  FAILED {_short(f['key'])} {f['spec']}: {f['error'].splitlines()[0]}")
        if self.interrupted:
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


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int | None = None,
              scheduler: str | None = None, client=None, quiet: bool = False,
              log: Callable[[str], None] | None = None) -> SweepSummary:
    """Run the missing tasks of a sweep and, when all are done, write ``results.csv``.

    Parameters
    ----------
    sweep : Sweep
        From :func:`load_sweep`.
    out_dir : path
        Output directory (created).
    workers : int, optional
        0: serially in this process; N >= 1: a process pool of N (default ``os.cpu_count()``).
    scheduler : str, optional
        Address of a running Dask scheduler (instead of ``workers``).
    client : distributed.Client, optional
        An existing client (e.g. on a ``LocalCluster``), instead of ``scheduler``.
    quiet : bool
        No progress bar.

    Returns
    -------
    SweepSummary
        ``exit_code`` 0 (all done), 1 (some failed) or 130 (interrupted).
    """
    started = _utc_now()
    t0 = time.perf_counter()
    own_client = None
    if scheduler is not None and client is None:
        client = own_client = connect_scheduler(scheduler)  # before anything is written
    store = ShardStore(out_dir)
    store.create()
    done = store.done()
    todo = [s for s in sweep.tasks if s.key not in done]
    summary = SweepSummary(sweep.name, len(sweep.tasks), len(sweep.tasks) - len(todo), 0, 0)
    bar = _progress(len(todo), sweep.name, quiet)

    def record(outcome: dict) -> None:
        store.write(outcome)
        summary.n_ran += 1
        summary.task_seconds.append(outcome["seconds"])
        if outcome["status"] != "ok":
            summary.n_failed += 1
            summary.failed.append(outcome)
        bar.update(1)

    def lost(spec: TaskSpec, exc: BaseException) -> dict:  # the worker itself died or was lost
        return {"key": spec.key, "spec": spec.as_dict(), "status": "failed", "rows": [],
                "error": f"{type(exc).__name__}: {exc} (worker lost)", "seconds": float("nan"),
                "pid": None}

    try:
        if client is not None:
            summary.executor = f"dask {client.scheduler.address}, {len(client.scheduler_info()['workers'])} workers"
            executor_cm = client.get_executor(pure=False)
        elif workers == 0:
            summary.executor = "serial"
            executor_cm = None
        else:
            n = workers or os.cpu_count() or 1
            summary.executor = f"process pool of {n}"
            import multiprocessing

            executor_cm = None if not todo else cf.ProcessPoolExecutor(
                max_workers=n, mp_context=multiprocessing.get_context("spawn"), initializer=_warm_up)
        try:
            if executor_cm is None:
                _warm_up()
                for spec in todo:
                    record(execute_task(spec, sweep.context))
            else:
                with _single_threaded_blas_children():
                    futures = {executor_cm.submit(execute_task, spec, sweep.context): spec for spec in todo}
                    try:
                        for fut in cf.as_completed(futures):
                            try:
                                outcome = fut.result()
                            except Exception as exc:  # BrokenProcessPool, KilledWorker, ...
                                outcome = lost(futures[fut], exc)
                            record(outcome)
                    finally:
                        for fut in futures:
                            fut.cancel()
                        if isinstance(executor_cm, cf.ProcessPoolExecutor):
                            executor_cm.shutdown(wait=True, cancel_futures=True)
                        else:  # distributed's ClientExecutor
                            executor_cm.shutdown(wait=True)
        except KeyboardInterrupt:
            summary.interrupted = True
    finally:
        bar.close()
        if own_client is not None:
            own_client.close()
    summary.seconds = time.perf_counter() - t0
    collect(sweep, out_dir, summary, started)
    return summary


def collect(sweep: Sweep, out_dir: str | Path, summary: SweepSummary | None = None,
            started: str | None = None) -> SweepSummary:
    """Write the table and ``manifest.json`` from the shards (run nothing).

    ``results.csv`` only when every task is done; ``results_partial.csv`` (the finished tasks)
    otherwise, so that an incomplete table is never taken for the whole sweep. Called at the
    end of every run; on its own (``--collect``) after a run that was killed.
    """
    store = ShardStore(out_dir)
    done = store.done()
    if summary is None:
        summary = SweepSummary(sweep.name, len(sweep.tasks), sum(s.key in done for s in sweep.tasks),
                               0, 0, executor="collect only (no tasks run)")
        summary.n_failed = len(list(store.failed.glob("*.json"))) if store.failed.is_dir() else 0
    complete = all(s.key in done for s in sweep.tasks)
    full, partial = Path(out_dir) / "results.csv", Path(out_dir) / "results_partial.csv"
    finished = [s for s in sweep.tasks if s.key in done]
    summary.n_done = len(finished)
    path, stale = (full, partial) if complete else (partial, full)
    with contextlib.suppress(FileNotFoundError):
        stale.unlink()
    if finished:
        df = results_table(finished, store)
        _atomic_write(path, df.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))
    if complete:
        summary.results = path
    _write_manifest(sweep, store, summary, started or _utc_now(), complete)
    return summary


def _write_manifest(sweep: Sweep, store: ShardStore, summary: SweepSummary, started: str,
                    complete: bool) -> None:
    """``manifest.json``: the sweep, its inputs, when it ran, how long its tasks took."""
    done = store.done()
    secs = []
    for spec in sweep.tasks:
        if spec.key in done:
            secs.append(store.read(spec.key)["seconds"])
    failed = [{"key": _short(p.stem), "error": json.loads(p.read_text())["error"].splitlines()[0]}
              for p in sorted(store.failed.glob("*.json"))]
    manifest = {
        "sweep": sweep.name, "description": sweep.description,
        "sweep_file": Path(sweep.path).as_posix() if not Path(sweep.path).is_absolute() else Path(sweep.path).name,
        "sweep_file_sha256": sweep.file_sha256, "task": sweep.task,
        "scenario_file": sweep.context.scenario_file, "vehicle_file": sweep.context.vehicle_file,
        "inputs_fingerprint": sweep.context.fingerprint, "seed": sweep.seed,
        "n_tasks": len(sweep.tasks), "n_done": sum(s.key in done for s in sweep.tasks),
        "complete": complete, "failed": failed,
        "last_run": {"started_utc": started, "finished_utc": _utc_now(), "executor": summary.executor,
                     "ran": summary.n_ran, "reused": summary.n_reused,
                     "wall_seconds": round(summary.seconds, 3), "interrupted": summary.interrupted},
        "task_seconds": ({"sum": round(sum(secs), 3), "mean": round(sum(secs) / len(secs), 4),
                          "max": round(max(secs), 4), "n": len(secs)} if secs else None),
    }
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


def build_parser(prog: str = "python -m supercav sweep") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog, description="Run a parameter sweep (resumable; see supercav.sweep).",
        epilog="Exit codes: 0 all tasks done, 1 some tasks failed (listed), 2 bad input "
               "(sweep file, option, unreachable scheduler), 130 interrupted.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file, e.g. data/sweeps/smoke.toml")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_workers, default=None, metavar="N",
                       help="local process pool of N workers (default: one per CPU); 0 runs serially "
                            "in this process")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default reports/sweeps/NAME)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary on success")
    p.add_argument("--collect", action="store_true",
                   help="run nothing: write results(_partial).csv and manifest.json from the shards "
                        "(e.g. after a run was killed)")
    return p


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: Sequence[str] | None = None, prog: str = "python -m supercav sweep") -> int:
    """``python -m supercav sweep``; returns the exit code."""
    args = build_parser(prog).parse_args(list(argv) if argv is not None else None)
    try:
        sweep = load_sweep(args.sweep_file)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.out is None:
        from .nbparams import repo_root

        out = repo_root() / "reports" / "sweeps" / sweep.name
    else:
        out = Path(args.out)
    if args.collect:
        if not ShardStore(out).shards.is_dir():
            print(f"error: {out}: no shards to collect", file=sys.stderr)
            return EXIT_BAD_INPUT
        summary = collect(sweep, out)
        print(summary.text().replace("0 ran (collect only (no tasks run))", "none run (--collect)"))
        return EXIT_OK
    client = None
    if args.scheduler is not None:
        try:
            client = connect_scheduler(args.scheduler)
        except SchedulerError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    previous = signal.signal(signal.SIGTERM, _terminate)  # kill: finish the bookkeeping, as Ctrl-C
    try:
        summary = run_sweep(sweep, out, workers=args.workers, client=client, quiet=args.quiet)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if client is not None:
            client.close()
    if summary.exit_code != EXIT_OK or not args.quiet:
        print(summary.text(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code
