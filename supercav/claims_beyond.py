"""Claims beyond the paper (ids B1, B2, ...): the ILC on the nonlinear vehicle (notebook 08).

Rows in the same form as :func:`supercav.claims.evaluate_claims`, evaluated from
``tables/nonlinear_summary.csv`` (one row per run of notebook 08). Notebook 07 appends them to
the claims table. A missing table gives "not evaluated". The paper makes none of these
claims; its Conclusion names noise, initial-condition error and the yaw channel as open, and
Section 4 says the vehicle is nonlinear. Verdicts: ``holds`` (no counterexample among the M
runs tried, M given), ``partly``, ``fails``, ``not evaluated``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .claims import Claim, _table, evaluate_claim_rows, load_tables

__all__ = ["BEYOND_CLAIMS", "evaluate_beyond_claims"]

SUMMARY = "nonlinear_summary.csv"


def _runs(df: pd.DataFrame, variant: str, **eq) -> pd.DataFrame:
    m = df["variant"] == variant
    for k, v in eq.items():
        m &= df[k] == v
    out = df[m]
    if out.empty:
        raise KeyError(f"no {variant} runs with {eq}")
    return out


def _diverged(runs: pd.DataFrame) -> str | None:
    bad = runs[runs["diverged_at"] >= 0]
    if bad.empty:
        return None
    return (f"{len(bad)} of {len(runs)} runs left the model's domain (first at trial "
            f"{int(bad['diverged_at'].min())}): the fin LQR of this variant does not stabilise the "
            "nonlinear vehicle")


def _monotone(level_pick):
    def evaluate(df, variant):
        nominal = df[(df["variant"] == variant) & (df["condition"] == "nominal")]
        if nominal.empty:
            raise KeyError(f"no nominal {variant} runs")
        level = level_pick(sorted(nominal["level"].unique()))
        runs = _runs(df, variant, condition="nominal", method="proposed", level=level)
        msg = _diverged(runs)
        if msg:
            return "fails", f"at {level:g} rad/s: {msg}"
        parts, ok = [], True
        for _, r in runs.iterrows():
            ratio = r["e_final"] / r["e_0"]
            good = bool(r["monotone"]) and ratio <= 1e-2
            ok &= good
            parts.append(f"model {r['model']}: monotone {'yes' if r['monotone'] else 'no'} "
                         f"(max ||e_j+1||/||e_j|| = {r['max_rise_ratio']:.4g}), ||e_{int(r['trials'])}||/||e_0|| "
                         f"= {ratio:.3g}")
        return ("holds" if ok else "fails"), f"at {level:g} rad/s, {len(runs)} runs: " + "; ".join(parts)
    return evaluate


def _noise_floor_unfiltered(df, variant):
    runs = _runs(df, variant, condition="noise", method="proposed")
    msg = _diverged(runs)
    if msg:
        return "fails", msg
    ratio = runs["floor"] / runs["noise_floor"]
    by = runs.assign(ratio=ratio).groupby("level")["ratio"]
    text = ", ".join(f"sigma {lv:g}: floor / (sigma sqrt N) = {g.min():.3g}-{g.max():.3g}"
                     for lv, g in by)
    above = bool(np.all(ratio > 1.0))
    return ("holds" if above else "fails"), f"{len(runs)} runs (levels x seeds): {text}"


def _noise_floor_filtered(df, variant):
    plain = _runs(df, variant, condition="noise", method="proposed")
    filt = _runs(df, variant, condition="noise_qfilter", method="proposed")
    msg = _diverged(plain) or _diverged(filt)
    if msg:
        return "fails", msg
    key = ["level", "seed"]
    m = plain[key + ["floor", "noise_floor"]].merge(filt[key + ["floor"]], on=key, suffixes=("", "_q"))
    lower = m["floor_q"] < m["floor"]
    text = ", ".join(
        f"sigma {lv:g}: filtered/unfiltered floor {(g['floor_q'] / g['floor']).min():.3g}-"
        f"{(g['floor_q'] / g['floor']).max():.3g}, filtered / (sigma sqrt N) "
        f"{(g['floor_q'] / g['noise_floor']).mean():.3g}"
        for lv, g in m.groupby("level"))
    n_low = int(lower.sum())
    verdict = "holds" if n_low == len(m) else ("partly" if n_low else "fails")
    return verdict, f"lower in {n_low} of {len(m)} (level, seed) pairs; {text}"


def _initial_condition(df, variant):
    runs = _runs(df, variant, condition="initial_condition")
    msg = _diverged(runs)
    if msg:
        return "fails", msg
    bounded = runs["e_final"] <= runs["e_0"]
    parts = [f"{meth}: floor / ||e_0|| = {(g['floor'] / g['e_0']).min():.3g}-{(g['floor'] / g['e_0']).max():.3g}"
             for meth, g in runs.groupby("method")]
    verdict = "holds" if bool(bounded.all()) else "fails"
    return verdict, (f"{len(runs)} runs (methods x seeds), none diverged, final below e_0 in "
                     f"{int(bounded.sum())}; " + "; ".join(parts))


def _limits(df, variant):
    runs = _runs(df, variant, condition="input_limits")
    msg = _diverged(runs)
    if msg:
        return "fails", msg
    con = runs[runs["method"] == "constrained norm-optimal"].iloc[0]
    others = runs[runs["method"] != "constrained norm-optimal"]
    best_other = float(others["e_final"].min())
    ok = con["e_final"] <= best_other * (1 + 1e-6) + 1e-12
    parts = [f"{r['method']}: ||e_final|| = {r['e_final']:.3g} (||e_0|| {r['e_0']:.3g}), saturated "
             f"{100 * r['saturated_fraction']:.1f} % of samples, peak |delta_c| {r['u_peak_rad']:.3g} rad"
             for _, r in runs.iterrows()]
    return ("holds" if ok else "fails"), "; ".join(parts)


def _on_summary(evaluate):
    """An evaluator of the loaded tables from one of the nonlinear summary's DataFrame."""
    def on_tables(tables: dict, variant: str):
        return evaluate(_table(tables, SUMMARY[:-4]), variant)
    return on_tables


