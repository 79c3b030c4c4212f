"""``python -m supercav bench``: :mod:`supercav.studies.benchmarks` into ``<out>/tables/benchmarks.*``.

Timings are not deterministic (ratios are measured side by side in one run). An ``--out`` that is a file,
lies below one or is not writable: exit 2 naming it, before anything runs. ``--quick`` writes to the
git-ignored ``scratch/`` unless ``--out`` says otherwise: only a full run replaces ``reports/tables/``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from supercav.studies import benchmarks as bm

__all__ = ["build_parser", "main", "out_problem"]


def _ints(text: str, least: int = 1, many: bool = False):
    values = [int(s) for s in text.split(",")] if text.replace(",", "").replace(" ", "").isdigit() else []
    if not values or min(values) < least or (len(values) > 1 and not many):
        raise argparse.ArgumentTypeError(f"expected {'comma-separated integers' if many else 'an integer'} "
                                         f">= {least}, got {text!r}")
    return values if many else values[0]


def build_parser(prog: str = "python -m supercav bench") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Fast ILC paths against the literal ones, side by side.")
    p.add_argument("--sizes", type=lambda t: _ints(t, 4, many=True),
                   help="comma-separated N (default 300,1000,2000,4000; --quick: 50,100)")
    p.add_argument("--trials", type=_ints, help="ILC trials per run (default 200; --quick: 10)")
    p.add_argument("--repeats", type=_ints, help="repeats, median taken (default 3; --quick: 1)")
    p.add_argument("--out", help="output root (default <repo>/reports; --quick: <repo>/scratch)")
    p.add_argument("--quick", action="store_true", help="tiny sizes, few trials, one repeat (seconds)")
    p.add_argument("--large", action="store_true", help=f"also N = {bm.LARGE_N} (fast paths only)")
    p.add_argument("--literal-max-n", type=_ints, default=2000, help="above: literal runs probed, scaled (2000)")
    p.add_argument("--budget", type=float, default=150.0, help="stop repeating a case after this many s")
    p.add_argument("--no-memory", action="store_true", help="skip the tracemalloc runs")
    return p


def out_problem(out: Path) -> str | None:
    """Why ``out/tables`` cannot be written (a file in the way, no write permission), or None."""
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
    paths = write_table(df, out, "benchmarks", title="Benchmarks (timings: not deterministic; ratios side by side)")
    print(to_markdown(df.drop(columns=["reference", "repeats", "note"]), digits=3))
    print(f"wrote {', '.join(str(p) for p in paths)} in {time.perf_counter() - t0:.1f} s")
    return 0
