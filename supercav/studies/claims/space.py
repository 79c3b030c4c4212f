"""The choices the paper leaves open, declared once, and over which of them each claims row holds.

Every verdict of the claims table is computed at one point of a space of choices that the paper
leaves open (the gain penalty w of eq. (43), the GI step of eq. (54), P_0, the fin design, the
horizon, ...). :data:`CHOICES` declares each choice once: what it is, the paper's value where the
paper gives one, the value of the reproduction and the grid it is judged over. :data:`ROW_SPACE`
says, for every row (C, P, B and O), which choices it depends on, the outcome that would make it
fail (its falsifier) and, for a row that cannot fail, why it is true by construction.

:func:`add_choice_columns` adds to the claims table the columns ``choices``, ``falsifier`` and
``where_<variant>``: where on its grid the row holds and where it fails, from the committed sweeps
and the notebooks' tables (never from a rounded number: the sweeps' verdict quantities are computed
at full precision inside each task). :func:`region_text` is the one rule that turns a grid of
outcomes into that sentence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pandas as pd

from supercav.report.tables import value_or_bound
from supercav.studies.case2 import DELTA_HORIZON as DELTA_HZ
from supercav.studies.claims.base import CLAIMS_TABLE, NOT_EVALUATED, TRUE_BY_CONSTRUCTION
from supercav.studies.fair_comparison import NMP_FAMILY as FAMILY, SPEED_ROBUSTNESS as FRONT
from supercav.studies.nonlinear_vehicle import NONLINEAR_SUMMARY as NS
from supercav.studies.other_plants import PLANT_HORIZONS as OP_HZ, PLANT_PENALTY as PENALTY, STALL_COLUMNS as STALLS
from supercav.studies.section3 import DEFINITENESS_HORIZON as DEF_HZ, DESIGN, GI_MU_SWEEP as GI_MU
from supercav.studies.sweep_tasks import VERDICT_GRID as GRID, VERDICT_GRID_PEERS as PEERS, VERDICT_GRID_SHIFT as SHIFT

__all__ = ["Choice", "CHOICES", "RowSpace", "ROW_SPACE", "TRUE_BY_CONSTRUCTION", "region_text", "add_choice_columns",
           "choices_text", "REGION_TABLES", "REGION_SWEEPS"]

#: Notebook tables the regions read (``tables/NAME.csv``).
REGION_TABLES = ("design_sensitivity", "ilc_definiteness_horizon", "gi_mu_sweep", "case2_delta_horizon",
                 "other_plants_stalls", "nonlinear_summary", "other_plants_penalty", "other_plants_horizons",
                 "nmp_family", "speed_robustness")
#: Committed sweeps the regions read (``reports/sweeps/NAME/results.csv``), as tables "sweep:NAME".
REGION_SWEEPS = ("verdict_grid", "verdict_grid_peers", "verdict_grid_shift")


@dataclass(frozen=True)
class Choice:
    """A choice the paper leaves open (or fixes), once for every row that depends on it."""

    key: str
    what: str
    paper: str
    reproduction: str
    grid: str


CHOICES = {c.key: c for c in (
    Choice("w", "gain penalty w of eq. (43)", "w > 0, no value", "2.5e-7 (data/scenarios/default.toml); "
           "1e-8 on the other plants", "2.5e-12 to 2.5e-5, two points per decade (sweep verdict_grid; "
           "tables/w_sensitivity.csv, also relative to ||H e_0||^2)"),
    Choice("mu", "GI step mu of eq. (54), as a fraction of bound (56)", "below bound (56), no value", "0.9",
           "0.25, 0.5, 0.9, 0.99 (sweep verdict_grid; notebook 03 also past the bound)"),
    Choice("P0", "first compensation matrix P_0", "not given (errata P7)", "0",
           "0 and I (sweep verdict_grid)"),
    Choice("Qd", "scale of Q_d = q I in eq. (52)", "Q_d = -I (Section 4.1)", "-I",
           "x0.5, x1, x2, x4 (Figure 4; sweep verdict_grid)"),
    Choice("design", "fin LQR weights (q_alpha, q_pitch_rate, r_fin)", "not given", "(1, 0.01, 1)",
           "notebook 02's map (9 q_pitch_rate x 3 dt) and the design_map sweep (11 q_pitch_rate x 10 r_fin x 3 dt)"),
    Choice("horizon", "trial length T (N = T / dt samples)", "'a few hundred' samples, no value", "3 s (N = 300)",
           "2, 3, 4 s (sweep verdict_grid); 0.5-6 s for definiteness and ||Delta|| (notebooks 02, 05)"),
    Choice("dt", "sample time", "not given", "0.01 s", "0.005, 0.01, 0.02 s (design map)"),
    Choice("reference", "pitch-rate command (shape, amplitude)", "not given (Goel's command is not available)",
           "smooth pulse, 0.005 rad/s", "0.005 and 0.075 rad/s on the nonlinear vehicle (notebook 08); on the "
           "linear model every ratio ||e_j|| / ||e_0|| is invariant under r -> c r with w -> c^2 w"),
    Choice("tolerance", "what 'reaches' and 'converges' mean", "not given",
           "reaches: ||e_j|| <= 1e-3 ||e_0||; near zero: < 1e-2 ||e_0||; a change below 1e-12 ||e_j|| is "
           "rounding, neither a rise nor a decrease", "fixed"),
    Choice("trials", "number of trials", "not given (the figures show a few tens)", "200 (100 for Case 2)",
           "fixed; the slowest runs re-run longer (notebooks 05, 10)"),
    Choice("uncertainty", "the uncertainty's size and structure", "10 % parameter spread (Section 4.2), "
           "||Delta|| < 1 (Proposition 1), ||Delta|| = 1.2 (Figure 7)", "as the paper",
           "causal families (shifts, LTI, causal random, worst causal one-step), non-causal rank one, "
           "thousands of draws (sweeps case2_*, prop1_*)"),
    Choice("peer gain", "the peers' gains (Arimoto gamma, norm-optimal r, gradient step)", "no peers in the paper",
           "0.5 / h_l, r = 1, 1.9 / ||H||^2", "Arimoto 0.25, 0.5, 1 / h_l; norm-optimal r 1e-3, 1e-2, 1e-1 "
           "||H||^2; gradient 1 and 1.9 / ||H||^2 (sweep verdict_grid_peers)"),
    Choice("x_fin reading", "the sign of x_fin in eqs. (7), (8), (16)", "a distance (text)",
           "both readings (errata, notebook 01)", "the two readings"),
    Choice("plant", "the plant and its horizon (beyond the vehicle)", "the vehicle only",
           "the plants of data/plants/ and the double mass", "notebook 10's plants x 4 horizons"),
    Choice("nonlinear conditions", "noise level, initial-condition spread, cavitator limits",
           "not given (the Conclusion names them)", "data/scenarios/default.toml [nonlinear]",
           "notebook 08's levels and seeds"),
)}


@dataclass(frozen=True)
class RowSpace:
    """What a claims row depends on and how it could fail.

    Attributes
    ----------
    choices : tuple of str
        Keys of :data:`CHOICES` the verdict depends on.
    falsifier : str
        The outcome that would make the row fail.
    by_construction : str
        For a row that cannot fail: why (its verdict is :data:`TRUE_BY_CONSTRUCTION`); else "".
    region : callable or None
        ``region(tables, variant) -> str``: where on the grid of its choices the row holds; None: the
        row is judged at the reproduction point only (``not_swept`` says why).
    not_swept : str
        Why the row has no grid, when ``region`` is None.
    """

    choices: tuple[str, ...]
    falsifier: str
    by_construction: str = ""
    region: Callable | None = field(default=None, compare=False)
    not_swept: str = ""


# --------------------------------------------------------------------------------------
# the one rule that turns a grid of outcomes into a sentence
# --------------------------------------------------------------------------------------
def _fmt(value) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.3g}"
    return str(value)


def _threshold(values: list, ok_by_value: dict) -> tuple[str, object] | None:
    """("<=", t) when ok exactly for values <= t, (">=", t) for values >= t, else None (values sorted)."""
    flags = [bool(ok_by_value[v]) for v in values]
    if all(flags) or not any(flags):
        return None
    k = flags.index(False) if flags[0] else flags.index(True)
    if flags[0] and not any(flags[k:]):
        return "<=", values[k - 1]
    if not flags[0] and all(flags[k:]):
        return ">=", values[k]
    return None


def region_text(points: pd.DataFrame, ok, axes: list[str], units: dict | None = None) -> str:
    """Where ``ok`` holds on a grid of ``points`` (one row a point; ``axes`` its coordinates), in words.

    The rule: the whole grid, or nowhere; else a threshold in one axis, the same for every value of
    the other axes ("holds for w <= 2.5e-8, fails above"); else a threshold in one axis that moves with
    the others (its range and where it is tightest); else the count and the failing values per axis.

    Examples
    --------
    >>> pts = pd.DataFrame({"w": [1e-9, 1e-8, 1e-7] * 2, "mu": [0.5] * 3 + [0.9] * 3})
    >>> region_text(pts, [True, True, False] * 2, ["w", "mu"])
    'holds for w <= 1e-08, fails above (M = 6 points: w 1e-09 to 1e-07, mu 0.5 to 0.9)'
    >>> region_text(pts, [True] * 6, ["w", "mu"])
    'holds on the whole grid (M = 6 points: w 1e-09 to 1e-07, mu 0.5 to 0.9)'
    """
    units = units or {}
    ok = pd.Series(np.asarray(ok, dtype=bool), index=points.index)
    M = len(points)
    if M == 0:
        return "no grid point"
    def axis_span(a) -> str:
        values = sorted(points[a].unique())
        if len(values) == 1:
            return f"{a} {_fmt(values[0])}{units.get(a, '')}"
        if all(isinstance(v, (int, float, np.integer, np.floating)) for v in values):
            return f"{a} {_fmt(values[0])} to {_fmt(values[-1])}{units.get(a, '')}"
        return f"{len(values)} {a}s" if len(values) > 4 else f"{a} {{{', '.join(map(str, values))}}}"
    span = ", ".join(axis_span(a) for a in axes)
    grid = f"M = {M} points: {span}"
    if ok.all():
        return f"holds on the whole grid ({grid})"
    if not ok.any():
        return f"fails on the whole grid ({grid})"
    def numeric(a) -> bool:
        return all(isinstance(v, (int, float, np.integer, np.floating)) for v in points[a].unique())

    for a in axes:  # a threshold in one axis, the same for all others
        values = sorted(points[a].unique())
        by = ok.groupby(points[a])
        if (by.all() == by.any()).all():
            th = _threshold(values, by.all().to_dict()) if numeric(a) else None
            if th is not None:
                op, t = th
                return (f"holds for {a} {op} {_fmt(t)}{units.get(a, '')}, fails {'above' if op == '<=' else 'below'} "
                        f"({grid})")
            good = [v for v in values if by.all()[v]]
            return (f"holds for {a} in {{{', '.join(map(_fmt, good))}}}{units.get(a, '')}, fails at the others "
                    f"({grid})")
    for a in axes:  # a threshold in one (numeric) axis that moves with the others
        rest = [b for b in axes if b != a]
        if not rest or not numeric(a):
            continue
        found = []
        for key, sub in points.groupby(rest):
            values = sorted(sub[a].unique())
            th = _threshold(values, ok[sub.index].groupby(sub[a]).all().to_dict())
            if th is None or not (ok[sub.index].groupby(sub[a]).all() == ok[sub.index].groupby(sub[a]).any()).all():
                if ok[sub.index].all() or not ok[sub.index].any():
                    found.append((None, key, bool(ok[sub.index].all())))
                    continue
                break
            found.append((th, key, None))
        else:
            ops = {th[0] for th, _, _ in found if th is not None}
            if len(ops) == 1:
                op = ops.pop()
                ts = [th[1] for th, _, _ in found if th is not None]
                def at(key):
                    key = key if isinstance(key, tuple) else (key,)
                    return ", ".join(f"{b} = {_fmt(k)}{units.get(b, '')}" for b, k in zip(rest, key))
                tight = min((f for f in found if f[0] is not None),
                            key=lambda f: f[0][1] if op == "<=" else -f[0][1])
                where = at(tight[1])
                every = [at(k) for th, k, allok in found if th is None and allok]
                none = [at(k) for th, k, allok in found if th is None and allok is False]

                def listed(keys):
                    return "; ".join(keys) if len(keys) <= 2 else f"{len(keys)} of the {len(found)} ({', '.join(rest)})"
                extra = ((f"; for every {a} at {listed(every)}" if every else "")
                         + (f"; for no {a} at {listed(none)}" if none else ""))
                span = (f"t = {_fmt(min(ts))}{units.get(a, '')} over the other choices (at {where})"
                        if _fmt(min(ts)) == _fmt(max(ts)) else
                        f"t from {_fmt(min(ts))} to {_fmt(max(ts))}{units.get(a, '')} over the other choices "
                        f"(tightest at {where})")
                return f"holds for {a} {op} t, fails {'above' if op == '<=' else 'below'}, with {span}{extra} ({grid})"
    fails = points[~ok]
    parts = [f"{a} in {{{', '.join(map(_fmt, sorted(fails[a].unique())))}}}" for a in axes if fails[a].nunique()
             < points[a].nunique()]
    return (f"holds at {int(ok.sum())} of {M} points; fails at {len(fails)}"
            + (f" (only where {'; '.join(parts)})" if parts else "") + f" ({grid})")


def choices_text(keys) -> str:
    """The row's choices, each with the paper's value and the reproduction's."""
    return "; ".join(f"{CHOICES[k].key} (paper: {CHOICES[k].paper}; here: {CHOICES[k].reproduction})" for k in keys)


