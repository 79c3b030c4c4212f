"""Parameter sweeps: ``python -m supercav sweep SWEEP.toml [--workers N | --scheduler ADDRESS]``.

A sweep file (``data/sweeps/*.toml``) expands into small picklable :class:`TaskSpec`, each run
by a pure task function of :mod:`supercav.studies.sweep_tasks`. One loop submits them to a
:class:`concurrent.futures.Executor`: in-process (``--workers 0``), a ``ProcessPoolExecutor``
(default) or a Dask cluster's ``Client.get_executor()`` (``--scheduler``); see
:mod:`supercav.runner.sweep_exec`. Output, in ``OUT`` (``--out``; default
``reports/sweeps/NAME`` for the committed sweeps, ``scratch/sweeps/NAME`` otherwise)::

    shards/<key>.json   rows of one finished task (key: SHA-256 of its spec, inputs included)
    failed/<key>.json   the error of a task that raised (run again by the next run)
    rejected/...        shards and failure records that failed their checks, moved aside
    results.csv         every row in task order (only when every task is done), else
    results_partial.csv the finished tasks' rows; manifest.json: what ran, when, inputs

Guarantees: bad input (sweep file, ``--out``, scheduler, a cost estimate above the limits
without ``--allow-long``) is one line naming file and key, exit 2, before anything is written.
Every file is written to a ``tempfile.mkstemp`` file in its folder and ``os.replace``-d, under
:func:`supercav.runner.publish.out_write_lock`. Every file read back is untrusted: no link
followed, size and nesting bounded, validated by one strict pydantic model against its task;
what fails is moved into ``OUT/rejected/`` (real folders only, never overwriting) and its task
runs again. Seeds derive from the spec, never the order: the table does not depend on the
executor. Exit codes: 0 done, 1 tasks failed / the pool broke / a write failed (a rerun
resumes), 2 bad input, 130 interrupted.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import hashlib
import itertools
import json
import math
import os
import stat
import sys
import tempfile
import time
import tomllib
import traceback
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Sequence

from pydantic import BaseModel, ConfigDict, StrictBool, StrictFloat, StrictInt, StrictStr

from supercav.studies.sweep_tasks import TASKS, SweepParam, TaskKind, register_task
from supercav.validation import Bound, Number, ValidationError, adapter, checked, errors, model
from supercav.vehicle.params import ParameterError

try:  # i24-publish: a shared flock, so that reproduce never exchanges reports/ mid-write
    from supercav.runner.publish import out_write_lock
except ImportError:  # pragma: no cover - until supercav.runner.publish lands
    def out_write_lock(out_dir):
        return contextlib.nullcontext()

__all__ = ["SweepSpecError", "SchedulerError", "OutDirError", "SweepParam", "TaskKind", "TaskSpec",
           "SweepContext", "Sweep", "SweepSummary", "Outcome", "TASKS", "register_task", "load_sweep",
           "derive_seed", "execute_task", "task_seconds", "estimate_text", "cost_problem", "scan",
           "collect", "results_table", "out_dir_problem", "default_out_dir", "run_sweep", "main",
           "MAX_TASKS"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
MAX_TASKS = 50_000  # a typo in a grid must not mean a week
MAX_TASK_ESTIMATED_S = 1800.0  # one task (the notebooks' limit)
MAX_SWEEP_ESTIMATED_S = 24 * 3600.0  # all tasks
MAX_SHARD_BYTES = 16 << 20  # a real shard is a few KB
FLOAT_FORMAT = "%.12g"  # as supercav.report.tables: byte-identical re-runs
SPEC_FIELDS = ("task", "variant", "method", "condition", "replicate", "seed")
SCRATCH_DIR = "scratch"


class SweepSpecError(ParameterError):
    """A sweep file is missing or invalid; the message names the file and the key."""


class SchedulerError(RuntimeError):
    """A Dask scheduler address is malformed, unreachable or has no workers; names it."""


class OutDirError(OSError):
    """The output folder cannot be used (exit 2); the message names the path."""


# ------------------------------------------------------------------------ task specs
def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class TaskSpec:
    """One task: kind, variant, method, condition (``"-"`` if none), replicate, seed, the
    other parameters sorted by name, the inputs' fingerprint and the kind's version."""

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
        return {**{k: getattr(self, k) for k in SPEC_FIELDS}, **dict(self.overrides)}

    @property
    def key(self) -> str:
        """SHA-256 (hex) of the whole spec: the name of its shard."""
        return hashlib.sha256(_canonical(asdict(self)).encode()).hexdigest()


@dataclass(frozen=True)
class SweepContext:
    """The scenario and vehicle files as text (a remote worker needs only the package)."""

    scenario_text: str
    vehicle_text: str
    scenario_file: str
    vehicle_file: str

    @property
    def fingerprint(self) -> str:
        h = hashlib.sha256()
        for text in (self.scenario_text, self.vehicle_text):
            h.update(hashlib.sha256(text.encode()).digest())
        return h.hexdigest()[:16]


def derive_seed(sweep_seed: int, task: str, variant: str, method: str, condition: str,
                replicate: int, overrides: Sequence[tuple[str, Any]]) -> int:
    """Seed of one task, in ``[0, 2**63)``: a hash of the sweep seed and the task's identity.

    >>> derive_seed(1, "t", "p", "-", "-", 0, [("dt", 0.01)]) == derive_seed(1, "t", "p", "-", "-", 1, [("dt", 0.01)])
    False
    """
    ident = _canonical([int(sweep_seed), task, variant, method, condition, int(replicate),
                        [list(kv) for kv in sorted(overrides)]])
    return int.from_bytes(hashlib.sha256(ident.encode()).digest()[:8], "big") >> 1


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


# ------------------------------------------------------------------------ sweep files
def _expect(what: str):
    return lambda v: None if v else what


_TEXT = Annotated[str, checked(lambda v: None if v.strip() else "a non-empty string")]
_HEAD = model("sweep", {
    "name": Annotated[_TEXT, checked(lambda v: None if v.replace("_", "").replace("-", "").isalnum()
                                     else "letters, digits, '_' or '-'")],
    "description": _TEXT,
    "task": Annotated[str, checked(lambda v: None if v in TASKS else f"one of {', '.join(sorted(TASKS))}")],
    "scenario_file": _TEXT, "seed": Annotated[int, Bound(ge=0)],
    "replicates": (Annotated[int, Bound(ge=1)], 1)})
_KINDS = {"float": Number, "int": int, "str": str}
_REASON = Annotated[str, checked(lambda v: None if v.strip() else "a non-empty string saying why")]


def _item(p: SweepParam) -> Any:
    return Annotated[_KINDS[p.kind], checked(p.check)] if p.check else _KINDS[p.kind]


def _entry(p: SweepParam, listed: bool) -> type:
    values = Annotated[list[_item(p)], Bound(min_length=1),
                       checked(lambda v: None if len(set(v)) == len(v) else "distinct values")]
    fields = {"values" if listed else "value": values if listed else _item(p), "reason": _REASON}
    if p.unit is not None:
        fields["unit"] = Literal[p.unit]
    return model(f"{p.name}_{'grid' if listed else 'fixed'}", fields)


def _file_model(kind: TaskKind) -> type:
    """``[sweep]``, ``[grid]``, ``[fixed]`` of a sweep file of ``kind`` (every key optional)."""
    tables = {sec: model(sec, {p.name: (_entry(p, sec == "grid"), None) for p in kind.params})
              for sec in ("grid", "fixed")}
    return model("sweep_file", {"sweep": dict, "grid": (tables["grid"], None),
                                "fixed": (tables["fixed"], None)})


def _issue_text(top: type, prefix: tuple, issue, message: str) -> str:
    """``[sec].key.sub[i]: expected ..., got ...`` for one pydantic issue."""
    loc = prefix + issue.loc
    key = f"[{loc[0]}]" + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc[1:])
    if issue.extra:
        for part in issue.loc[:-1]:  # the model the unknown key is in
            top = top.model_fields[part].annotation
        return f"{key}: unknown key; expected one of: {', '.join(top.model_fields)}"
    if issue.missing:
        return f"{key}: missing key"
    if issue.type == "check":
        return f"{key}: expected {issue.ctx['expected']}, got {issue.ctx['value']!r}"
    want = issue.ctx.get("expected") or message.replace("Input should be ", "")
    return f"{key}: expected {want}, got {type(issue.input).__name__} {issue.input!r}"


def _validate(top: type, data: Any, where: str, prefix: tuple = ()) -> Any:
    try:
        return top.model_validate(data)
    except ValidationError as exc:
        message = exc.errors(include_url=False)[0]["msg"]
        raise SweepSpecError(f"{where}: {_issue_text(top, prefix, errors(exc)[0], message)}") from None


def _read_text(path: Path, where: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepSpecError(f"{where}: {path} cannot be read ({exc.__class__.__name__}: {exc})") from None


def load_sweep(path: str | Path, root: str | Path | None = None) -> Sweep:
    """Read, validate and expand a sweep file.

    Parameters
    ----------
    path : path
        ``data/sweeps/NAME.toml``.
    root : path, optional
        Directory ``scenario_file`` is relative to (default: the repository root).

    Raises
    ------
    SweepSpecError
        One line naming the file and the key: an unknown section or key, a wrong type, a
        missing reason or unit, an invalid scenario, more than :data:`MAX_TASKS` tasks, or a
        combination the task kind rejects.
    """
    from supercav.paths import repo_root
    from supercav.vehicle.params import scenario_from_dict, vehicle_from_dict

    path, where = Path(path), str(path)
    root = repo_root() if root is None else Path(root)
    if not path.is_file():
        raise SweepSpecError(f"{where}: sweep file not found")
    raw_bytes = path.read_bytes()
    try:
        raw = tomllib.loads(raw_bytes.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepSpecError(f"{where}: not valid TOML ({exc})") from None
    if not isinstance(raw.get("sweep"), dict):
        raise SweepSpecError(f"{where}: [sweep]: missing section (expected a table)")
    head = _validate(_HEAD, raw["sweep"], where, ("sweep",))
    kind = TASKS[head.task]
    doc = _validate(_file_model(kind), raw, where)
    scen_text = _read_text(root / head.scenario_file, f"{where} [sweep].scenario_file")
    try:
        scenario = scenario_from_dict(tomllib.loads(scen_text), where=head.scenario_file)
        veh_rel = scenario.meta["vehicle_file"]
        veh_text = _read_text(root / veh_rel, f"{head.scenario_file} [meta].vehicle_file")
        vehicle_from_dict(tomllib.loads(veh_text), where=veh_rel)
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{where}: [sweep].scenario_file: not valid TOML ({exc})") from None
    except SweepSpecError:
        raise
    except ParameterError as exc:
        raise SweepSpecError(f"{where}: [sweep].scenario_file: {exc}") from None
    context = SweepContext(scen_text, veh_text, head.scenario_file, veh_rel)
    grid, fixed = ({k: v for k, v in (table or ()) if v is not None} for table in (doc.grid, doc.fixed))
    both = sorted(set(grid) & set(fixed))
    if both:
        raise SweepSpecError(f"{where}: [fixed].{both[0]}: also in [grid]; expected each parameter once")
    axes = []
    for p in kind.params:  # the task kind's order, whatever the file's
        if p.name in grid or p.name in fixed:
            axes.append((p.name, grid[p.name].values if p.name in grid else [fixed[p.name].value]))
            continue
        default = p.default(scenario) if callable(p.default) else p.default
        try:
            axes.append((p.name, [adapter(_item(p)).validate_python(default)]))
        except ValidationError as exc:
            raise SweepSpecError(f"{where}: default of {p.name}: expected {p.kind}, got {default!r} "
                                 f"({errors(exc)[0].type})") from None
    n_tasks = math.prod(len(v) for _, v in axes) * head.replicates
    if n_tasks > MAX_TASKS:
        raise SweepSpecError(f"{where}: [grid]: expected at most {MAX_TASKS} tasks, got {n_tasks}")
    tasks, names = [], [n for n, _ in axes]
    for combo in itertools.product(*(v for _, v in axes)):
        params = dict(zip(names, combo))
        problem = kind.check(params, scenario) if kind.check else None
        if problem:
            sec = "grid" if problem[0] in grid else "fixed" if problem[0] in fixed else "sweep"
            raise SweepSpecError(f"{where}: [{sec}].{problem[0]}: {problem[1]} (at {params})")
        variant, method, condition = (params.pop(k, "-") for k in ("variant", "method", "condition"))
        overrides = tuple(sorted(params.items()))
        for rep in range(head.replicates):
            seed = derive_seed(head.seed, kind.name, variant, method, condition, rep, overrides)
            tasks.append(TaskSpec(kind.name, variant, method, condition, rep, seed, overrides,
                                  context.fingerprint, kind.version))
    return Sweep(head.name, head.description, kind.name, where, head.seed, head.replicates,
                 tuple(tasks), context, tuple(raw.get("grid", {})),
                 hashlib.sha256(raw_bytes).hexdigest())


# ------------------------------------------------------------------------ one task
def _plain(v: Any) -> Any:
    """A plain JSON scalar (numpy scalars to Python)."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise TypeError(f"row values must be scalars, got {type(v).__name__} {v!r}")


