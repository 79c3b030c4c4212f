"""Claims beyond the paper (ids B1, B2, ...): the ILC on the nonlinear vehicle (notebook 08).

Rows in the same form as :func:`supercav.studies.claims.evaluate_claims`, evaluated from
``tables/nonlinear_summary.csv`` (one row per run of notebook 08). Notebook 07 appends them to
the claims table. A missing table gives "not evaluated". The paper makes none of these
claims; its Conclusion names noise, initial-condition error and the yaw channel as open, and
Section 4 says the vehicle is nonlinear. Verdicts: ``holds`` (no counterexample among the M
runs tried, M given), ``partly``, ``fails``, ``not testable`` (every run left the model's domain
at trial 0, before any learning: row B0 says why), ``not evaluated``.

Row B0 (from ``tables/nonlinear_fin_lqr.csv``) is about the loop itself: whether the fin LQR
designed on the variant's linearisation stabilises the nonlinear vehicle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from supercav.report.tables import value_or_bound
from supercav.studies.nonlinear_vehicle import NONLINEAR_FIN_LQR as FIN, NONLINEAR_SUMMARY as NS
from supercav.studies.claims.base import FAILS, HOLDS, NOT_TESTABLE, PARTLY, Claim, _finite, _table, evaluate_claim_rows, read_tables

__all__ = ["BEYOND_CLAIMS", "evaluate_beyond_claims"]

SUMMARY = "nonlinear_summary.csv"
FIN_LQR = "nonlinear_fin_lqr"


def _runs(df: pd.DataFrame, variant: str, **eq) -> pd.DataFrame:
    m = df[NS.variant] == variant
    for k, v in eq.items():
        m &= df[k] == v
    out = df[m]
    if out.empty:
        raise KeyError(f"no {variant} runs with {eq}")
    return out


class _Untestable(Exception):
    """Every run of a row left the model's domain at trial 0: no ILC trial was exercised."""


def _diverged(runs: pd.DataFrame) -> str | None:
    """None when no run left the domain; raises :class:`_Untestable` when all did at trial 0."""
    bad = runs[runs[NS.diverged_at] >= 0]
    if bad.empty:
        return None
    if len(bad) == len(runs) and int(bad[NS.diverged_at].max()) == 0:
        raise _Untestable("every run left the model's domain at trial 0, before any update (row B0: the fin LQR "
                          f"does not stabilise it); runs: {len(runs)}")
    return (f"{len(bad)} of {len(runs)} runs left the model's domain (first at trial "
            f"{int(bad[NS.diverged_at].min())})")


def _monotone(level_pick):
    def evaluate(df, variant):
        nominal = df[(df[NS.variant] == variant) & (df[NS.condition] == "nominal")]
        if nominal.empty:
            raise KeyError(f"no nominal {variant} runs")
        level = level_pick(sorted(nominal[NS.level].unique()))
        runs = _runs(df, variant, condition="nominal", method="proposed", level=level)
        msg = _diverged(runs)
        if msg:
            return "fails", f"at {level:g} rad/s: {msg}"
        parts, ok = [], True
        for _, r in runs.iterrows():
            ratio = r[NS.e_final] / r[NS.e_0]
            good = bool(r[NS.monotone]) and ratio <= 1e-2
            ok &= good
            parts.append(f"model {r[NS.model]}: monotone {'yes' if r[NS.monotone] else 'no'} "
                         f"(max ||e_j+1||/||e_j|| = {r[NS.max_rise_ratio]:.4g}), ||e_{int(r[NS.trials])}||/||e_0|| "
                         f"= {ratio:.3g}")
        return ("holds" if ok else "fails"), f"at {level:g} rad/s, {len(runs)} runs: " + "; ".join(parts)
    return evaluate


def _noise_floor_unfiltered(df, variant):
    """B3 on the true error: the learnt inputs replayed on the noise-free loop (``true_floor``)."""
    runs = _runs(df, variant, condition="noise", method="proposed")
    msg = _diverged(runs)
    if msg:
        return FAILS, msg
    ref = _runs(df, variant, condition="nominal", method="proposed", model="lti")
    ref = ref[np.isclose(ref[NS.level], ref[NS.level].min())]
    e_ref = _finite(ref[NS.e_final].iloc[0], "the noise-free run's final error")
    true = runs[NS.true_floor].astype(float)
    above = bool(np.all(true > e_ref))
    ratio = true / runs[NS.noise_floor]
    meas = runs[NS.floor] / runs[NS.noise_floor]
    text = ", ".join(f"sigma {lv:g}: true floor / (sigma sqrt N) = {g.min():.3g}-{g.max():.3g}"
                     for lv, g in ratio.groupby(runs[NS.level]))
    ev = (f"true floor above the noise-free ||e_n|| = {e_ref:.3g} in {int((true > e_ref).sum())} of {len(runs)} runs "
          f"(levels x seeds); {text}; context: the measured floor / (sigma sqrt N) = {meas.min():.3g}-"
          f"{meas.max():.3g} is at least about 1 by construction")
    return (HOLDS if above else FAILS), ev