def add_choice_columns(df: pd.DataFrame, tables: dict, variants=("paper", "consistent")) -> pd.DataFrame:
    """The claims table with ``choices``, ``falsifier`` and ``where_<variant>`` for every row.

    A row declared true by construction gets the verdict :data:`TRUE_BY_CONSTRUCTION` (its evidence
    keeps the numbers and gains the reason); a row without a declaration raises KeyError, so that no
    row escapes the declaration.
    """
    out = df.copy()
    choices, falsifiers, wheres = [], [], {v: [] for v in variants}
    for i, r in out.iterrows():
        space = ROW_SPACE[r[CLAIMS_TABLE.claim_id]]
        choices.append(choices_text(space.choices))
        falsifiers.append(space.falsifier)
        for v in variants:
            if space.by_construction and out.at[i, f"verdict_{v}"] != NOT_EVALUATED:
                out.at[i, f"verdict_{v}"] = TRUE_BY_CONSTRUCTION
                out.at[i, f"evidence_{v}"] = f"{out.at[i, f'evidence_{v}']}; why {space.by_construction}"
            if space.region is None:
                wheres[v].append(f"at the reproduction point only: {space.not_swept}")
                continue
            try:
                wheres[v].append(space.region(tables, v))
            except KeyError as exc:
                wheres[v].append(f"not evaluated: table {exc} missing")
    C = CLAIMS_TABLE
    out.insert(out.columns.get_loc(C.criterion) + 1, C.choices, choices)
    out.insert(out.columns.get_loc(C.choices) + 1, C.falsifier, falsifiers)
    for v in variants:
        out.insert(out.columns.get_loc(f"evidence_{v}") + 1, f"where_{v}", wheres[v])
    return out