def execute_task(spec: TaskSpec, context: SweepContext) -> dict:
    """Run one task; its outcome (``key, spec, status, rows, error, seconds, pid``), never raising
    for an error of the task itself."""
    t0 = time.perf_counter()
    try:
        rows = [{k: _plain(v) for k, v in row.items()} for row in TASKS[spec.task].function(spec, context)]
        status, error = "ok", None
    except Exception as exc:  # recorded per task; the sweep goes on
        rows, status = [], "failed"
        error = f"{type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=8)
    return {"key": spec.key, "spec": spec.as_dict(), "status": status, "rows": rows, "error": error,
            "seconds": time.perf_counter() - t0, "pid": os.getpid()}


# ------------------------------------------------------------------------ cost, before running
#: task kind -> (ILC runs of n_trials trials, dense N x N decompositions); others (2, 3).
TASK_WORK = {"design_point": (2, 2), "case2_draw": (1, 3), "prop1_search": (1, 3)}


def task_seconds(spec: TaskSpec) -> float | None:
    """Upper estimate of one task (s): ILC trials ~ N^2, decompositions ~ N^3 (fitted generously
    on a loaded 2-core machine); None for a kind without dt, horizon, n_trials.

    >>> spec = TaskSpec("design_point", "paper", "-", "-", 0, 1,
    ...                 (("dt", 0.001), ("horizon", 4.0), ("n_trials", 5000)), "x")
    >>> round(task_seconds(spec) / 3600, 1)
    6.8
    """
    if spec.task == "selftest":
        return float(spec.param("sleep_s"))
    try:
        n, trials = max(1, round(spec.param("horizon") / spec.param("dt"))), spec.param("n_trials")
    except KeyError:
        return None
    runs, decompositions = TASK_WORK.get(spec.task, (2, 3))
    return runs * trials * (5e-3 + 1.5e-7 * n ** 2) + decompositions * (1e-3 + 2e-9 * n ** 3)


