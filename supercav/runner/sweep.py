"""Parameter sweeps: ``python -m supercav sweep SWEEP.toml [--workers N | --scheduler ADDRESS]``.

A sweep file (``data/sweeps/*.toml``) expands into :class:`TaskSpec` (the shard key: SHA-256 of
the spec, the inputs' fingerprint included), each run by a pure function of
:mod:`supercav.studies.sweep_tasks` through one executor loop (:mod:`supercav.runner.sweep_exec`).
Bad input is one line naming file and key, exit 2, before anything is written. Every file is
written through ``tempfile.mkstemp`` in its folder and ``os.replace``, under
``publish.out_write_lock``; every file read back is untrusted: no link followed, size and nesting
bounded, one strict pydantic model checked against its task, and what fails is moved into
``OUT/rejected/`` (real folders only, never overwriting) and its task runs again. A first
Ctrl-C / SIGTERM lets the running tasks finish (``INTERRUPT_GRACE_S``), a second stops them; a
dead pool worker is one broken pool; a failed write is one line, exit 1. Exit: 0 done, 1 tasks
failed, the pool broke or a write failed (a rerun resumes), 2 bad input, 130 interrupted.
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

from supercav.runner import sweep_exec as ex
from supercav.runner.publish import out_write_lock  # shared: reproduce never exchanges reports/ mid-write
from supercav.runner.sweep_exec import SchedulerError, connect_scheduler, parse_scheduler_address, pool_size
from supercav.studies.sweep_tasks import TASKS, SweepParam, TaskKind, register_task
from supercav.validation import Bound, Number, OneLineError, ValidationError, adapter, checked, errors, model

__all__ = ["SweepSpecError", "SchedulerError", "OutDirError", "SweepParam", "TaskKind", "TaskSpec",
           "SweepContext", "Sweep", "SweepSummary", "Outcome", "TASKS", "register_task", "load_sweep",
           "derive_seed", "execute_task", "task_seconds", "estimate", "scan", "write_outcome",
           "collect", "results_table", "out_dir_problem", "default_out_dir", "run_sweep", "main",
           "connect_scheduler", "parse_scheduler_address", "pool_size"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
MAX_TASKS = 50_000  # a typo in a grid must not mean a week
MAX_TASK_ESTIMATED_S, MAX_SWEEP_ESTIMATED_S = 1800.0, 24 * 3600.0  # one task (as a notebook), all
MAX_SHARD_BYTES = 16 << 20  # a real shard is a few KB
FLOAT_FORMAT = "%.12g"  # as supercav.report.tables: byte-identical re-runs
SPEC_FIELDS = ("task", "variant", "method", "condition", "replicate", "seed")


class SweepSpecError(OneLineError):
    """A sweep file is missing or invalid, or its estimate too long; names the file and key."""


class OutDirError(OSError):
    """The output folder cannot be used (exit 2); the message names the path."""


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class TaskSpec:
    """One task: kind, variant, method, condition (``"-"``: none), replicate, seed, the other
    parameters sorted by name, the inputs' fingerprint, the kind's version."""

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
        """Value of a spec field or an override (KeyError if none)."""
        return self.as_dict()[name]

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
        return hashlib.sha256(b"".join(hashlib.sha256(t.encode()).digest()
                                       for t in (self.scenario_text, self.vehicle_text))).hexdigest()[:16]


def derive_seed(sweep_seed: int, task: str, variant: str, method: str, condition: str, replicate: int,
                overrides: Sequence[tuple[str, Any]]) -> int:
    """Seed of one task in ``[0, 2**63)``: a hash of the sweep seed and the task's identity."""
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


# ------------------------------------------------------------------------ sweep files
def _text(what: str) -> Any:
    return Annotated[str, checked(lambda v: None if v.strip() else what)]


_HEAD = model("sweep", {
    "name": Annotated[_text("a non-empty string"), checked(
        lambda v: None if v.replace("_", "").replace("-", "").isalnum() else "letters, digits, '_' or '-'")],
    "description": _text("a non-empty string"), "scenario_file": _text("a non-empty string"),
    "task": Annotated[str, checked(lambda v: None if v in TASKS else f"one of {', '.join(sorted(TASKS))}")],
    "seed": Annotated[int, Bound(ge=0)], "replicates": (Annotated[int, Bound(ge=1)], 1)})