# --------------------------------------------------------------------------------------
# regions of the rows
# --------------------------------------------------------------------------------------
def _need(tables: dict, name: str) -> pd.DataFrame:
    t = tables.get(name)
    if t is None:
        raise KeyError(name)
    return t


def _static(reason: str) -> Callable:
    return lambda tables, variant: f"independent of the open choices: {reason}"


def _design_region(col_ok: Callable) -> Callable:
    """Over notebook 02's design map (q_pitch_rate x dt at the default q_alpha, r_fin)."""
    def region(tables, variant):
        d = _need(tables, "design_sensitivity")
        d = d[d[DESIGN.variant] == variant].reset_index(drop=True)
        return "design map: " + region_text(d, col_ok(d), [DESIGN.q_pitch_rate, DESIGN.dt], {DESIGN.dt: " s"})
    return region


def _hht_region(tables, variant) -> str:
    d = _need(tables, "design_sensitivity")
    d = d[d[DESIGN.variant] == variant].reset_index(drop=True)
    text = "design map: " + region_text(d, d[DESIGN.n_positive].astype(int) > 0, [DESIGN.q_pitch_rate, DESIGN.dt], {DESIGN.dt: " s"})
    h = tables.get("ilc_definiteness_horizon")
    if h is not None and len(h[h[DEF_HZ.variant] == variant]):
        h = h[h[DEF_HZ.variant] == variant].reset_index(drop=True)
        text += "; horizon: " + region_text(h, h[DEF_HZ.verdict] == "indefinite", [DEF_HZ.horizon_s],
                                          {DEF_HZ.horizon_s: " s"})
    return text