BEYOND_CLAIMS = [
    Claim("B1", "Beyond the paper: the proposed method converges monotonically on the nonlinear "
          "vehicle (default command amplitude)", "not in the paper (Section 4 calls the vehicle "
          "nonlinear; every trial of Sections 4.1-4.2 runs on the linear model)",
          "nonlinear sampled-data loop as the true plant; ||e_j+1|| <= ||e_j|| (1 + 1e-9) + 1e-12 "
          "for every trial and ||e_n|| / ||e_0|| <= 1e-2, with the update's model (a) lifted LTI at "
          "trim and (b) LTV re-linearised", "figures/08_nominal_consistent.png", _on_summary(_monotone(min))),
    Claim("B2", "Beyond the paper: the same at a larger amplitude where the nonlinearity matters "
          "(inside the small-angle bound)", "not in the paper", "as B1 at notebook 08's "
          "large_amplitude (nonlinear_validity.csv gives its peaks and gap to the lifted model)",
          "figures/08_nominal_consistent.png", _on_summary(_monotone(max))),
    Claim("B3", "Beyond the paper: random measurement noise leaves an error floor above that of the "
          "noise alone", "Conclusion: 'zero convergence ... may be weakened by measurement noise'",
          "proposed method, model (a), noise on q at each sigma and seed: floor (mean ||e_j|| over "
          "the last 10 trials) > sigma sqrt(N) in every run", "figures/08_noise_floor_consistent.png",
          _on_summary(_noise_floor_unfiltered)),
    Claim("B4", "Beyond the paper: a zero-phase Q-filter lowers the noise floor", "Conclusion: 'may "
          "be coped with using some filters'", "same runs with a Butterworth Q-filter applied "
          "forward and backward to the update: filtered floor < unfiltered floor for every "
          "(sigma, seed)", "figures/08_noise_floor_consistent.png", _on_summary(_noise_floor_filtered)),
    Claim("B5", "Beyond the paper: under initial-condition error the error stays bounded at a floor",
          "Conclusion: 'misuse of initial condition may cause a problem to achieve zero convergence'",
          "x_0 drawn about trim every trial (scenario sigma_alpha, sigma_q), every method and seed: "
          "no divergence and ||e_n|| <= ||e_0||; the floor / ||e_0|| is reported",
          "figures/08_initial_condition_consistent.png", _on_summary(_initial_condition)),
    Claim("B6", "Beyond the paper: within cavitator deflection limits, the constrained norm-optimal "
          "ILC tracks at least as well as the unconstrained methods on the saturating plant",
          "not in the paper", "limits of the scenario's [nonlinear] section as plant saturation, at "
          "the larger amplitude: ||e_n|| of the lsq_linear (box on delta_c) update <= the best "
          "unconstrained one", "figures/08_input_limits_consistent.png", _on_summary(_limits)),
]


def evaluate_beyond_claims(tables_dir: str | Path, variants=("paper", "consistent")) -> pd.DataFrame:
    """Evaluate :data:`BEYOND_CLAIMS` from ``tables_dir/nonlinear_summary.csv``.

    Returns
    -------
    DataFrame
        The columns of :func:`supercav.claims.evaluate_claims`.
    """
    return evaluate_claim_rows(BEYOND_CLAIMS, load_tables(tables_dir, (SUMMARY[:-4],)), variants)