def _item(p: SweepParam) -> Any:
    kind = {"float": Number, "int": int, "str": str}[p.kind]
    return Annotated[kind, checked(p.check)] if p.check else kind


def _file_model(kind: TaskKind) -> type:
    """The whole file for ``kind``: ``[grid]`` entries ``{values = [...], unit, reason}``, ``[fixed]``
    entries ``{value = ..., unit, reason}``, the unit required when the parameter has one."""
    def entry(p: SweepParam, listed: bool) -> type:
        values = Annotated[list[_item(p)], Bound(min_length=1),
                           checked(lambda v: None if len(set(v)) == len(v) else "distinct values")]
        fields = {"values" if listed else "value": values if listed else _item(p),
                  "reason": _text("a non-empty string saying why"), **({"unit": Literal[p.unit]} if p.unit else {})}
        return model(f"{p.name}_entry", fields)
    tables = {sec: (model(sec, {p.name: (entry(p, sec == "grid"), None) for p in kind.params}), None)
              for sec in ("grid", "fixed")}
    return model("sweep_file", {"sweep": dict, **tables})


def _validate(top: type, data: Any, where: str, prefix: tuple = ()) -> Any:
    """``top.model_validate(data)``, or SweepSpecError ``where: [sec].key: expected ..., got ...``."""
    try:
        return top.model_validate(data)
    except ValidationError as exc:
        issue, message = errors(exc)[0], exc.errors(include_url=False)[0]["msg"]
    loc = prefix + issue.loc
    key = f"[{loc[0]}]" + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc[1:])
    if issue.extra or issue.missing:
        for part in issue.loc[:-1]:  # down to the model the key is (or is not) in
            top = top.model_fields[part].annotation
        text = f"{'unknown' if issue.extra else 'missing'} key; expected the keys: {', '.join(top.model_fields)}"
    elif issue.type == "check":
        text = f"expected {issue.ctx['expected']}, got {issue.ctx['value']!r}"
    else:
        want = issue.ctx.get("expected") or message.replace("Input should be ", "")
        text = f"expected {want}, got {type(issue.input).__name__} {issue.input!r}"
    raise SweepSpecError(f"{where}: {key}: {text}")