def _grid(tables, variant, method) -> pd.DataFrame:
    g = _need(tables, "sweep:verdict_grid")
    return g[(g[GRID.variant] == variant) & (g[GRID.method] == method)].reset_index(drop=True)


def _value(g: pd.DataFrame, col: str) -> pd.Series:
    """A sweep column with its rounding-level entries (written as ``<col>_below``) replaced by their bound."""
    v = pd.to_numeric(g[col], errors="coerce")
    if f"{col}_below" in g.columns:
        v = v.fillna(pd.to_numeric(g[f"{col}_below"], errors="coerce"))
    return v


GRID_AXES = [GRID.w, GRID.mu_fraction, GRID.horizon]
GRID_UNITS = {GRID.horizon: " s"}


def _grid_region(method: str, ok: Callable, axes=None) -> Callable:
    def region(tables, variant):
        g = _grid(tables, variant, method)
        if g.empty:
            raise KeyError(f"sweep:verdict_grid ({variant}, {method})")
        use = [a for a in (axes or GRID_AXES) if a in g.columns and g[a].nunique() > 1] or [GRID.w]
        return region_text(g, ok(g), use, GRID_UNITS)
    return region


def _near_zero_monotone(g: pd.DataFrame) -> pd.Series:
    """C4, C4b: no rise beyond rounding and ||e_n|| < 1e-2 ||e_0|| (the rows' criterion)."""
    return (g[GRID.rises].astype(int) == 0) & (_value(g, GRID.final_ratio) < 1e-2)


def _converges_region(method: str) -> Callable:
    """C4, C4b: where the row holds (monotone and near zero), and where its monotone half holds (partly)."""
    def region(tables, variant):
        g = _grid(tables, variant, method)
        if g.empty:
            raise KeyError(f"sweep:verdict_grid ({variant}, {method})")
        axes = [a for a in GRID_AXES if g[a].nunique() > 1]
        return (f"monotone and near zero: {region_text(g, _near_zero_monotone(g), axes, GRID_UNITS)}; monotone "
                f"(partly): {region_text(g, g[GRID.rises].astype(int) == 0, axes, GRID_UNITS)}")
    return region