def _noise_floor_filtered(df, variant):
    """B4 on the true error: the filtered true floor against the unfiltered one, per (sigma, seed)."""
    plain = _runs(df, variant, condition="noise", method="proposed")
    filt = _runs(df, variant, condition="noise_qfilter", method="proposed")
    msg = _diverged(plain) or _diverged(filt)
    if msg:
        return FAILS, msg
    key = [NS.level, NS.seed]
    m = plain[key + [NS.true_floor, NS.noise_floor]].merge(filt[key + [NS.true_floor]], on=key,
                                                                  suffixes=("", "_q"))
    lower = m["true_floor_q"] < m[NS.true_floor]
    text = ", ".join(
        f"sigma {lv:g}: filtered/unfiltered true floor {(g['true_floor_q'] / g[NS.true_floor]).min():.3g}-"
        f"{(g['true_floor_q'] / g[NS.true_floor]).max():.3g}, filtered / (sigma sqrt N) "
        f"{(g['true_floor_q'] / g[NS.noise_floor]).mean():.3g}"
        for lv, g in m.groupby(NS.level))
    n_low = int(lower.sum())
    verdict = HOLDS if n_low == len(m) else (PARTLY if n_low else FAILS)
    return verdict, f"true floor lower in {n_low} of {len(m)} (level, seed) pairs; {text}"


def _initial_condition(df, variant):
    runs = _runs(df, variant, condition="initial_condition")
    msg = _diverged(runs)
    if msg:
        return "fails", msg
    bounded = runs[NS.e_final] <= runs[NS.e_0]
    parts = [f"{meth}: floor / ||e_0|| = {(g[NS.floor] / g[NS.e_0]).min():.3g}-{(g[NS.floor] / g[NS.e_0]).max():.3g}"
             for meth, g in runs.groupby(NS.method)]
    verdict = "holds" if bool(bounded.all()) else "fails"
    return verdict, (f"{len(runs)} runs (methods x seeds), none diverged, final below e_0 in "
                     f"{int(bounded.sum())}; " + "; ".join(parts))


#: The constrained update of B6 and the unconstrained updates it is compared with.
CONSTRAINED = "constrained norm-optimal (box + rate, QP)"


def _limits(df, variant):
    """B6: the constrained update (box and rate limit in the QP) against the unconstrained
    methods, raw (winding up on the saturating plant) and clipped to the box each trial."""
    runs = _runs(df, variant, condition="input_limits")
    msg = _diverged(runs)
    if msg:
        return FAILS, msg
    con = runs[runs[NS.method] == CONSTRAINED]
    if con.empty:
        raise KeyError(f"no {CONSTRAINED!r} run")
    con = con.iloc[0]
    others = runs[~runs[NS.method].astype(str).str.startswith("constrained")]
    best = others.loc[others[NS.e_final].astype(float).idxmin()]
    ok = con[NS.e_final] <= float(best[NS.e_final]) * (1 + 1e-6) + 1e-12
    parts = [f"{r[NS.method]}: ||e_final|| = {r[NS.e_final]:.3g}, saturated {100 * r[NS.saturated_fraction]:.1f} %"
             for _, r in runs.iterrows()]
    head = (f"{CONSTRAINED} ||e_n|| = {con[NS.e_final]:.3g} against the best other {float(best[NS.e_final]):.3g} "
            f"({best[NS.method]})")
    return (HOLDS if ok else FAILS), head + f"; ||e_0|| = {float(con[NS.e_0]):.3g}; " + "; ".join(parts)


def _fin_lqr_stabilises(tables, variant):
    """B0: the variant's fin LQR on the true Jacobian (the nonlinear vehicle at trim) and trial 0."""
    t = _table(tables, FIN_LQR)
    r = t[t[FIN.variant] == variant]
    if r.empty:
        raise KeyError(f"no {variant} row in {FIN_LQR}")
    r = r.iloc[0]
    rho = _finite(r[FIN.closed_loop_max_modulus], "closed-loop pole modulus")
    ok = rho < 1 and int(r[FIN.trial0_exit_sample]) < 0
    ev = (f"closed-loop pole moduli with this gain on the true Jacobian {r[FIN.closed_loop_moduli]} "
          f"(growth rate {float(r[FIN.closed_loop_growth_rate]):+.3g} 1/s); open-loop vehicle poles "
          f"{r[FIN.open_loop_poles]} 1/s; on the design model the moduli are {r[FIN.design_moduli]}; trial 0 of the "
          + (f"nonlinear run leaves the domain at t = {float(r[FIN.trial0_exit_time_s]):.2f} s"
             if int(r[FIN.trial0_exit_sample]) >= 0 else "nonlinear run stays in the domain"))
    return (HOLDS if ok else FAILS), ev


def _on_summary(evaluate):
    """An evaluator of the loaded tables from one of the nonlinear summary's DataFrame."""
    def on_tables(tables: dict, variant: str):
        try:
            return evaluate(_table(tables, SUMMARY[:-4]), variant)
        except _Untestable as exc:
            return NOT_TESTABLE, str(exc)
    return on_tables