def _duration(s: float) -> str:
    return f"{s:.3g} s" if s < 120 else f"{s / 60:.3g} min" if s < 7200 else f"{s / 3600:.3g} h"


def _estimate(sweep: Sweep) -> tuple[float, float, int]:
    secs = [task_seconds(spec) for spec in sweep.tasks]
    known = [s for s in secs if s is not None]
    return sum(known), max(known, default=0.0), len(secs) - len(known)


def estimate_text(sweep: Sweep, workers: int = 0) -> str:
    """One line: the estimated task time in all, on ``workers`` workers, the longest task."""
    total, longest, unknown = _estimate(sweep)
    on = f", about {_duration(total / workers)} on {workers} workers" if workers > 1 else ""
    none = f"; {unknown} task(s) without a cost model not counted" if unknown else ""
    return (f"{len(sweep.tasks)} tasks, at most about {_duration(total)} of task time in all{on}; "
            f"longest task {_duration(longest)}{none} (upper estimate)")


def cost_problem(sweep: Sweep) -> str | None:
    """Why a sweep is too long to start without ``--allow-long`` (None if it is not)."""
    total, longest, _ = _estimate(sweep)
    if longest > MAX_TASK_ESTIMATED_S:
        return f"one task is estimated at {_duration(longest)}, above the limit of " \
               f"{_duration(MAX_TASK_ESTIMATED_S)} per task"
    if total > MAX_SWEEP_ESTIMATED_S:
        return f"the tasks are estimated at {_duration(total)} in all, above the limit of " \
               f"{_duration(MAX_SWEEP_ESTIMATED_S)}"
    return None