def _qd_ordered(g: pd.DataFrame) -> pd.Series:
    """C5: the final ratio falls strictly with the Q_d scale (columns final_ratio_qd_<scale>, scales ascending)."""
    cols = sorted((c for c in g.columns if c.startswith("final_ratio_qd_") and not c.endswith("_below")),
                  key=lambda c: float(c.rsplit("_", 1)[1]))
    finals = np.column_stack([_value(g, c).to_numpy(float) for c in cols])
    return pd.Series(np.all(np.diff(finals, axis=1) < 0, axis=1), index=g.index)


def _nonlinear_region(row: str) -> Callable:
    """B1-B5 over notebook 08's runs: update models, noise levels, seeds (tables/nonlinear_summary.csv)."""
    def region(tables, variant):
        every = _need(tables, "nonlinear_summary").copy()
        for c in (NS.e_final, NS.floor):  # a rounding-level value is written as its bound (an upper bound)
            if c in every:
                every[c] = value_or_bound(every, c)
        every = every[every[NS.variant] == variant]
        if len(every) and (every[NS.diverged_at].astype(int) == 0).all():
            return "no run (every run of the variant left the model's domain at trial 0: row B0)"
        df = every[every[NS.method] == "proposed"]
        if row in ("B1", "B2"):
            nominal = df[df[NS.condition] == "nominal"]
            levels = sorted(nominal[NS.level].unique())
            runs = nominal[nominal[NS.level] == (levels[0] if row == "B1" else levels[-1])].reset_index(drop=True)
            ok, axes = (runs[NS.monotone].astype(bool) & (runs[NS.e_final] / runs[NS.e_0] <= 1e-2)), [NS.model]
        elif row == "B3":
            ref = df[(df[NS.condition] == "nominal") & (df[NS.model] == "lti")]
            runs = df[df[NS.condition] == "noise"].reset_index(drop=True)
            ok, axes = runs[NS.true_floor].astype(float) > float(ref.loc[ref[NS.level].idxmin(), NS.e_final]), [NS.level,
                                                                                                          NS.seed]
        elif row == "B4":
            key = [NS.level, NS.seed]
            runs = df[df[NS.condition] == "noise"][key + [NS.true_floor]].merge(
                df[df[NS.condition] == "noise_qfilter"][key + [NS.true_floor]], on=key, suffixes=("", "_q"))
            ok, axes = runs["true_floor_q"] < runs[NS.true_floor], key
        else:
            runs = every[every[NS.condition] == "initial_condition"].reset_index(drop=True)
            ok, axes = (runs[NS.diverged_at] < 0) & (runs[NS.e_final] <= runs[NS.e_0]), [NS.method, NS.seed]
        if runs.empty:
            raise KeyError(f"nonlinear_summary ({row} runs)")
        return "notebook 08's runs: " + region_text(runs, ok, [a for a in axes if a in runs.columns])
    return region


