"""No rounding noise written as data (docs/reproducibility.md, issue 32).

A residual of an exact method, an identity's defect, a symmetry error or a converged error is
rounding noise: its digits are those of one CPU's vector kernels. Such a quantity is written as a
bound (a ``*_below`` column, :func:`supercav.report.tables.bound_rounding`), never as a value. These
tests read every table under ``reports/tables/`` and every committed sweep's ``results.csv`` (and the
smoke run's tables) and fail on a value at rounding level against its column's scale, unless the
column is a declared bound column (:data:`BOUND_COLUMNS`, each with its reason).

Run against another regeneration: ``python tests/test_rounding_noise.py OUT`` (OUT: a ``reports``
folder) lists what it finds.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]

#: |v| < RELATIVE * scale and v != 0 is rounding level (issue 32's rule).
RELATIVE = 1e-13

#: (table stem, column pattern) -> why the column holds bounds or rounding-level numbers by design.
BOUND_COLUMNS: dict[tuple[str, str], str] = {
    ("*", r".*_below"): "a bound column: the bound a rounding-level value was checked against "
                        "(supercav.report.tables.bound_rounding, notebook 04's symmetry_defect_below)",
    ("benchmarks", r"max_rel_diff"): "written by `python -m supercav bench`, not by reproduce: the "
                                     "benchmark's agreement of two implementations, on the machine it ran",
    ("scaling_cost", r"max_rel_diff"): "a timing output of notebook 06 (checked by structure only): the "
                                       "agreement of the timed paths, measured on the machine that timed them",
    ("*", r"w|w_rel|w_over_He0_sq"): "a chosen gain penalty (eq. (43)) and its ratio to ||H e_0||^2: a parameter of "
                                     "the grid, small by choice, not a computed value",
    ("*", r"rtol"): "the rank tolerance of the learnable split (N eps), a stated parameter",
    ("other_plants", r"r_cert_trial1_true"): "sigma_min / sigma_max in extended precision where double precision is at "
                                            "its floor (mpmath; column r_cert_trial1_true_from says which): the true "
                                            "value, far below double precision by the plant (|z|^-N)",
    ("other_plants_horizons", r"r_cert_trial1_true"): "as in other_plants, per (plant, horizon)",
    ("other_plants_horizons", r"cond_H_true"): "cond(H) = 1 / r_cert(1), its true value (extended precision below "
                                               "the floor): it spans 2 to 1e114 over the cases, so a small value "
                                               "beside the median is a well-conditioned case, not rounding noise",
    ("speed_robustness", r"certified_radius_trial_1"): "sigma_min / sigma_max from extended precision (mpmath, "
                                                       "notebook 11's learnable_part): the true value, far below "
                                                       "double precision by the plant (|z|^-N), not rounding noise",
}


def _is_bound_column(stem: str, column: str) -> bool:
    return any(t in ("*", stem) and re.fullmatch(p, column) for t, p in BOUND_COLUMNS)


def column_scale(values: pd.Series) -> float:
    """The column's scale: max(1, median of its finite nonzero magnitudes).

    The median, not the maximum: a column that holds a diverging run (1e21) beside converged ones
    would otherwise call every ordinary value rounding noise.
    """
    a = values.abs()
    a = a[np.isfinite(a) & (a > 0)]
    return max(1.0, float(a.median())) if len(a) else 1.0


#: Columns that name things, not quantities: a sweep's shard key (12 hex digits, some all decimal digits,
#: e.g. 088310438900) and the seeds.
IDENTIFIERS = ("key", "seed")


def rounding_level_values(csv: Path) -> list[str]:
    """``"table column: value (row i)"`` for each value of ``csv`` at rounding level."""
    stem = csv.parent.name if csv.name == "results.csv" else csv.stem
    frame = pd.read_csv(csv)
    found = []
    for column in frame.columns:
        if _is_bound_column(stem, column) or column in IDENTIFIERS:
            continue
        v = pd.to_numeric(frame[column], errors="coerce")
        if v.notna().sum() == 0 or frame[column].dtype == bool:
            continue
        at = (v.abs() < RELATIVE * column_scale(v)) & (v != 0)
        found += [f"{csv.name if stem == csv.stem else stem + '/results.csv'} {column}: {v[i]:.3g} (row {i})"
                  for i in np.flatnonzero(at.to_numpy())[:3]]
    return found


def table_files(reports: Path) -> list[Path]:
    """Every table a regeneration wrote (``tables/*.csv``) and the committed sweeps' results."""
    return sorted((reports / "tables").glob("*.csv")) + sorted((reports / "sweeps").glob("*/results.csv"))


def test_the_scale_and_the_rule(tmp_path):
    # a converged residual is found; a diverging run's neighbour is not; a bound column is exempt
    (tmp_path / "t.csv").write_text("ratio,energy,ratio_below,flag\n"
                                    "0.5,149,,True\n3e-17,1e21,1e-13,False\n0,0.06,,True\n")
    assert rounding_level_values(tmp_path / "t.csv") == ["t.csv ratio: 3e-17 (row 1)"]
    assert column_scale(pd.Series([1e-3, 2.0, 1e21])) == 2.0
    assert column_scale(pd.Series([0.0, np.nan])) == 1.0


def test_every_declared_table_exists():
    stems = {p.parent.name if p.name == "results.csv" else p.stem for p in table_files(ROOT / "reports")}
    assert {t for t, _ in BOUND_COLUMNS if t != "*"} <= stems


@pytest.mark.parametrize("csv", table_files(ROOT / "reports"), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_committed_tables_hold_no_rounding_noise(csv):
    assert rounding_level_values(csv) == []


@pytest.mark.notebook
def test_regenerated_tables_hold_no_rounding_noise(quick_reports):
    # the smoke run's tables come from the code as it is now, whatever is committed
    found = [f for csv in table_files(quick_reports) for f in rounding_level_values(csv)]
    assert found == []


if __name__ == "__main__":
    hits = [f for csv in table_files(Path(sys.argv[1])) for f in rounding_level_values(csv)]
    print("\n".join(hits) or "no rounding-level values")
    sys.exit(1 if hits else 0)