BEYOND_CLAIMS = [
    Claim("B0", "Beyond the paper: the fin LQR designed on the variant's linearisation (for paper: eqs. (27)-(28)) "
          "stabilises the nonlinear vehicle", "not in the paper (its 'conventional LQR', Figure 5, runs on the "
          "linear model only)", "the largest closed-loop pole modulus of that gain on the true Jacobian (the "
          "nonlinear model at trim, ZOH) is below 1 and trial 0 of notebook 08's nonlinear run stays in the domain",
          "figures/08_nominal_paper.png", _fin_lqr_stabilises,
          reads=("nonlinear_fin_lqr",)),
    Claim("B1", "Beyond the paper: the proposed method converges monotonically on the nonlinear "
          "vehicle (default command amplitude)", "not in the paper (Section 4 calls the vehicle "
          "nonlinear; every trial of Sections 4.1-4.2 runs on the linear model)",
          "nonlinear sampled-data loop as the true plant; ||e_j+1|| <= ||e_j|| (1 + 1e-9) + 1e-12 "
          "for every trial and ||e_n|| / ||e_0|| <= 1e-2, with the update's model (a) lifted LTI at "
          "trim and (b) LTV re-linearised", "figures/08_nominal_consistent.png", _on_summary(_monotone(min)),
          reads=("nonlinear_summary",)),
    Claim("B2", "Beyond the paper: the same at a larger amplitude where the nonlinearity matters "
          "(inside the small-angle bound)", "not in the paper", "as B1 at notebook 08's "
          "large_amplitude (nonlinear_validity.csv gives its peaks and gap to the lifted model)",
          "figures/08_nominal_consistent.png", _on_summary(_monotone(max)),
          reads=("nonlinear_summary",)),
    Claim("B3", "Beyond the paper: random measurement noise leaves a floor on the true tracking error",
          "Conclusion: 'zero convergence ... may be weakened by measurement noise'",
          "proposed method, model (a), noise on q at each sigma and seed: the true floor (each trial's learnt "
          "input replayed on the noise-free loop, mean ||r - q|| over the last 10 trials) is above the "
          "noise-free run's ||e_n|| in every run; true floor / (sigma sqrt N) is reported, the measured floor "
          "(at least about sigma sqrt N by construction) is context", "figures/08_noise_floor_consistent.png",
          _on_summary(_noise_floor_unfiltered),
          reads=("nonlinear_summary",)),
    Claim("B4", "Beyond the paper: a zero-phase Q-filter lowers the noise floor", "Conclusion: 'may "
          "be coped with using some filters'", "same runs with a Butterworth Q-filter applied "
          "forward and backward to the update: filtered true floor < unfiltered true floor for every "
          "(sigma, seed)", "figures/08_noise_floor_consistent.png", _on_summary(_noise_floor_filtered),
          reads=("nonlinear_summary",)),
    Claim("B5", "Beyond the paper: under initial-condition error the error stays bounded at a floor",
          "Conclusion: 'misuse of initial condition may cause a problem to achieve zero convergence'",
          "x_0 drawn about trim every trial (scenario sigma_alpha, sigma_q), every method and seed: "
          "no divergence and ||e_n|| <= ||e_0||; the floor / ||e_0|| is reported",
          "figures/08_initial_condition_consistent.png", _on_summary(_initial_condition),
          reads=("nonlinear_summary",)),
    Claim("B6", "Beyond the paper: within cavitator deflection limits, the constrained norm-optimal "
          "ILC tracks at least as well as the unconstrained methods on the saturating plant",
          "not in the paper", "limits of the scenario's [nonlinear] section as plant saturation (magnitude and "
          "rate), at the larger amplitude: ||e_n|| of the constrained norm-optimal update (a QP with the box and "
          "the rate limit, OSQP) <= the best of the unconstrained methods, raw and with the input clipped to "
          "the box each trial", "figures/08_input_limits_consistent.png", _on_summary(_limits),
          reads=("nonlinear_summary",)),
]


def evaluate_beyond_claims(tables_dir: str | Path, variants=("paper", "consistent")) -> pd.DataFrame:
    """Evaluate :data:`BEYOND_CLAIMS` from ``tables_dir/nonlinear_summary.csv`` (and
    ``nonlinear_fin_lqr.csv`` for B0).

    Returns
    -------
    DataFrame
        The columns of :func:`supercav.studies.claims.evaluate_claims`.
    """
    tables = read_tables(tables_dir, (SUMMARY[:-4], FIN_LQR))
    if tables.get(SUMMARY[:-4]) is not None:
        tables[SUMMARY[:-4]] = with_bounds_filled(tables[SUMMARY[:-4]])
    return evaluate_claim_rows(BEYOND_CLAIMS, tables, variants)


def with_bounds_filled(summary: pd.DataFrame, columns=(NS.e_final, NS.floor)) -> pd.DataFrame:
    """``nonlinear_summary`` with a rounding-level ``e_final`` / ``floor`` (written as a bound, the
    ``*_below`` column: :func:`supercav.studies.nonlinear_vehicle.floor_summary`) replaced by that
    upper bound, so that "at most x" checks read it."""
    out = summary.copy()
    for c in columns:
        if c in out:
            out[c] = value_or_bound(out, c)
    return out