ROW_SPACE: dict[str, RowSpace] = {
    "C1": RowSpace(("x_fin reading",), "the fin-to-q transfer function of the variant has no zero in the right "
                   "half-plane", region=_static("an open-loop zero of the vehicle's linearisation; no ILC, design or "
                                                "horizon choice enters (its dependence on the x_fin reading: "
                                                "tables/linearization_errata.csv)")),
    "C2": RowSpace(("design", "dt", "horizon"), "H + H^T has eigenvalues of one sign only", region=_hht_region),
    "C2b": RowSpace(("design", "dt", "horizon"), "H has eigenvalues of both signs (literal reading), or H + H^T "
                    "is sign-definite (meant reading)", region=_hht_region),
    "C3": RowSpace(("w", "design", "dt", "horizon", "tolerance"), "classical POILC reaches 1e-3 ||e_0|| (no "
                   "fixed point above zero)",
                   region=_grid_region("classical POILC", lambda g: g[GRID.stalls].astype(str).str.lower() == "true",
                                       [GRID.w, GRID.horizon])),
    "C3b": RowSpace(("w", "horizon"), "a trial with X_j = <e_j, H e_j> = 0 at e_j != 0 (then eq. (47) gives no "
                    "decrease), or a rise beyond rounding",
                    region=_grid_region("classical POILC", lambda g: (g[GRID.n_x_zero].astype(int) == 0)
                                        & (g[GRID.rises].astype(int) == 0), [GRID.w, GRID.horizon])),
    "C3c": RowSpace(("design", "dt", "w", "tolerance"), "an indefinite design at which classical POILC reaches "
                    "1e-3 ||e_0|| (for 'possible only if')", region=None,
                    not_swept="a counterexample search over the design map and the design_map sweep (evidence)"),
    "C4": RowSpace(("w", "mu", "horizon", "tolerance", "trials"), "a rise beyond rounding, or ||e_n|| >= 1e-2 "
                   "||e_0|| after the trials",
                   region=_converges_region("adaptive POILC (P0 = 0)")),
    "C4b": RowSpace(("w", "mu", "horizon", "tolerance", "trials"), "from P_0 = I: a rise beyond rounding, or "
                    "||e_n|| >= 1e-2 ||e_0|| after the trials",
                    region=_converges_region("adaptive POILC (P0 = I)")),
    "C5": RowSpace(("Qd", "w", "mu", "horizon"), "a larger Q_d scale ends with an error at least as large",
                   region=_grid_region("adaptive POILC (P0 = 0)", _qd_ordered)),
    "C6": RowSpace(("w", "mu", "horizon"), "||e_2|| >= ||e_0|| (the LQR alone)",
                   region=_grid_region("adaptive POILC (P0 = 0)", lambda g: _value(g, GRID.e2_ratio) < 1)),
    "C7": RowSpace(("mu", "horizon"), "GI diverges or stalls for a mu below bound (56)",
                   by_construction="true by construction: with A = H, B = H^T the GI residual evolves by the modes "
                   "1 - mu (lambda_i + lambda_j) of H H^T (lambda_i its eigenvalues), and bound (56) is exactly "
                   "where the largest of them reaches -1 (tests/test_gi.py checks the modes)",
                   region=lambda tables, variant: "by construction on every H and every mu below the bound; the "
                   "runs: " + region_text(*_gi_points(tables, variant), [GI_MU.mu_fraction])),
    "C8": RowSpace(("uncertainty", "horizon"), "no ||Delta||_2 >= 0.2 among the draws, the corners and the sweep",
                   region=lambda tables, variant: _delta_horizon_region(tables, variant)),
    "C9": RowSpace(("uncertainty", "w", "horizon"), "no causal Delta with ||Delta|| < 1 makes ||e_j|| rise "
                   "(the 'for all' claim fails on one counterexample)",
                   region=lambda tables, variant: _prop1_region(tables, variant, SHIFT.rises)),
    "C9b": RowSpace(("uncertainty", "w", "horizon"), "eq. (60) holds on every trial of every causal run with "
                    "||Delta|| < 1", region=lambda tables, variant: _prop1_region(tables, variant, SHIFT.eq60_violations)),
    "C10": RowSpace(("uncertainty",), "a guarantee for ||Delta|| = 1.2",
                    by_construction="true by construction: Delta = -1.2 I is a causal plant with ||Delta|| = 1.2 "
                    "that flips the plant's sign, (I + Delta) H = -0.2 H, so every update moves the error the wrong "
                    "way and no guarantee can hold at that size (tests/test_claims_space.py runs it)",
                    region=None, not_swept="the size is the paper's"),
    "C11": RowSpace(("peer gain", "w", "horizon"), "no conventional method reaches 1e-3 ||e_0|| before the "
                    "proposed method", region=lambda tables, variant: _peers_region(tables, variant)),
    "P1c": RowSpace(("uncertainty", "w", "mu", "horizon", "P0", "Qd"), "a rise at a trial t of a plant fixed on "
                    "trials t-1 and t with ||Delta||_2 <= r_cert(t) (the bracket's ordering, certified <= exact <= "
                    "causal radius, is true by construction and not evidence)",
                    region=lambda tables, variant: _prop1_region(tables, variant, SHIFT.p1c_rises)),
    "B0": RowSpace(("design",), "the fin LQR of the variant leaves a closed-loop pole of the true Jacobian "
                   "outside the unit circle", region=None, not_swept="the default design (its map over the "
                   "weights is linear: notebook 02)"),
    **{b: RowSpace(("reference", "nonlinear conditions", "w", "trials"), falsifier, region=region,
                   not_swept="" if region else "one run per method at notebook 08's cavitator limits")
       for b, falsifier, region in (
           ("B1", "a rise or a final ratio above 1e-2 at the default amplitude", _nonlinear_region("B1")),
           ("B2", "a rise or a final ratio above 1e-2 at 0.075 rad/s", _nonlinear_region("B2")),
           ("B3", "a true floor at or below the noise-free final error", _nonlinear_region("B3")),
           ("B4", "the Q-filter raises the true floor at every level", _nonlinear_region("B4")),
           ("B5", "a run that diverges or ends above ||e_0||", _nonlinear_region("B5")),
           ("B6", "an unconstrained method ends below the constrained norm-optimal ILC on the saturating plant",
            None))},
    "O1": RowSpace(("plant", "horizon", "w"), "an indefinite (plant, horizon) where classical POILC reaches no "
                   "fixed point above the reachable floor", region=lambda tables, variant: _stall_cases(tables, False)),
    "O2": RowSpace(("plant", "horizon", "w"), "a definite (plant, horizon) with a classical fixed point above the "
                   "floor", region=lambda tables, variant: _stall_cases(tables, True)),
    "O3": RowSpace(("plant", "w", "P0", "tolerance"), "a (plant, P_0) run that does not reach 1e-3 ||e_0||",
                   region=lambda tables, variant: _penalty_region(tables)),
    "O4": RowSpace(("plant", "P0"), "a rise beyond rounding on the perfect model",
                   by_construction="true by construction: alpha = 0 is feasible in eq. (43), so the optimal gain "
                   "gives ||e_(j+1)||^2 + w alpha^2 <= ||e_j||^2 on any plant with a perfect model (eq. (51))",
                   region=None, not_swept="holds on any plant"),
    "O5": RowSpace(("plant", "horizon"), "r_cert(1) >= 1e-3 on a plant with a discrete zero outside the unit "
                   "circle", region=lambda tables, variant: _horizon_region(
                       tables, lambda h: h[OP_HZ.certifies_0_001].astype(str).str.lower().isin(["true", "1"]))),
    "O6": RowSpace(("plant", "horizon"), "the model inverse runs (cond(H) <= 1e12) on a plant with a discrete "
                   "zero outside the unit circle", region=lambda tables, variant: _horizon_region(
                       tables, lambda h: ~h[OP_HZ.model_inverse_applicable].astype(str).str.lower().isin(["true", "1"]))),
    "O7": RowSpace(("plant", "w", "trials"), "a plant where classical POILC's fixed point lies below adaptive "
                   "POILC's final error (not by construction: adaptive POILC from P_0 = 0 cannot stall above the "
                   "floor, but it may still be slower than classical POILC was to reach its fixed point)",
                   region=None, not_swept="notebook 10's plants at w = 1e-8"),
    "F1": RowSpace(("plant", "horizon", "w", "peer gain", "tolerance", "trials"), "a family member (or a plant, "
                   "rule members) where norm-optimal ILC reaches 1e-3 of the learnable part and adaptive POILC does "
                   "not", region=lambda tables, variant: _family_reach_region(tables)),
    "F2": RowSpace(("plant", "horizon", "tolerance", "trials"), "a run that reaches 1e-3 of the learnable part, "
                   "with ||e*|| >= 1e-3 ||e_0||, whose final ||e_n|| differs from ||e*|| by more than 1 %",
                   region=lambda tables, variant: _family_plateau_region(tables)),
    "F3": RowSpace(("w", "peer gain", "uncertainty", "tolerance", "trials"), "another (method, tuning) of the "
                   "vehicle that is both faster to 1e-3 of the learnable part and more robust (larger radius_min) "
                   "than every tuning of adaptive POILC (P_0 = 0)",
                   region=lambda tables, variant: _front_region(tables, variant)),
}


