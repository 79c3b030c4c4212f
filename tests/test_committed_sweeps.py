"""The committed sweeps are what the current code computes: one task of each, run again here.

``tests/test_sweep.py`` checks that a committed sweep's keys and input fingerprint are those of its
files; that alone let every committed case2 and most prop1 tables stand for weeks while their task
could no longer run (its rows were refused by the row check: the eq. (60) value-or-bound columns,
added later, were not declared as possibly empty). Here the first task of each committed sweep is
run in-process by :func:`supercav.runner.sweep.execute_task` and its rows compared with the
committed ones: same columns, same values to the table's digits. ``case2_n2000`` is left out for
time (a task at N = 2000 takes about 10 s); its task function is the one of ``case2_n300``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from supercav.runner import sweep as sw
from supercav.studies import sweep_report as sr

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "reports" / "sweeps"
COMMITTED = sorted(p.name for p in SWEEPS.iterdir() if (p / "results.csv").is_file())
#: The sweep tables are written to 12 significant digits (supercav.report.tables.FLOAT_FORMAT); a re-run
#: on another CPU's kernels may move the last one or two.
RTOL = 1e-9


def test_every_committed_sweep_is_checked_here():
    assert set(sr.SWEEPS) <= set(COMMITTED) and len(COMMITTED) >= 13


@pytest.mark.parametrize("name", [n for n in COMMITTED if n != "case2_n2000"])
def test_the_first_task_of_a_committed_sweep_gives_its_committed_rows(name):
    sweep = sw.load_sweep(ROOT / "data" / "sweeps" / f"{name}.toml", root=ROOT)
    task = sweep.tasks[0]
    outcome = sw.execute_task(task, sweep.context)
    assert outcome["status"] == "ok", outcome["error"]
    assert sw.rows_problem(outcome["rows"], task.task) is None, sw.rows_problem(outcome["rows"], task.task)
    committed = pd.read_csv(SWEEPS / name / "results.csv")
    committed = committed[committed["key"] == task.key[:12]].reset_index(drop=True)
    assert len(committed) == len(outcome["rows"]) > 0, f"{name}: task {task.key[:12]} not in results.csv"
    # the table's rows as the runner builds them (supercav.runner.sweep.collect): spec, then the task's columns
    new = pd.DataFrame([{"key": task.key[:12], **task.as_dict(), **row} for row in outcome["rows"]])
    # columns only other tasks' rows have (the table is their union) are empty in this task's rows
    others = [c for c in committed.columns if c not in new.columns]
    assert [c for c in committed.columns if c in new.columns] == list(new.columns), name
    assert committed[others].isna().all().all(), (name, others)
    for column in new.columns:
        a, b = new[column], committed[column]
        if pd.api.types.is_numeric_dtype(b) and not pd.api.types.is_bool_dtype(b):
            a = pd.to_numeric(a, errors="coerce").astype(float)
            assert np.allclose(a, b.astype(float), rtol=RTOL, atol=0, equal_nan=True), (name, column, list(a), list(b))
        else:
            assert [str(x) for x in a.fillna("")] == [str(x) for x in b.fillna("")], (name, column)
