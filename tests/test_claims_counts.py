"""A count the claims read from a table (``HHt_n_positive``, ``n_positive``, ...) that is NaN, missing or
not a number makes that claim "not evaluated" with the reason, never a ``ValueError`` (issue 24, 5)."""

import numpy as np
import pandas as pd
import pytest

from supercav.studies.claims import CLAIMS, NOT_EVALUATED, TABLES_USED, evaluate_claim_rows, load_tables
from supercav.studies.claims import base as claims

from conftest import ROOT


@pytest.fixture(scope="module")
def tables():
    return load_tables(ROOT / "reports" / "tables", TABLES_USED)


@pytest.mark.parametrize("bad", [np.nan, None, "n/a"])
def test_count_converts_or_raises_not_finite(bad):
    assert claims._count("3", "x") == 3 and claims._count(np.float64(4.0), "x") == 4
    assert claims._count(pd.Series([1.0, 2.0]), "x").tolist() == [1, 2]
    with pytest.raises(claims._NotFinite, match="x is not a count"):
        claims._count(bad, "x")
    with pytest.raises(claims._NotFinite, match="col is not a count"):
        claims._count(pd.Series([1, bad]), "col")


@pytest.mark.parametrize("table, column, claim_id", [("case1_setup", "HHt_n_positive", "C2"),
                                                     ("design_sensitivity", "n_positive", "C3")])
def test_a_nan_count_makes_the_claim_not_evaluated(tables, table, column, claim_id):
    before = evaluate_claim_rows(CLAIMS, tables).set_index("claim_id")
    broken = dict(tables)
    broken[table] = tables[table].astype({column: float}).assign(**{column: np.nan})
    after = evaluate_claim_rows(CLAIMS, broken).set_index("claim_id")
    for variant in ("paper", "consistent"):
        assert before.loc[claim_id, f"verdict_{variant}"] != NOT_EVALUATED
        assert after.loc[claim_id, f"verdict_{variant}"] == NOT_EVALUATED
        assert f"{column} is not a count" in after.loc[claim_id, f"evidence_{variant}"]
