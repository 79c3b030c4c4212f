"""The registry of the claims rows (supercav.studies.claims.registry): every row once, the tables it
declares are the tables it reads, each row evaluated once (by notebook 07), and the digits the verdicts rely on come from the writer's declaration."""

import re
from pathlib import Path

import pandas as pd
import pytest

from supercav.report import tables as report_tables
from supercav.runner import sweep as runner_sweep
from supercav.studies import experiments
from supercav.studies.claims import GROUPS, ROW_SPACE, ROWS, evaluate_rows, row
from supercav.studies.claims.base import _verdict_of
from supercav.studies.claims.nonlinear import with_bounds_filled
from supercav.studies.claims.registry import load_tables

ROOT = Path(__file__).resolve().parents[1]
TABLES = ROOT / "reports" / "tables"


def test_every_row_once_with_its_space():
    ids = [r.claim_id for r in ROWS]
    assert len(ids) == len(set(ids)) == len(ROW_SPACE)
    assert ids == [c.claim_id for claims in GROUPS.values() for c in claims]
    assert {r.group for r in ROWS} == set(GROUPS)
    for r in ROWS:
        assert r.reads, f"{r.claim_id} declares no table"
        assert r.falsifier and r.space is ROW_SPACE[r.claim_id]
    assert row("C3b").reads == ("case1_convergence", "case1_strict_decrease")
    with pytest.raises(KeyError, match="no claims row 'C99'"):
        row("C99")


class _Recording(dict):
    """A tables dict that records every name a row asks for."""

    def __init__(self, tables):
        super().__init__(tables)
        self.asked = set()

    def get(self, key, default=None):
        self.asked.add(key)
        return super().get(key, default)

    def __getitem__(self, key):
        self.asked.add(key)
        return super().__getitem__(key)


@pytest.fixture(scope="module")
def every_table():
    names = tuple(p.stem for p in TABLES.glob("*.csv"))
    sweeps = tuple(p.name for p in (ROOT / "reports" / "sweeps").iterdir() if p.is_dir())
    tables = load_tables(TABLES, names, sweeps_dir=ROOT / "reports" / "sweeps", root=ROOT, sweeps=sweeps)
    tables["nonlinear_summary"] = with_bounds_filled(tables["nonlinear_summary"])
    return tables


@pytest.mark.parametrize("claim_id", [r.claim_id for r in ROWS])
def test_a_row_reads_exactly_the_tables_it_declares(every_table, claim_id):
    """Offered every committed table, a row asks for the ones it declares and no other."""
    r = row(claim_id)
    asked = set()
    for variant in ("paper", "consistent"):
        tables = _Recording(every_table)
        _verdict_of(r.claim, tables, variant)
        asked |= tables.asked
    assert asked == set(r.reads)


def test_a_row_without_its_declared_table_is_not_evaluated(every_table):
    for r in ROWS:
        missing = {k: (None if k == r.reads[0] else v) for k, v in every_table.items()}
        verdict, evidence = _verdict_of(r.claim, missing, "paper")
        assert verdict == "not evaluated", (r.claim_id, verdict, evidence)


def test_each_row_is_evaluated_once_by_notebook_07():
    """Only notebook 07 evaluates claims rows (issue 34: the O rows were evaluated in notebooks 10 and 07)."""
    callers = sorted(p.name for p in (ROOT / "notebooks").glob("*.py")
                     if re.search(r"\bevaluate_(rows|claims)\b", p.read_text(encoding="utf-8")))
    assert callers == ["07_claims.py"]


def test_a_group_of_rows_gives_the_claims_tables_verdicts():
    """The O rows evaluated alone (evaluate_rows on the committed tables) are the O rows of the claims table."""
    committed = pd.read_csv(TABLES / "claims.csv", keep_default_na=False).set_index("claim_id")
    o_rows = evaluate_rows(TABLES, groups=("other_plants",)).set_index("claim_id")
    assert list(o_rows.index) == [c.claim_id for c in GROUPS["other_plants"]]
    for col in ("verdict_paper", "verdict_consistent", "evidence_paper", "falsifier", "choices"):
        assert o_rows[col].tolist() == committed.loc[o_rows.index, col].tolist(), col
    assert o_rows.loc["O4", "verdict_paper"] == "true by construction"  # the registry applies by_construction


def test_unknown_group_is_refused():
    with pytest.raises(ValueError, match="groups: expected some of paper, nonlinear, other_plants"):
        evaluate_rows(TABLES, groups=("vehicle",))


def test_the_csv_digits_are_declared_once():
    assert runner_sweep.FLOAT_FORMAT is report_tables.FLOAT_FORMAT
    assert report_tables.FLOAT_FORMAT == f"%.{report_tables.CSV_DIGITS}g"


def test_a_decrease_below_the_threshold_does_not_show_in_the_csv_digits():
    """C3b's below_table_digits_from: TABLE_DIGITS_DECREASE is where the writer's digits stop showing a change."""
    fmt, d = report_tables.FLOAT_FORMAT, experiments.TABLE_DIGITS_DECREASE
    for e in (1.0, 3.7, 0.0123):
        assert float(fmt % (e * (1 - 0.04 * d))) == float(fmt % e)  # well below: invisible in the CSV
        assert float(fmt % (e * (1 - 20 * d))) != float(fmt % e)  # well above: it shows


def test_case1_trials_come_from_the_scenario():
    from supercav.studies.notebook_params import Case1Params
    from supercav.vehicle.params import load_scenario

    scenario = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    assert Case1Params().n_trials == scenario.ilc["n_trials"] == 200
    assert Case1Params(n_trials=7).n_trials == 7


def test_the_tables_c3b_and_o1_read_have_their_declared_columns():
    """The columns declared beside the writers are the committed tables' columns."""
    from supercav.studies.other_plants import STALL_COLUMNS

    sd = pd.read_csv(TABLES / "case1_strict_decrease.csv")
    assert tuple(sd.columns) == experiments.STRICT_DECREASE_COLUMNS == tuple(experiments.STRICT_DECREASE)
    conv = pd.read_csv(TABLES / "case1_convergence.csv")
    assert set(experiments.CONVERGENCE) | {experiments.error_column(c) for c in experiments.CHECKPOINTS} <= set(conv)
    assert tuple(pd.read_csv(TABLES / "other_plants_stalls.csv").columns) == tuple(STALL_COLUMNS)
    assert STALL_COLUMNS.H_H_T == "H+H^T" and experiments.STRICT_DECREASE.n_x_zero == "n_x_zero"


def test_the_writers_write_their_declared_columns():
    from supercav.ilc.algorithms import ClassicalPOILC, run_trials
    from supercav.studies import other_plants as op

    setup = op.reference_setup(horizon=1.0)
    stalls = op.stall_search([(1.0, setup)], 30)
    assert tuple(stalls.columns) == tuple(op.STALL_COLUMNS) and len(stalls) == 1
    res = run_trials(ClassicalPOILC(w=setup.ilc["w"]), setup.problem, 30)
    row = experiments.classical_strict_decrease("paper", res, setup.H, setup.ilc["w"])
    assert tuple(row) == experiments.STRICT_DECREASE_COLUMNS and row["method"] == experiments.CLASSICAL_POILC
    summary = experiments.convergence_summary(res, setup.dt, checkpoints=(0, 2, 30))
    assert set(experiments.CONVERGENCE) | {"e_0", "e_2", "e_30"} <= set(summary)