def _gi_points(tables, variant):
    t = _need(tables, "gi_mu_sweep")
    t = t[(t[GI_MU.variant] == variant) & (t[GI_MU.mu_fraction].astype(float) < 1)].reset_index(drop=True)
    return t, t[GI_MU.converged].astype(str).str.lower().isin(["true", "1"])


def _delta_horizon_region(tables, variant) -> str:
    h = _need(tables, "case2_delta_horizon")
    h = h[h[DELTA_HZ.variant] == variant].reset_index(drop=True)
    return "largest ||Delta|| of the draws per horizon: " + region_text(
        h, h[DELTA_HZ.delta_max].astype(float) < 0.2, [DELTA_HZ.horizon_s], {DELTA_HZ.horizon_s: " s"})


def _prop1_region(tables, variant, column) -> str:
    """C9, C9b, P1c over (w, horizon): the causal shifts c S^k with |c| < 1 of the verdict_grid_shift sweep."""
    g = _need(tables, "sweep:verdict_grid_shift")
    g = g[(g[SHIFT.variant] == variant) & (g[SHIFT.level].astype(float) < 1)]
    if g.empty:
        raise KeyError(f"sweep:verdict_grid_shift ({variant})")
    pts = g.groupby([SHIFT.w, SHIFT.horizon], as_index=False).agg(n=(column, "size"), bad=(column, lambda c: int((c > 0).sum())))
    return (f"{int(pts['n'].iloc[0])} causal shifts c S^k (|c| < 1) per (w, horizon): "
            + region_text(pts, pts["bad"] == 0, [SHIFT.w, SHIFT.horizon], GRID_UNITS))


def _peers_region(tables, variant) -> str:
    """C11 over (w, mu, horizon) and the peers' tunings: it fails where a conventional method reaches 1e-3 ||e_0||
    before adaptive POILC (P_0 = 0); where H + H^T is definite its premise does not arise."""
    peers = _need(tables, "sweep:verdict_grid_peers")
    peers = peers[peers[PEERS.variant] == variant]
    grid = _grid(tables, variant, "adaptive POILC (P0 = 0)")
    if peers.empty or grid.empty:
        raise KeyError(f"sweep:verdict_grid_peers ({variant})")
    indefinite = peers.groupby(PEERS.horizon)[PEERS.indefinite].first().astype(str).str.lower() == "true"
    if not indefinite.any():
        return "the premise (an indefinite H + H^T) arises at none of the grid's horizons"
    grid = grid[grid[GRID.horizon].isin(indefinite[indefinite].index)].reset_index(drop=True)
    best = peers.assign(t=pd.to_numeric(peers[PEERS.trials_to_1e_3], errors="coerce")).groupby(PEERS.horizon)["t"].min()
    first = best.reindex(grid[GRID.horizon]).to_numpy(float)
    prop = pd.to_numeric(grid[GRID.trials_to_1e_3], errors="coerce").to_numpy(float)
    faster = np.isfinite(first) & (~np.isfinite(prop) | (first < prop))
    text = region_text(grid, ~faster, GRID_AXES, GRID_UNITS)
    n_tunings = peers.groupby(PEERS.horizon).size().iloc[0]
    return f"against the best of {n_tunings} peer tunings per horizon: {text}"