def load_sweep(path: str | Path, root: str | Path | None = None) -> Sweep:
    """Read, validate and expand a sweep file (``scenario_file`` relative to ``root``, default the
    repository root); SweepSpecError, one line naming the file and the key, if it is invalid."""
    from supercav.paths import repo_root
    from supercav.vehicle.params import ParameterError, scenario_from_dict, vehicle_from_dict  # not in workers

    where, root, doc = str(path), repo_root() if root is None else Path(root), None
    try:
        raw_bytes = Path(path).read_bytes()
        raw = tomllib.loads(raw_bytes.decode("utf-8"))
        if not isinstance(raw.get("sweep"), dict):
            raise SweepSpecError(f"{where}: [sweep]: missing section (expected a table)")
        head = _validate(_HEAD, raw["sweep"], where, ("sweep",))
        kind = TASKS[head.task]
        doc = _validate(_file_model(kind), raw, where)
        files = [head.scenario_file, (root / head.scenario_file).read_text(encoding="utf-8")]
        scenario = scenario_from_dict(tomllib.loads(files[1]), where=head.scenario_file)
        files += [scenario.meta["vehicle_file"], (root / scenario.meta["vehicle_file"]).read_text(encoding="utf-8")]
        vehicle_from_dict(tomllib.loads(files[3]), where=files[2])
    except SweepSpecError:
        raise
    except ParameterError as exc:  # the scenario or vehicle file, named in the message
        raise SweepSpecError(f"{where}: [sweep].scenario_file: {exc}") from None
    except (OSError, ValueError) as exc:  # unreadable, not UTF-8, not TOML (the sweep file or an input)
        what = "sweep file" if doc is None else "[sweep].scenario_file"
        raise SweepSpecError(f"{where}: {what}: expected a readable UTF-8 TOML file ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    context = SweepContext(files[1], files[3], files[0], files[2])
    grid, fixed = ({k: v for k, v in (table or ()) if v is not None} for table in (doc.grid, doc.fixed))
    if set(grid) & set(fixed):
        raise SweepSpecError(f"{where}: [fixed].{min(set(grid) & set(fixed))}: also in [grid]; "
                             "expected each parameter once")
    axes = [(p.name, grid[p.name].values if p.name in grid else [fixed[p.name].value] if p.name in fixed
             else [adapter(_item(p)).validate_python(p.default(scenario) if callable(p.default) else p.default)])
            for p in kind.params]  # the task kind's order, whatever the file's
    n_tasks = math.prod(len(v) for _, v in axes) * head.replicates
    if n_tasks > MAX_TASKS:
        raise SweepSpecError(f"{where}: [grid]: expected at most {MAX_TASKS} tasks, got {n_tasks}")
    tasks = []
    for combo in itertools.product(*(v for _, v in axes)):
        params = dict(zip((n for n, _ in axes), combo))
        problem = kind.check(params, scenario) if kind.check else None
        if problem:
            sec = "grid" if problem[0] in grid else "fixed" if problem[0] in fixed else "sweep"
            raise SweepSpecError(f"{where}: [{sec}].{problem[0]}: {problem[1]} (at {params})")
        variant, method, condition = (params.pop(k, "-") for k in ("variant", "method", "condition"))
        overrides = tuple(sorted(params.items()))
        tasks += [TaskSpec(kind.name, variant, method, condition, rep,
                           derive_seed(head.seed, kind.name, variant, method, condition, rep, overrides),
                           overrides, context.fingerprint, kind.version) for rep in range(head.replicates)]
    return Sweep(head.name, head.description, kind.name, where, head.seed, head.replicates, tuple(tasks),
                 context, tuple(raw.get("grid", {})), hashlib.sha256(raw_bytes).hexdigest())


def _plain(v: Any) -> Any:
    v = v.item() if hasattr(v, "item") and not isinstance(v, (str, bytes)) else v
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise TypeError(f"row values must be scalars, got {type(v).__name__} {v!r}")


def execute_task(spec: TaskSpec, context: SweepContext) -> dict:
    """Run one task: its outcome (key, spec, status, rows, error, seconds, pid); never raises for
    an error of the task itself."""
    t0 = time.perf_counter()
    try:
        rows = [{k: _plain(v) for k, v in row.items()} for row in TASKS[spec.task].function(spec, context)]
        status, error = "ok", None
    except Exception as exc:  # recorded per task; the sweep goes on
        rows, status, error = [], "failed", f"{type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=8)
    return {"key": spec.key, "spec": spec.as_dict(), "status": status, "rows": rows, "error": error,
            "seconds": time.perf_counter() - t0, "pid": os.getpid()}


# ------------------------------------------------------------------------ cost, before running
#: task kind -> (ILC runs of n_trials trials, dense N x N decompositions); other kinds (2, 3).
TASK_WORK = {"design_point": (2, 2), "case2_draw": (1, 3), "prop1_search": (1, 3)}


def task_seconds(spec: TaskSpec) -> float | None:
    """Upper estimate of one task (s): a trial ~ N^2, a decomposition ~ N^3, fitted generously on a
    loaded 2-core machine (N = 4000, 5000 trials: a design point is 6.8 h); None without dt,
    horizon, n_trials."""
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


def estimate(sweep: Sweep, workers: int = 0) -> tuple[str, str | None]:
    """The estimate as one line (on ``workers`` workers), and why it is too long to start without
    ``--allow-long`` (None if it is not)."""
    secs = [task_seconds(spec) for spec in sweep.tasks]
    total, longest = sum(s for s in secs if s is not None), max((s for s in secs if s is not None), default=0.0)
    text = (f"{len(sweep.tasks)} tasks, at most about {_duration(total)} of task time in all"
            + (f", about {_duration(total / workers)} on {workers} workers" if workers > 1 else "")
            + f"; longest task {_duration(longest)}" + (f"; {secs.count(None)} task(s) without a cost model "
                                                        "not counted" if None in secs else "") + " (upper estimate)")
    if longest > MAX_TASK_ESTIMATED_S:
        return text, f"one task is estimated at {_duration(longest)}, above {_duration(MAX_TASK_ESTIMATED_S)}"
    if total > MAX_SWEEP_ESTIMATED_S:
        return text, f"the tasks are estimated at {_duration(total)} in all, above {_duration(MAX_SWEEP_ESTIMATED_S)}"
    return text, None


# ------------------------------------------------------------------------ shards, read as untrusted input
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
        ok = self.status == "ok"
        if self.spec != spec.as_dict() or self.key != spec.key or self.status != status:
            return "its spec, key or status is not the task's"
        if ok != (self.error is None) or ok != bool(self.rows) or (ok and not math.isfinite(self.seconds)):
            return "rows, error and seconds do not fit its status (no rows, an error with rows)"
        if len({tuple(r) for r in self.rows}) > 1 or set(self.rows[0] if ok else ()) & {"key", *self.spec}:
            return "its rows have different columns, or a column repeats a spec field"
        return None


def _atomic_write(path: Path, text: str) -> None:
    """Through ``tempfile.mkstemp`` (O_EXCL, unpredictable name) in the same folder, fsync-ed, then
    ``os.replace`` (a link planted at ``path`` is replaced, never written through)."""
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
    with os.fdopen(os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK), "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_SHARD_BYTES:
            raise ValueError(f"not a regular file of at most {MAX_SHARD_BYTES} bytes")
        return fh.read(MAX_SHARD_BYTES + 1)


def _real_dir(path: Path, out: Path) -> Path:
    """``path`` in ``out``, created if missing; OutDirError unless a real folder (lstat)."""
    with contextlib.suppress(FileExistsError):
        os.mkdir(path)
    if not stat.S_ISDIR(os.lstat(path).st_mode):
        raise OutDirError(f"--out {out}: {path} is a link or a file, not a folder")
    return path


def _move_aside(out: Path, path: Path, reason: str) -> dict:
    """Move a bad file into ``OUT/rejected/<its folder>/`` (real folders) under a free name."""
    folder = _real_dir(_real_dir(out / "rejected", out) / path.parent.name, out)
    for n in itertools.count():
        target = folder / (path.name + (f".{n}" if n else ""))
        try:
            os.link(path, target, follow_symlinks=False)  # never onto a taken name
            os.unlink(path)
        except FileExistsError:
            continue
        except OSError:  # a folder cannot be hard-linked
            if os.path.lexists(target):
                continue
            os.rename(path, target)
        return {"path": path.relative_to(out).as_posix(), "reason": reason, "moved_to": target.relative_to(out).as_posix()}


def _kind(v: Any) -> str:
    return "bool" if isinstance(v, bool) else "number" if isinstance(v, (int, float)) else "str"


def scan(sweep: Sweep, out: Path) -> tuple[dict[str, Outcome], dict[str, Outcome], list[dict]]:
    """The checked shards and failure records (key -> Outcome) of ``sweep``'s tasks, and the bad
    files moved aside. Beyond :class:`Outcome`: a shard whose columns, or the kind of a value (number, bool, str;
    null fits any), differ from what most of the sweep's shards have is bad too. Files of other
    tasks are left alone; a failure record of a task that has a shard is removed.
    """
    tasks, shards, failed, bad = {s.key: s for s in sweep.tasks}, {}, {}, []
    for folder, status, into in (("shards", "ok", shards), ("failed", "failed", failed)):
        for name in sorted(os.listdir(out / folder)) if (out / folder).is_dir() else ():
            key, path = name[:-5], out / folder / name
            if not name.endswith(".json") or key not in tasks:
                continue
            if key in shards:  # a stale failure record
                path.unlink()
                continue
            try:  # pydantic's JSON parser bounds the nesting depth (no RecursionError)
                data = Outcome.model_validate_json(_read_untrusted(path))
                problem = data.problem(tasks[key], status)
            except ValidationError as exc:
                e = exc.errors(include_url=False)[0]
                problem = f"{'.'.join(map(str, e['loc'])) or 'JSON'}: {e['msg']}"[:160]
            except (OSError, ValueError) as exc:
                problem = f"cannot be read ({exc})"[:160]
            bad += [(path, problem)] if problem else []
            into.update({} if problem else {key: data})
    kinds: dict[str, Counter] = {}
    for row in (r for d in shards.values() for r in d.rows):
        for k, v in row.items():
            kinds.setdefault(k, Counter())[_kind(v)] += v is not None
    want = {k: c.most_common(1)[0][0] for k, c in kinds.items()}
    columns = Counter(tuple(sorted(d.rows[0])) for d in shards.values()).most_common(1)
    for key, d in list(shards.items()):
        wrong = [f"{k}: expected a {want[k]}, got {v!r}"[:120] for r in d.rows for k, v in r.items()
                 if v is not None and _kind(v) != want[k]]
        if wrong or tuple(sorted(d.rows[0])) != columns[0][0]:
            bad.append((out / "shards" / f"{key}.json", (wrong or ["its columns differ from the other shards'"])[0]))
            del shards[key]
    return shards, failed, [_move_aside(out, path, why) for path, why in bad]


def write_outcome(out: Path, outcome: dict) -> None:
    """A shard when the task succeeded (its failure record removed), else a failure record."""
    name = f"{outcome['key']}.json"
    with out_write_lock(out):
        _atomic_write(out / ("shards" if outcome["status"] == "ok" else "failed") / name,
                      json.dumps(outcome, indent=1) + "\n")
        if outcome["status"] == "ok":
            with contextlib.suppress(FileNotFoundError):
                (out / "failed" / name).unlink()


def results_table(tasks: Sequence[TaskSpec], shards: dict[str, Outcome]):
    """All rows of these tasks, in this order, as one DataFrame (spec columns first)."""
    import pandas as pd

    return pd.DataFrame.from_records([{"key": s.key[:12], **s.as_dict(), **row}
                                      for s in tasks for row in shards[s.key].rows])


def out_dir_problem(out: Path) -> str | None:
    """Why ``out`` cannot hold a sweep: a file, below a file, not writable, or ``shards/``,
    ``failed/``, ``rejected/`` (and its two folders) not real folders; None if it can."""
    folder = Path(out)
    while not os.path.lexists(folder):
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        return f"--out {out}: {folder} is not a writable folder"
    for sub in ("shards", "failed", "rejected", "rejected/shards", "rejected/failed"):
        if os.path.lexists(Path(out, sub)) and not stat.S_ISDIR(os.lstat(Path(out, sub)).st_mode):
            return f"--out {out}: {Path(out, sub)} is a link or a file, not a folder"
    return None


def default_out_dir(sweep: Sweep, root: Path | None = None) -> Path:
    """``reports/sweeps/NAME`` for a committed sweep (its own ``data/sweeps/NAME.toml``, in
    :data:`supercav.studies.sweep_report.SWEEPS`), else ``scratch/sweeps/NAME``."""
    from supercav.paths import repo_root
    from supercav.studies.sweep_report import SWEEPS

    root = repo_root() if root is None else Path(root)
    own = root / "data" / "sweeps" / f"{sweep.name}.toml"
    committed = sweep.name in SWEEPS and own.is_file() and Path(sweep.path).resolve() == own.resolve()
    return root / ("reports" if committed else "scratch") / "sweeps" / sweep.name


# ------------------------------------------------------------------------ summary and manifest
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
    rejected: list[dict] = field(default_factory=list)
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
        ts = sorted(t for t in self.task_seconds if math.isfinite(t))
        lines = [f"sweep {self.name}: {self.n_tasks} tasks, {self.n_reused} reused from shards, {self.n_ran} ran "
                 f"({self.executor}), {self.n_failed} failed, {self.seconds:.1f} s"]
        lines += [f"  task wall time: mean {sum(ts) / len(ts):.3g} s, median {ts[len(ts) // 2]:.3g} s, "
                  f"max {ts[-1]:.3g} s"] if ts else []
        lines += [f"  moved aside {r['path']} -> {r['moved_to']} ({r['reason']}); its task runs again"
                  for r in self.rejected]
        lines += [f"  FAILED {f['key'][:12]} {f['spec']}: {f['error'].splitlines()[0]}" for f in self.failed]
        lines += [f"  {self.broken}; the unfinished tasks are not recorded as failures; rerun to resume"] \
            if self.broken else []
        if self.interrupted:
            lines.append("  interrupted during start-up, before any task finished; rerun to resume" if not self.n_ran
                         else "  interrupted: finished tasks are kept in shards; rerun to resume")
        else:
            lines.append(f"  wrote {self.results}" if self.results else f"  results.csv not written "
                         f"({self.n_tasks - self.n_done} tasks missing or failed; the {self.n_done} finished "
                         "are in results_partial.csv); rerun to run the rest")
        return "\n".join(lines)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def collect(sweep: Sweep, out: str | Path, summary: SweepSummary | None = None, started: str | None = None,
            found: tuple | None = None) -> SweepSummary:
    """Write ``results.csv`` (every task done) or ``results_partial.csv``, and ``manifest.json``."""
    out = Path(out)
    with out_write_lock(out):
        shards, failed, rejected = found or scan(sweep, out)
        finished = [s for s in sweep.tasks if s.key in shards]
        summary = summary or SweepSummary(sweep.name, len(sweep.tasks), executor="--collect: none run",
                                          rejected=rejected, n_failed=len(failed), n_reused=len(finished))
        summary.n_done, complete = len(finished), len(finished) == len(sweep.tasks)
        path, stale = (out / "results.csv", out / "results_partial.csv")[::1 if complete else -1]
        with contextlib.suppress(FileNotFoundError):
            stale.unlink()
        if finished:
            _atomic_write(path, results_table(finished, shards).to_csv(
                index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))
        summary.results = path if complete else None
        secs = [shards[s.key].seconds for s in finished]
        last = {"started_utc": started or _utc_now(), "finished_utc": _utc_now(), "executor": summary.executor,
                "ran": summary.n_ran, "reused": summary.n_reused, "wall_seconds": round(summary.seconds, 3),
                "interrupted": summary.interrupted, **({"broken": summary.broken} if summary.broken else {}),
                **({"moved_aside": summary.rejected} if summary.rejected else {})}
        sweep_file = Path(sweep.path)
        manifest = {
            "sweep": sweep.name, "description": sweep.description,
            "sweep_file": sweep_file.name if sweep_file.is_absolute() else sweep_file.as_posix(),
            "sweep_file_sha256": sweep.file_sha256, "task": sweep.task, "scenario_file": sweep.context.scenario_file,
            "vehicle_file": sweep.context.vehicle_file, "inputs_fingerprint": sweep.context.fingerprint,
            "seed": sweep.seed, "n_tasks": len(sweep.tasks), "n_done": len(finished), "complete": complete,
            "failed": [{"key": s.key[:12], "error": failed[s.key].error.splitlines()[0]}
                       for s in sorted(sweep.tasks, key=lambda s: s.key) if s.key in failed],
            "last_run": last,
            "task_seconds": {"sum": round(sum(secs), 3), "mean": round(sum(secs) / len(secs), 4),
                             "max": round(max(secs), 4), "n": len(secs)} if secs else None}
        _atomic_write(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return summary


def run_sweep(sweep, out_dir: str | Path, workers: int | None = None, scheduler: str | None = None,
              client=None, quiet: bool = False, interrupt_grace: float | None = None) -> SweepSummary:
    """Run the missing tasks of a sweep, then write the tables and the manifest.

    ``workers``: 0 serially in this process, N a process pool (default one per CPU, capped);
    ``scheduler`` (an address) or ``client`` (a ``distributed.Client``) instead of a pool;
    ``interrupt_grace``: seconds the running tasks get after a first signal. Raises OutDirError
    or SchedulerError before any task runs.
    """
    out, grace = Path(out_dir), ex.INTERRUPT_GRACE_S if interrupt_grace is None else interrupt_grace
    started, t0 = _utc_now(), time.perf_counter()
    own = connect_scheduler(scheduler) if scheduler is not None and client is None else None
    client = client or own
    try:
        with out_write_lock(out):
            if out_dir_problem(out):
                raise OutDirError(out_dir_problem(out))
            out.mkdir(parents=True, exist_ok=True)
            _real_dir(out / "shards", out), _real_dir(out / "failed", out)
            shards, failed, rejected = found = scan(sweep, out)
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
            write_outcome(out, outcome)
        except OSError as exc:
            summary.write_error = (f"cannot write {exc.filename or out} ({exc.strerror or exc}); the finished tasks "
                                   f"are kept in {out / 'shards'}; free some space and rerun to resume")
            raise KeyboardInterrupt from None
        ok, summary.n_ran = outcome["status"] == "ok", summary.n_ran + 1
        summary.task_seconds.append(outcome["seconds"])
        (shards if ok else failed)[outcome["key"]] = Outcome.model_construct(**outcome)
        failed.pop(outcome["key"], None) if ok else summary.failed.append(outcome)
        summary.n_failed = len(summary.failed)
        bar.update(1)
        if not quiet and not tty and (summary.n_ran == len(todo) or summary.n_ran % max(1, len(todo) // 10) == 0):
            ex.say(f"sweep {sweep.name}: {summary.n_ran}/{len(todo)} tasks")  # each line once, not a bar

    with ex._Stop() as stop:
        try:
            if todo:
                stop.raise_at = 1  # a signal while the executor starts stops at once
                with ex._spawn_guard(workers != 0 and client is None):
                    executor, summary.executor, in_flight, pooled = ex.make_executor(sweep.task, len(todo), workers,
                                                                                    client)
                stop.raise_at = None
                ex.run_loop(executor, in_flight, pooled, todo, execute_task, sweep.context, record, stop, grace,
                            summary)
            finished = True
        except KeyboardInterrupt:
            summary.interrupted = stop.count > 0
        finally:
            bar.close()
            if executor is not None:
                executor.shutdown(wait=True) if finished else ex.stop_now(executor, pooled)
            if own is not None:
                with contextlib.suppress(Exception):
                    own.close(timeout=ex.SCHEDULER_TIMEOUT_S)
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


def main(argv: Sequence[str] | None = None, prog: str = "python -m supercav sweep") -> int:
    """``python -m supercav sweep``; returns the exit code (every refusal comes before any write)."""
    p = argparse.ArgumentParser(prog=prog, description="Run a parameter sweep (resumable).", epilog="Exit codes: "
                                "0 done, 1 tasks failed, the pool broke or a write failed (a rerun resumes), 2 bad "
                                "input, 130 interrupted.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file, e.g. data/sweeps/smoke.toml")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="process pool of N (default one per "
                       f"CPU; at most {ex.MAX_WORKERS_PER_CPU} per CPU, one per task); 0: serially in this process")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--worker-wait", type=float, default=ex.WORKER_WAIT_S, metavar="SECONDS",
                   help=f"with --scheduler: how long to wait for a first worker (default {ex.WORKER_WAIT_S:g})")
    p.add_argument("--out", metavar="DIR", help="output folder (default reports/sweeps/NAME for the committed "
                   "sweeps, scratch/sweeps/NAME otherwise)")
    p.add_argument("--allow-long", action="store_true", help="run even if estimated above 24 h in all or 30 min "
                   "per task")
    p.add_argument("--quiet", action="store_true", help="no progress, no estimate, no summary on success")
    p.add_argument("--collect", action="store_true", help="run nothing: write the tables and the manifest")
    args, client = p.parse_args(argv), None
    if (args.workers or 0) < 0 or not 0 <= args.worker_wait <= 600:
        p.error("expected --workers >= 0 and --worker-wait in [0, 600] s")
    stop = ex._Stop().__enter__()  # a signal before the run: one line, exit 130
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
            ex.say(f"estimate: {estimate(sweep, n)[0]}" + (" (--allow-long)" if too_long else ""))
        summary = run_sweep(sweep, out, workers=args.workers, client=client, quiet=args.quiet)
    except (SweepSpecError, SchedulerError, OutDirError) as exc:
        ex.say(f"error: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:  # a write of --collect failed (a full disk)
        ex.say(f"error: cannot write {exc.filename or ''} ({exc.strerror or exc}); rerun to resume")
        return EXIT_FAILED
    except KeyboardInterrupt:
        ex.say("error: interrupted during start-up, before any task ran; nothing is half-written")
        return EXIT_INTERRUPTED
    finally:
        stop.__exit__()
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=ex.SCHEDULER_TIMEOUT_S)
    if summary.exit_code != EXIT_OK or not args.quiet:
        print(summary.text(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code
