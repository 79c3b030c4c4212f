"""``python -m supercav bench``: :mod:`supercav.studies.benchmarks` into ``<out>/tables/benchmarks.*``.

Timings are not deterministic (ratios are measured side by side in one run). Checked before anything
runs (exit 2, one line): an ``--out`` that is a file, lies below one, is not writable or is a symbolic
link, a link or special file at ``tables/`` or at the two outputs (bench never writes through a link);
``--sizes`` in [:data:`MIN_SIZE`, :data:`MAX_SIZE`], ``--trials``, ``--repeats`` and ``--literal-max-n``
bounded, ``--budget`` finite seconds in (0, :data:`MAX_BUDGET_S`]. A write that fails (a full disk):
one line, exit 1. ``--quick`` writes to the git-ignored ``scratch/`` unless ``--out`` says otherwise:
only a full run replaces ``reports/tables/``.
"""

from __future__ import annotations

import argparse
import math
import os
import stat
import sys
import time
from pathlib import Path

from supercav.studies import benchmarks as bm

__all__ = ["build_parser", "main", "out_problem", "MIN_SIZE", "MAX_SIZE", "MAX_TRIALS", "MAX_REPEATS",
           "MAX_BUDGET_S"]

#: Smallest N: dt = horizon / N must stay within the scenario's [sampling].dt bound (0.5 s, 3 s horizon).
MIN_SIZE = math.ceil(bm.HORIZON / 0.5)
#: Largest N of ``--sizes``: the dense N x N cases (128 MB a matrix at 4000); N = 10^4 only with ``--large``.
MAX_SIZE = max(bm.DEFAULT_SIZES)
MAX_TRIALS = bm.LONG_TRIALS  # the long row's trials: the cost of a case grows with them
MAX_REPEATS = 20
MAX_BUDGET_S = 3600.0  # per case: no value lets a run hang for hours
OUTPUTS = ("benchmarks.csv", "benchmarks.md")


def _ints(text: str, least: int = 1, many: bool = False, most: int | None = None):
    values = [int(s) for s in text.split(",")] if text.replace(",", "").replace(" ", "").isascii() and \
        text.replace(",", "").replace(" ", "").isdigit() else []
    if not values or min(values) < least or (len(values) > 1 and not many) or \
            (most is not None and max(values) > most):
        bound = f"in [{least}, {most}]" if most is not None else f">= {least}"
        raise argparse.ArgumentTypeError(f"expected {'comma-separated integers' if many else 'an integer'} "
                                         f"{bound}, got {text!r}")
    return values if many else values[0]


def _budget(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value <= MAX_BUDGET_S:  # also NaN and inf
        raise argparse.ArgumentTypeError(f"expected seconds in (0, {MAX_BUDGET_S:g}], got {text!r}")
    return value


class _OneLineParser(argparse.ArgumentParser):
    """A usage error is one line ``error: ...`` (exit 2), as every other bad input."""

    def error(self, message: str):
        print(f"error: {message} (see {self.prog} -h)", file=sys.stderr)
        raise SystemExit(2)


def build_parser(prog: str = "python -m supercav bench") -> argparse.ArgumentParser:
    p = _OneLineParser(prog=prog, description="Fast ILC paths against the literal ones, side by side.")
    p.add_argument("--sizes", type=lambda t: _ints(t, MIN_SIZE, many=True, most=MAX_SIZE),
                   help=f"comma-separated N in [{MIN_SIZE}, {MAX_SIZE}] (default 300,1000,2000,4000; --quick: "
                        f"50,100; N = {bm.LARGE_N} with --large)")
    p.add_argument("--trials", type=lambda t: _ints(t, most=MAX_TRIALS),
                   help=f"ILC trials per run, at most {MAX_TRIALS} (default 200; --quick: 10)")
    p.add_argument("--repeats", type=lambda t: _ints(t, most=MAX_REPEATS),
                   help=f"repeats, median taken, at most {MAX_REPEATS} (default 3; --quick: 1)")
    p.add_argument("--out", help="output root (default <repo>/reports; --quick: <repo>/scratch)")
    p.add_argument("--quick", action="store_true", help="tiny sizes, few trials, one repeat (seconds)")
    p.add_argument("--large", action="store_true", help=f"also N = {bm.LARGE_N} (fast paths only)")
    p.add_argument("--literal-max-n", type=lambda t: _ints(t, most=MAX_SIZE), default=2000,
                   help="above: literal runs probed, scaled (2000)")
    p.add_argument("--budget", type=_budget, default=150.0,
                   help=f"stop repeating a case after this many s, in (0, {MAX_BUDGET_S:g}]")
    p.add_argument("--no-memory", action="store_true", help="skip the tracemalloc runs")
    return p


def out_problem(out: Path) -> str | None:
    """Why ``out/tables`` cannot be written (a file or a link in the way, no write permission), or None."""
    for path in (out, out / "tables", *(out / "tables" / name for name in OUTPUTS)):  # never through a link
        if os.path.lexists(path) and (stat.S_ISLNK(mode := os.lstat(path).st_mode) or not (
                stat.S_ISDIR(mode) if path.suffix == "" else stat.S_ISREG(mode))):
            if stat.S_ISLNK(mode):
                return f"--out {out}: {path} is a symbolic link; bench writes its tables there and never through a link"
            return f"--out {out}: {path} is {'not a directory' if path.suffix == '' else 'not a regular file'}"
    for folder in (out / "tables", *(out / "tables").parents):
        if folder.exists():  # the nearest existing folder must be a writable folder
            bad = "not writable" if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK) else None
            return f"--out {out}: {folder} is {bad or 'not a directory'}" if bad or not folder.is_dir() else None


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit code."""
    from supercav.paths import repo_root
    from supercav.report.tables import to_markdown, write_table

    a = build_parser().parse_args(argv)
    out = Path(a.out) if a.out else repo_root() / ("scratch" if a.quick else "reports")
    if (problem := out_problem(out)) is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    t0, q = time.perf_counter(), a.quick
    df = bm.run_benchmarks(a.sizes or (bm.QUICK_SIZES if q else bm.DEFAULT_SIZES), a.trials or (10 if q else 200),
                           a.repeats or (1 if q else 3), large=a.large, memory=not a.no_memory,
                           literal_max_n=a.literal_max_n, budget=a.budget,
                           log=(lambda m: None) if q else (lambda m: print(m, flush=True)))
    try:
        paths = write_table(df, out, "benchmarks", title="Benchmarks (timings: not deterministic; ratios side by side)")
    except OSError as exc:  # a full disk: one line
        print(f"error: cannot write {exc.filename or out / 'tables'} ({exc.strerror or exc}); nothing else "
              "was written", file=sys.stderr)
        return 1
    print(to_markdown(df.drop(columns=["reference", "repeats", "note"]), digits=3))
    print(f"wrote {', '.join(str(p) for p in paths)} in {time.perf_counter() - t0:.1f} s")
    return 0