# ------------------------------------------------------------------------ shards
_Scalar = StrictBool | StrictInt | StrictFloat | StrictStr | None


class Outcome(BaseModel):
    """A shard or failure record as read back: strict types, nothing extra (NaN allowed in rows)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    key: Annotated[str, Bound(pattern=r"^[0-9a-f]{64}$")]
    spec: dict[str, _Scalar]
    status: Literal["ok", "failed"]
    rows: list[dict[str, _Scalar]]
    error: str | None
    seconds: Annotated[float, checked(lambda s: "a duration >= 0" if s < 0 else None)]  # NaN: worker lost
    pid: StrictInt | None

    def problem(self, spec: TaskSpec) -> str | None:
        if self.spec != spec.as_dict() or self.key != spec.key:
            return "its spec or key is not the task's"
        if (self.status == "ok") != (self.error is None) or (self.status == "ok") != bool(self.rows):
            return "rows and error do not match its status (no rows, or an error with rows)"
        if (self.status == "ok") and not math.isfinite(self.seconds):
            return "seconds: expected a finite duration"
        if len({tuple(r) for r in self.rows}) > 1 or set(self.rows[0] if self.rows else ()) & {"key", *self.spec}:
            return "its rows have different columns, or a column repeats a spec field"
        return None


def _kind(v: Any) -> str:
    return "bool" if isinstance(v, bool) else "number" if isinstance(v, (int, float)) else "str"


def _atomic_write(path: Path, text: str) -> None:
    """Write via ``tempfile.mkstemp`` (O_EXCL, unpredictable name) in the same folder, fsync,
    ``os.replace`` (which replaces a link planted at ``path``, never writes through it)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _read_untrusted(path: Path) -> bytes:
    """A regular file's bytes, at most :data:`MAX_SHARD_BYTES`, no link followed."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_SHARD_BYTES:
            raise ValueError(f"not a regular file of at most {MAX_SHARD_BYTES} bytes")
        return fh.read(MAX_SHARD_BYTES + 1)


def _real_dir(path: Path, out: Path) -> Path:
    """``path`` (inside ``out``) created if missing; OutDirError unless it is a real folder."""
    with contextlib.suppress(FileExistsError):
        os.mkdir(path)
    if not stat.S_ISDIR(os.lstat(path).st_mode):
        raise OutDirError(f"--out {out}: {path} is a link or a file, not a folder")
    return path


def _move_aside(out: Path, path: Path, reason: str) -> dict:
    """Move a bad file into ``OUT/rejected/<folder>/`` (real folders) under a free name."""
    target_dir = _real_dir(_real_dir(out / "rejected", out) / path.parent.name, out)
    for n in itertools.count():
        target = target_dir / (path.name + (f".{n}" if n else ""))
        try:
            os.link(path, target, follow_symlinks=False)  # fails if the name is taken
            os.unlink(path)
        except FileExistsError:
            continue
        except OSError:  # a folder cannot be hard-linked
            if os.path.lexists(target):
                continue
            os.rename(path, target)
        break
    return {"path": path.relative_to(out).as_posix(), "reason": reason,
            "moved_to": target.relative_to(out).as_posix()}


@dataclass
class Scan:
    """Checked shards and failure records of one sweep (key -> Outcome), and what was moved."""

    shards: dict[str, Outcome] = field(default_factory=dict)
    failed: dict[str, Outcome] = field(default_factory=dict)
    rejected: list[dict] = field(default_factory=list)


def scan(sweep: Sweep, out_dir: str | Path) -> Scan:
    """Check the shards and failure records of ``sweep``'s tasks; move bad ones aside.

    A row value whose kind (number, bool, str; null fits any) differs from the kind most of the
    sweep's shards have in that column, or other columns, is a bad shard too. Files of other
    tasks are left alone; a failure record of a task that has a shard is removed.
    """
    out, tasks, found = Path(out_dir), {s.key: s for s in sweep.tasks}, Scan()
    bad = []
    for folder, status, into in (("shards", "ok", found.shards), ("failed", "failed", found.failed)):
        names = sorted(os.listdir(out / folder)) if (out / folder).is_dir() else []
        for name in names:
            key, path = name[:-5], out / folder / name
            if not name.endswith(".json") or key not in tasks:
                continue
            if status == "failed" and key in found.shards:
                path.unlink()
                continue
            try:  # pydantic's JSON parser bounds the nesting depth (no RecursionError)
                data = Outcome.model_validate_json(_read_untrusted(path))
                problem = data.problem(tasks[key]) or (None if data.status == status else "wrong status")
            except ValidationError as exc:
                e = exc.errors(include_url=False)[0]
                problem = f"{'.'.join(map(str, e['loc'])) or 'JSON'}: {e['msg']}"[:160]
            except (OSError, ValueError) as exc:
                problem = f"cannot be read ({exc})"[:160]
            if problem:
                bad.append((path, problem))
            else:
                into[key] = data
    kinds: dict[str, Counter] = {}
    columns = Counter(tuple(sorted(d.rows[0])) for d in found.shards.values())
    for d in found.shards.values():
        for row in d.rows:
            for k, v in row.items():
                if v is not None:
                    kinds.setdefault(k, Counter())[_kind(v)] += 1
    want = {k: c.most_common(1)[0][0] for k, c in kinds.items()}
    for key, d in list(found.shards.items()):
        wrong = [f"{k}: expected a {want[k]}, got {v!r}"[:120] for r in d.rows for k, v in r.items()
                 if v is not None and _kind(v) != want[k]]
        if tuple(sorted(d.rows[0])) != columns.most_common(1)[0][0]:
            wrong.insert(0, "its columns differ from the other shards'")
        if wrong:
            bad.append((out / "shards" / f"{key}.json", wrong[0]))
            del found.shards[key]
    found.rejected = [_move_aside(out, path, why) for path, why in bad]
    return found


def write_outcome(out_dir: Path, outcome: dict) -> None:
    """Record an outcome: a shard when it succeeded (its failure record removed), else a record."""
    name = f"{outcome['key']}.json"
    with out_write_lock(out_dir):
        _atomic_write(out_dir / ("shards" if outcome["status"] == "ok" else "failed") / name,
                      json.dumps(outcome, indent=1) + "\n")
        if outcome["status"] == "ok":
            with contextlib.suppress(FileNotFoundError):
                (out_dir / "failed" / name).unlink()


def results_table(tasks: Sequence[TaskSpec], shards: dict[str, Outcome]):
    """All rows of these tasks, in this order, as one DataFrame (spec columns first)."""
    import pandas as pd

    return pd.DataFrame.from_records([{"key": s.key[:12], **s.as_dict(), **row}
                                      for s in tasks for row in shards[s.key].rows])


# ------------------------------------------------------------------------ the output folder
def out_dir_problem(out: Path) -> str | None:
    """Why ``out`` cannot hold a sweep (a file, below a file, not writable, or ``shards/``,
    ``failed/``, ``rejected/`` and its subfolders not real folders); None if it can."""
    out, folder = Path(out), Path(out)
    while not os.path.lexists(folder):
        folder = folder.parent
    if not folder.is_dir():
        return f"--out {out}: {folder} is not a folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"--out {out}: {folder} is not writable"
    for sub in ("shards", "failed", "rejected", "rejected/shards", "rejected/failed"):
        if os.path.lexists(out / sub) and not stat.S_ISDIR(os.lstat(out / sub).st_mode):
            return f"--out {out}: {out / sub} is a link or a file, not a folder"
    return None


def default_out_dir(sweep: Sweep, root: Path | None = None) -> Path:
    """``reports/sweeps/NAME`` for a committed sweep (its own ``data/sweeps/NAME.toml``, named in
    :data:`supercav.studies.sweep_report.SWEEPS`), else ``scratch/sweeps/NAME``."""
    from supercav.paths import repo_root
    from supercav.studies.sweep_report import SWEEPS

    root = repo_root() if root is None else Path(root)
    with contextlib.suppress(OSError):
        if sweep.name in SWEEPS and Path(sweep.path).resolve() == (root / "data" / "sweeps" /
                                                                   f"{sweep.name}.toml").resolve():
            return root / "reports" / "sweeps" / sweep.name
    return root / SCRATCH_DIR / "sweeps" / sweep.name


# ------------------------------------------------------------------------ summary, tables, manifest
@dataclass
class SweepSummary:
    """What one run of a sweep did; ``exit_code`` and ``text()`` for the command line."""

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
    rejected: list[dict] = field(default_factory=list)
    interrupted: bool = False
    in_start_up: bool = False  # interrupted before any task finished
    broken: str | None = None  # the pool or cluster failed (once, not per task)
    write_error: str | None = None
    results: Path | None = None

    @property
    def exit_code(self) -> int:
        if self.write_error:
            return EXIT_FAILED
        return EXIT_INTERRUPTED if self.interrupted else EXIT_FAILED if (self.n_failed or self.broken) else EXIT_OK

    def text(self) -> str:
        if self.write_error:
            return f"error: {self.write_error}"
        lines = [f"sweep {self.name}: {self.n_tasks} tasks, {self.n_reused} reused from shards, "
                 f"{self.n_ran} ran ({self.executor}), {self.n_failed} failed, {self.seconds:.1f} s"]
        ts = sorted(t for t in self.task_seconds if math.isfinite(t))
        if ts:
            lines.append(f"  task wall time: mean {sum(ts) / len(ts):.3g} s, median "
                         f"{ts[len(ts) // 2]:.3g} s, max {ts[-1]:.3g} s")
        lines += [f"  moved aside {r['path']} -> {r['moved_to']} ({r['reason']}); its task runs again"
                  for r in self.rejected[:10]]
        lines += [f"  FAILED {f['key'][:12]} {f['spec']}: {f['error'].splitlines()[0]}" for f in self.failed]
        if self.broken:
            lines.append(f"  {self.broken}; the {self.n_tasks - self.n_done} unfinished tasks are not "
                         f"recorded as failures; rerun the same command to resume")
        if self.interrupted:
            lines.append("  interrupted during start-up (the workers were starting; no task had "
                         "finished); rerun to resume" if self.in_start_up else
                         "  interrupted: finished tasks are kept in shards; rerun to resume")
        elif self.results is not None:
            lines.append(f"  wrote {self.results}")
        else:
            lines.append(f"  results.csv not written ({self.n_tasks - self.n_done} tasks missing or "
                         f"failed; the {self.n_done} finished are in results_partial.csv); rerun to "
                         "run the rest")
        return "\n".join(lines)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def collect(sweep: Sweep, out_dir: str | Path, summary: SweepSummary | None = None,
            started: str | None = None, found: Scan | None = None) -> SweepSummary:
    """Write ``results.csv`` (every task done) or ``results_partial.csv`` and ``manifest.json``."""
    out = Path(out_dir)
    with out_write_lock(out):
        found = scan(sweep, out) if found is None else found
        if summary is None:
            summary = SweepSummary(sweep.name, len(sweep.tasks), executor="collect only (no tasks run)",
                                   rejected=found.rejected, n_failed=len(found.failed))
        finished = [s for s in sweep.tasks if s.key in found.shards]
        summary.n_done, complete = len(finished), len(finished) == len(sweep.tasks)
        path, stale = (out / "results.csv", out / "results_partial.csv")[::1 if complete else -1]
        with contextlib.suppress(FileNotFoundError):
            stale.unlink()
        if finished:
            _atomic_write(path, results_table(finished, found.shards).to_csv(
                index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))
        summary.results = path if complete else None
        secs = [found.shards[s.key].seconds for s in finished]
        last = {"started_utc": started or _utc_now(), "finished_utc": _utc_now(),
                "executor": summary.executor, "ran": summary.n_ran, "reused": summary.n_reused,
                "wall_seconds": round(summary.seconds, 3), "interrupted": summary.interrupted}
        last.update({"broken": summary.broken} if summary.broken else {})
        last.update({"moved_aside": summary.rejected} if summary.rejected else {})
        sweep_file = Path(sweep.path)
        manifest = {
            "sweep": sweep.name, "description": sweep.description,
            "sweep_file": sweep_file.name if sweep_file.is_absolute() else sweep_file.as_posix(),
            "sweep_file_sha256": sweep.file_sha256, "task": sweep.task,
            "scenario_file": sweep.context.scenario_file, "vehicle_file": sweep.context.vehicle_file,
            "inputs_fingerprint": sweep.context.fingerprint, "seed": sweep.seed,
            "n_tasks": len(sweep.tasks), "n_done": len(finished), "complete": complete,
            "failed": [{"key": s.key[:12], "error": found.failed[s.key].error.splitlines()[0]}
                       for s in sorted(sweep.tasks, key=lambda s: s.key) if s.key in found.failed],
            "last_run": last,
            "task_seconds": ({"sum": round(sum(secs), 3), "mean": round(sum(secs) / len(secs), 4),
                              "max": round(max(secs), 4), "n": len(secs)} if secs else None)}
        _atomic_write(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return summary


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int | None = None, scheduler: str | None = None,
              client=None, quiet: bool = False, interrupt_grace: float | None = None) -> SweepSummary:
    """Run the missing tasks of a sweep; then write the tables and the manifest.

    Parameters
    ----------
    workers : int, optional
        0: serially in this process; N: a process pool of N (default one per CPU), capped.
    scheduler : str, optional
        A running Dask scheduler's address (instead of ``workers``); ``client`` an existing
        ``distributed.Client`` instead.
    interrupt_grace : float, optional
        Seconds the running tasks get after a first signal (default ``INTERRUPT_GRACE_S``).

    Raises
    ------
    OutDirError, SchedulerError
        Before any task runs.
    """
    from supercav.runner import sweep_exec

    return sweep_exec.run(sweep, Path(out_dir), workers, scheduler, client, quiet, interrupt_grace)


# ------------------------------------------------------------------------ command line
def _number(kind, low: float, high: float | None):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            v = None
        if v is None or v < low or (high is not None and v > high):
            raise argparse.ArgumentTypeError(f"expected a number in [{low:g}, {high or 'inf'}], got {text!r}")
        return v
    return parse


def build_parser(prog: str = "python -m supercav sweep") -> argparse.ArgumentParser:
    from supercav.runner.sweep_exec import MAX_WORKERS_PER_CPU, WORKER_WAIT_S

    p = argparse.ArgumentParser(prog=prog, description="Run a parameter sweep (resumable).",
                                epilog="Exit codes: 0 all tasks done, 1 some tasks failed, the pool broke "
                                       "or a write failed (a rerun resumes), 2 bad input, 130 interrupted.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file, e.g. data/sweeps/smoke.toml")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_number(int, 0, None), default=None, metavar="N",
                       help=f"process pool of N (default one per CPU; at most {MAX_WORKERS_PER_CPU} "
                            "per CPU and one per task); 0: serially in this process")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--worker-wait", type=_number(float, 0, 600), default=WORKER_WAIT_S, metavar="SECONDS",
                   help=f"with --scheduler: how long to wait for a first worker (default {WORKER_WAIT_S:g})")
    p.add_argument("--out", metavar="DIR", help="output folder (default reports/sweeps/NAME for the "
                   "committed sweeps, scratch/sweeps/NAME otherwise)")
    p.add_argument("--allow-long", action="store_true",
                   help=f"run even if estimated above {_duration(MAX_SWEEP_ESTIMATED_S)} in all or "
                        f"{_duration(MAX_TASK_ESTIMATED_S)} per task")
    p.add_argument("--quiet", action="store_true", help="no progress, no estimate, no summary on success")
    p.add_argument("--collect", action="store_true",
                   help="run nothing: write the tables and manifest.json from the shards")
    return p


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None, prog: str = "python -m supercav sweep") -> int:
    """``python -m supercav sweep``; returns the exit code (every refusal before any write)."""
    from supercav.runner import sweep_exec as ex

    args = build_parser(prog).parse_args(list(argv) if argv is not None else None)
    client = None
    try:
        if args.scheduler is not None:
            ex.parse_scheduler_address(args.scheduler)  # no network: a typo is refused at once
        sweep = load_sweep(args.sweep_file)
        out = default_out_dir(sweep) if args.out is None else Path(args.out).expanduser()
        problem = out_dir_problem(out)
        if problem:
            raise OutDirError(problem)
        if args.collect:
            if not (out / "shards").is_dir():
                raise OutDirError(f"--out {out}: no shards to collect")
            print(collect(sweep, out).text().replace("0 ran (collect only (no tasks run))", "none run (--collect)"))
            return EXIT_OK
        too_long = cost_problem(sweep)
        if too_long and not args.allow_long:
            raise SweepSpecError(f"{sweep.path}: {too_long}: {estimate_text(sweep)}; pass --allow-long "
                                 "to run it anyway, or use fewer tasks, trials or samples")
        if args.scheduler is not None:
            client = ex.connect_scheduler(args.scheduler, worker_wait=args.worker_wait)
        if not args.quiet:
            n = ex.n_workers(client, args.workers, len(sweep.tasks))
            _stderr(f"estimate: {estimate_text(sweep, n)}" + (" (--allow-long)" if too_long else ""))
        summary = run_sweep(sweep, out, workers=args.workers, client=client, quiet=args.quiet)
    except (ParameterError, SchedulerError, OutDirError) as exc:
        _stderr(f"error: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:  # a write of --collect failed (a full disk)
        _stderr(f"error: cannot write {exc.filename or ''} ({exc.strerror or exc}); rerun to resume")
        return EXIT_FAILED
    except KeyboardInterrupt:
        _stderr("error: interrupted before any task ran; nothing is half-written")
        return EXIT_INTERRUPTED
    finally:
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=ex.SCHEDULER_TIMEOUT_S)
    if summary.exit_code != EXIT_OK or not args.quiet:
        print(summary.text(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code