def _penalty_region(tables) -> str:
    """O3 over the gain penalty on notebook 10's plants: the constant w and the error-scaled w_0 (its factors)."""
    t = _need(tables, "other_plants_penalty")
    t = t[t[PENALTY.method].astype(str).str.startswith("adaptive POILC")].reset_index(drop=True)
    penalty = [p if p == "constant" else f"error-scaled x{f:g}" for p, f in zip(t[PENALTY.penalty], t[PENALTY.w0_factor])]
    pts = t.assign(penalty=penalty, P0=t[PENALTY.method].str.extract(r"\(P0 = (\w+)\)")[0])
    ok = pd.to_numeric(pts[PENALTY.trials_to_1e_3], errors="coerce").notna()
    return "(plant, P_0, penalty): " + region_text(pts, ok, [PENALTY.plant, "P0", PENALTY.penalty])


def _horizon_region(tables, ok) -> str:
    """O5, O6 over (plant, horizon) of notebook 10's certificate horizons (tables/other_plants_horizons.csv):
    where ``ok`` holds among the cases with a discrete zero outside the unit circle."""
    t = _need(tables, "other_plants_horizons")
    cases = t[t[OP_HZ.zeros_outside_unit_circle].astype(int) > 0].reset_index(drop=True)
    return "(plant, horizon) cases: " + region_text(cases, ok(cases), [OP_HZ.plant, OP_HZ.horizon_s],
                                                    {OP_HZ.horizon_s: " s"})


def _family_reach_region(tables) -> str:
    """F1 over the family (kind, zero position, N, reference) where norm-optimal ILC reaches the target."""
    fam = _need(tables, "nmp_family")
    col = FAMILY.trials_to_0_001_learnable
    key = [FAMILY.kind, FAMILY.position, FAMILY.N, FAMILY.reference]
    no = fam[fam[FAMILY.method].astype(str).str.startswith("norm-optimal")].set_index(key)[col]
    no = no[pd.to_numeric(no, errors="coerce").notna()]
    parts = []
    for m in ("adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)"):
        ad = pd.to_numeric(fam[fam[FAMILY.method] == m].set_index(key)[col], errors="coerce").reindex(no.index)
        pts = no.index.to_frame(index=False)
        parts.append(f"{m}: " + region_text(pts, ad.notna().to_numpy(), key[:3]))
    return "family members where norm-optimal ILC reaches the target: " + "; ".join(parts)


def _family_plateau_region(tables) -> str:
    """F2 over the family runs that reach the target with ||e*|| >= 1e-3 ||e_0||."""
    fam = _need(tables, "nmp_family")
    unl = pd.to_numeric(fam[FAMILY.unlearnable_norm], errors="coerce")
    reach = pd.to_numeric(fam[FAMILY.trials_to_0_001_learnable], errors="coerce").notna()
    runs = fam[reach & (unl >= 1e-3 * fam[FAMILY.e0_norm])].reset_index(drop=True)
    ok = pd.to_numeric(runs[FAMILY.plateau_vs_unlearnable], errors="coerce") <= 1e-2
    return "family runs: " + region_text(runs, ok.to_numpy(), [FAMILY.kind, FAMILY.position, FAMILY.N,
                                                                FAMILY.method])


def _front_region(tables, variant) -> str:
    """F3 over adaptive POILC's tuning family on the variant's vehicle (tables/speed_robustness.csv)."""
    f = _need(tables, "speed_robustness")
    f = f[(f[FRONT.plant] == f"vehicle_{variant}") & (f[FRONT.method] == "adaptive POILC (P0 = 0)")].reset_index(drop=True)
    if f.empty:
        raise KeyError(f"speed_robustness (vehicle_{variant})")
    ok = f[FRONT.pareto].astype(str).str.lower().isin(["true", "1"])
    return "adaptive POILC (P0 = 0) over w / ||H e_0||^2: " + region_text(f, ok.to_numpy(), [FRONT.tuning])


def _stall_cases(tables, definite: bool) -> str:
    t = _need(tables, "other_plants_stalls")
    cases = t[t[STALLS.H_H_T] == ("definite" if definite else "indefinite")].reset_index(drop=True)
    ok = cases[STALLS.stalls].astype(str).str.lower().isin(["true", "1"]) != definite
    return "(plant, horizon) cases: " + region_text(cases, ok, [STALLS.plant, STALLS.horizon_s],
                                                    {STALLS.horizon_s: " s"})
