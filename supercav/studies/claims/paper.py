"""Rows C and P of the claims table: each claim of the paper, its verdict under each model variant, with numbers.

Verdicts are computed from the tables that notebooks 01-05 write into ``<out_dir>/tables``
(and the committed sweeps a row names); nothing here is typed in by hand except the claim's
wording, where it is made, and the criterion used. A table that is missing gives the verdict
"not evaluated" (naming the table), so a partial run cannot pass for a complete one. The
verdicts are those of :mod:`supercav.studies.claims.base`. Each row declares the tables it reads
(:attr:`~supercav.studies.claims.base.Claim.reads`); the registry (:mod:`supercav.studies.claims.registry`)
joins it with its choices and falsifier (:mod:`supercav.studies.claims.space`).

Also the errata of Sections 1, 3 and 4 (:data:`PAPER_ERRATA`), with their effect measured in the run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from supercav.report.tables import CSV_DIGITS
from supercav.studies.uncertainty import RISE_RTOL
from supercav.studies.case1 import (CASE1_BASELINES as BASELINES, CASE1_CONVERGENCE as CONV1, CASE1_SETUP as SETUP,
                                    P_DEFINITENESS as PDEF, P_STRUCTURE as PSTRUCT)
from supercav.studies.case2 import (CASE2_CONVERGENCE as CONV2, DELTA_DISTRIBUTION as DIST, DELTA_HORIZON as DELTA_HZ,
                                    DELTA_READINGS as READINGS, DELTA_WORST_CORNER as CORNER,
                                    PROPOSITION1_SUMMARY as PROP1, RADIUS_SUMMARY as RADIUS)
from supercav.studies.experiments import (CLASSICAL_POILC, CONVERGENCE, POLES_ZEROS as PZ, QD_W_EQUIVALENCE as QDW,
                                          STRICT_DECREASE, error_column)
from supercav.studies.section3 import (DEFINITENESS_HORIZON as DEF_HZ, DESIGN, GI_EXACT_COMPARISON as GI_EXACT,
                                       GI_MU_SWEEP as GI_MU, GI_P0_EFFECT as P0_EFFECT, GRADIENT_CONDITIONING as GRAD,
                                       METHOD_COMPARISON as METHODS)
from supercav.studies.sweep_tasks import CASE2_DRAWS as DRAWS, DESIGN_MAP as DMAP, SWEEP_STATUS as STATUS
from supercav.studies.uncertainty import COUNTEREXAMPLES as SEARCH, EQ60_SEARCH as EQ60
from supercav.studies.claims.base import (FAILS, HOLDS, NOT_TESTABLE, PARTLY, Claim, _count,
                                          _finite, _Missing, _rows, _table, _truthy, bound_text, tables_read)

__all__ = ["CLAIMS", "TABLES_USED", "SWEEPS_USED", "PAPER_ERRATA", "paper_errata_table",
           "ZERO_CONVERGENCE_RATIO"]


# --------------------------------------------------------------------------------------
# evaluators
# --------------------------------------------------------------------------------------
def _nmp_fin(tables, variant):
    t = _rows(_table(tables, "model_poles_zeros"), variant=variant, channel="fin")
    row = t.iloc[0]
    nmp = str(row[PZ.nonminimum_phase]).lower() in ("true", "1", "yes")
    return ("holds" if nmp else "fails"), f"fin->q zero at s = {row[PZ.zeros]} 1/s"


def _design_choice(tables, variant, row) -> str:
    """C2, C3: the default design was chosen to make the printed H + H^T indefinite; how often the map's designs are."""
    d = _rows(_table(tables, "design_sensitivity"), variant=variant)
    n_ind = int((_count(d[DESIGN.n_positive], "n_positive") > 0).sum())
    return (f"; the default q_pitch_rate = {float(row[SETUP.q_pitch_rate]):g} s^2/rad^2 was chosen to make the printed "
            f"model's H + H^T indefinite, as it is at {n_ind} of the {len(d)} designs of notebook 02's map: the "
            "verdict "
            "rests on that choice")


def _hht_indefinite(tables, variant):
    row = _rows(_table(tables, "case1_setup"), variant=variant).iloc[0]
    ind = row[SETUP.HHt_verdict] == "indefinite"
    return ("holds" if ind else "fails"), (
        f"eig(H+H^T) in [{row[SETUP.HHt_eig_min]:.3g}, {row[SETUP.HHt_eig_max]:.3g}], "
        f"{_count(row[SETUP.HHt_n_positive], 'HHt_n_positive')} positive of {_count(row[SETUP.N], 'N')} (default "
        "design)"
        + (_design_choice(tables, variant, row) if ind else ""))


def _h_eigs_mixed(tables, variant):
    row = _rows(_table(tables, "case1_setup"), variant=variant).iloc[0]
    h_l = _finite(row[SETUP.h_l], "h_l")
    meant = row[SETUP.HHt_verdict] == "indefinite"
    ev = ("literal reading false by construction: H is lower triangular, so all its eigenvalues equal h_l = "
          f"{h_l:.4g}; "
          f"meant reading (H + H^T of both signs) {'holds' if meant else 'fails'}: H + H^T {row[SETUP.HHt_verdict]}")
    return (PARTLY if meant else FAILS), ev


def _conv_row(tables, variant, method, qd_scale=None):
    t = _rows(_table(tables, "case1_convergence"), variant=variant, method=method)
    if qd_scale is not None:
        t = t[np.isclose(t[CONV1.qd_scale].astype(float), qd_scale)]
    if t.empty:
        raise _Missing(f"case1_convergence ({variant}, {method})")
    return t.iloc[0]


def _n_trials(row) -> int:
    """The last checkpoint trial with an error norm in a ``case1_convergence`` row (its ``e_<trial>`` columns)."""
    prefix = error_column("")
    trials = [int(c[len(prefix):]) for c in row.index if c.startswith(prefix) and not pd.isna(row[c])]
    return max(trials)


def _default_design_row(tables, variant):
    setup = _rows(_table(tables, "case1_setup"), variant=variant).iloc[0]
    d = _rows(_table(tables, "design_sensitivity"), variant=variant)
    at = d[np.isclose(d[DESIGN.q_alpha].astype(float), float(setup[SETUP.q_alpha]))
           & np.isclose(d[DESIGN.q_pitch_rate].astype(float), float(setup[SETUP.q_pitch_rate]))
           & np.isclose(d[DESIGN.r_fin].astype(float), float(setup[SETUP.r_fin]))
           & np.isclose(d[DESIGN.dt].astype(float), float(setup[SETUP.dt]))]
    if at.empty:
        raise _Missing("design_sensitivity (the default design)")
    return d, at.iloc[0]


#: A design "converges" (claim C3c) when classical POILC ends below this fraction of ||e_0||.
ZERO_CONVERGENCE_RATIO = 1e-3


def _stall_point_text(row) -> str:
    """Where a stalled run of ``design_sensitivity`` is a fixed point (supercav.ilc.stall)."""
    trial = row[DESIGN.stall_trial] if DESIGN.stall_trial in row.index else np.nan
    return "" if pd.isna(trial) else f", a fixed point at trial {int(float(trial))}"


def _classical_no_zero(tables, variant):
    d, row = _default_design_row(tables, variant)
    stall = str(row[DESIGN.stalls]).lower() in ("true", "1", "yes")
    indef, stalls = _count(d[DESIGN.n_positive], "n_positive") > 0, _truthy(d[DESIGN.stalls])
    ev = ("default design: ||e_n||/||e_0|| = "
          f"{_finite(row[DESIGN.classical_final_ratio], 'classical final ratio'):.3g} "
          f"({'stalls' if stall else 'no stall'}{_stall_point_text(row) if stall else ''}); stalls at "
          f"{int((stalls & indef).sum())} of {int(indef.sum())} indefinite designs of the map and at "
          f"{int((stalls & ~indef).sum())} of {int((~indef).sum())} definite ones")
    return ("holds" if stall else "fails"), ev + (_design_choice(tables, variant, row) if stall else "")


def _sweep_design_counts(tables, variant) -> str:
    sw = tables.get("sweep:design_map")
    if sw is None or not len(sw[sw[DMAP.variant] == variant]):
        return ""
    g = sw[sw[DMAP.variant] == variant]
    ind = g[g[DMAP.indefinite].astype(bool)]
    conv = ind[ind[DMAP.classical_final_ratio].astype(float) < ZERO_CONVERGENCE_RATIO]
    stall_text = ""
    if DMAP.classical_stalls in ind:
        stalled = _truthy(ind[DMAP.classical_stalls])
        neither = ~stalled & ~(ind[DMAP.classical_final_ratio].astype(float) < ZERO_CONVERGENCE_RATIO)
        stall_text = (f", {int(stalled.sum())} stall (fixed points, supercav.ilc.stall), {int(neither.sum())} do "
                      "neither within the trials")
    return (f"; design_map sweep ({len(g)} designs, 3 sample times): {len(conv)} of {len(ind)} indefinite designs "
            f"converge" + stall_text + _sweep_note(tables, "design_map"))


def _sweep_note(tables, name) -> str:
    st = tables.get("sweep_status")
    if st is None:
        return ""
    r = st[st[STATUS.sweep] == name]
    if r.empty or bool(r.iloc[0][STATUS.current]):
        return ""
    return " [its inputs changed since it ran]"


def _classical_only_if(tables, variant):
    d = _rows(_table(tables, "design_sensitivity"), variant=variant)
    indef = d[_count(d[DESIGN.n_positive], "n_positive") > 0]
    sweep = _sweep_design_counts(tables, variant)
    if indef.empty:
        return NOT_TESTABLE, (f"no indefinite design among the {len(d)} of notebook 02's map: the 'only if' has "
                              f"nothing to act on for this variant{sweep}")
    ratio = indef[DESIGN.classical_final_ratio].astype(float)
    conv = indef[ratio < ZERO_CONVERGENCE_RATIO]
    stalled = indef[indef[DESIGN.stalls].astype(str).str.lower().isin(["true", "1", "yes"])]
    ev = (f"'possible only if' (the paper's words): {FAILS if len(conv) else HOLDS}: {len(conv)} of {len(indef)} "
          f"indefinite designs of the map converge (||e_n|| < 1e-3 ||e_0||")
    if len(conv):
        best = conv.loc[conv[DESIGN.classical_final_ratio].astype(float).idxmin()]
        ev += (f"; e.g. {float(best[DESIGN.classical_final_ratio]):.2g} at q_pitch_rate = "
               f"{float(best[DESIGN.q_pitch_rate]):g}, "
               f"dt = {float(best[DESIGN.dt]):g} s")
    ev += ")"
    if DESIGN.stall_trial in stalled.columns and len(stalled):
        trials = stalled[DESIGN.stall_trial].astype(float)
        ev += (f"; the {len(stalled)} that stall are fixed points (supercav.ilc.stall), from trial "
               f"{int(trials.min())} to {int(trials.max())}")
    ev += (f"; 'guaranteed only if' (for every e_0): {HOLDS}, trivially: with H + H^T indefinite some e_0 != 0 has "
           "e_0^T (H + H^T) e_0 = 0, so alpha_1 = 0 by eq. (44) and e_0 is a fixed point of eq. (45)" + sweep)
    return (FAILS if len(conv) else HOLDS), ev


def _rises(row, name: str) -> int:
    """The trials of a run that raise ||e|| beyond rounding (C3b's non-strict reading, C4, C4b), counted at
    full precision by the notebook that ran it (:func:`supercav.studies.uncertainty.rises_beyond_rounding`),
    never read off the rounded ratio."""
    if CONVERGENCE.rises_beyond_rounding not in row.index:
        raise _Missing(f"{name} ({CONVERGENCE.rises_beyond_rounding})")
    return _count(row[CONVERGENCE.rises_beyond_rounding], CONVERGENCE.rises_beyond_rounding)


def _rises_text(n: int) -> str:
    return ("no trial raises ||e|| beyond rounding" if n == 0 else
            f"{n} trial{'s' if n > 1 else ''} raise ||e|| beyond rounding") + \
        f" (by more than {RISE_RTOL:g} ||e_j||, at full precision)"


def _classical_monotone(tables, variant):
    """C3b: eq. (46)'s strict reading judged from the closed form of eq. (47) at full precision (notebook 04's
    ``case1_strict_decrease``), never from the rounded norms; the non-strict reading is reported."""
    SD = STRICT_DECREASE
    wr = _finite(_conv_row(tables, variant, CLASSICAL_POILC)[CONVERGENCE.worst_ratio], "worst ratio")
    sd = _rows(_table(tables, "case1_strict_decrease"), **{SD.variant: variant, SD.method: CLASSICAL_POILC})
    if sd.empty:
        raise _Missing(f"case1_strict_decrease ({CLASSICAL_POILC})")
    r = sd.iloc[0]
    n, n_zero = _count(r[SD.n_trials], SD.n_trials), _count(r[SD.n_x_zero], SD.n_x_zero)
    rises = _rises(_conv_row(tables, variant, CLASSICAL_POILC), "case1_convergence")
    loose = HOLDS if rises == 0 else FAILS
    strict = HOLDS if n_zero == 0 and loose == HOLDS else FAILS
    ev = (f"strict reading (eq. (46), ||e_(j+1)|| < ||e_j||): {strict}: X_j = <e_j, H e_j> != 0 on "
          f"{n - n_zero} of {n} trials; the closed form of eq. (47), X_j^2 (2w + ||H e_j||^2) / (w + ||H e_j||^2)^2, "
          "is a strict decrease wherever X_j != 0")
    if not pd.isna(r[SD.below_table_digits_from]):
        ev += (f"; the decrease no longer shows in the tables' {CSV_DIGITS} digits from trial "
               f"{int(r[SD.below_table_digits_from])}"
               + (f" and is below double precision of ||e_j||^2 from trial {int(r[SD.below_eps_from])}"
                  if not pd.isna(r[SD.below_eps_from]) else "")
               + (f", where the run is at C3's fixed point (trial {int(r[SD.stall_trial])}, ||e|| = "
                  f"{float(r[SD.error_norm_at_stall]):.4g}): a count of equal rounded norms measures the arithmetic"
                  if not pd.isna(r[SD.stall_trial]) else ""))
    return strict, ev + f"; non-strict reading (<=): {loose}: {_rises_text(rises)}, worst ||e_(j+1)||/||e_j|| = {wr:.6f}"


def _bound_note(tables, variant, name="case1_convergence") -> str:
    """' [k trials outside the small-angle bound]' for runs of a variant, or ''."""
    t = tables.get(name)
    if t is None or CONV1.trials_outside_bound not in t.columns:
        return ""
    sub = _rows(t, variant=variant)
    n = int(pd.to_numeric(sub[CONV1.trials_outside_bound], errors="coerce").fillna(0).sum())
    return f" [rests on {n} trials outside the small-angle bound]" if n else ""


def _definite_trials_text(tables, variant) -> str:
    """P_0 = I: on how many of the trials H P_j + P_j^T H^T is indefinite, and the last one."""
    pd_ = tables.get("case1_p_definiteness")
    if pd_ is None:
        return ""
    sub = _rows(pd_, variant=variant)
    ident = sub[sub[PDEF.p0] == "identity"]
    if ident.empty:
        return ""
    bad = ident[~_truthy(ident[PDEF.definite])]
    n = len(ident)
    if bad.empty:
        return f"; P_0 = I: H P_j + P_j^T H^T sign-definite on all {n} trials checked"
    odd = int((_count(bad[PDEF.trial], "trial") % 2 == 1).sum())
    return (f"; P_0 = I: H P_j + P_j^T H^T indefinite on {len(bad)} of the {n} trials (every trial checked), "
            f"the last at trial {int(bad[PDEF.trial].max())} ({odd} of them odd)")


def _adaptive_zero(tables, variant):
    row = _conv_row(tables, variant, "adaptive POILC", 1.0)
    wr = _finite(row[CONVERGENCE.worst_ratio], "worst ratio")
    fr, n = _finite(row[CONVERGENCE.final_ratio], "final ratio"), _n_trials(row)
    ev = f"worst ratio {wr:.6f}, ||e_{n}||/||e_0|| = {fr:.3g} (P_0 = 0, the scenario's: the paper gives no P_0)"
    ps = tables.get("case1_p_structure")
    sub = _rows(ps, variant=variant) if ps is not None else pd.DataFrame(columns=[PSTRUCT.p0])
    z, i = sub[sub[PSTRUCT.p0] == "zero"], sub[sub[PSTRUCT.p0] == "identity"]
    if len(z):
        res = ", ".join(f"{float(r[PSTRUCT.lyapunov_residual]) / float(r[PSTRUCT.qd_norm]):.2g} at trial "
                        f"{_count(r[PSTRUCT.trial], 'trial')}"
                        for r in (z.iloc[0], z.iloc[-1]))
        ev += (f"; why: with P_0 = 0, H P_j is symmetric (defect <= {z[PSTRUCT.symmetry_defect_below].max():.0e}) and "
               f"H P_j + P_j^T H^T in [{z[PSTRUCT.eig_min].min():.3g}, {z[PSTRUCT.eig_max].max():.3g}] < 0 from trial "
               "1 "
               f"(sign-definite), while eq. (52) is solved only gradually (relative residual {res})")
    if len(i):
        ev += f"; the verdict rests on P_0 = 0 (P_0 = I, row C4b: ||e_n||/||e_0|| = {float(i[PSTRUCT.final_ratio].iloc[0]):.3g})"
    rises = _rises(row, "case1_convergence")
    return _monotone_to_zero(rises == 0, fr, ev + f"; {_rises_text(rises)}" + _bound_note(tables, variant))


def _monotone_to_zero(mono: bool, final_ratio: float, ev: str):
    """C4, C4b: monotone and ||e_n|| < 1e-2 ||e_0|| holds; monotone only is partly."""
    return ((HOLDS, ev) if final_ratio < 1e-2 else (PARTLY, ev + " (monotone, not yet near zero)")) if mono else (FAILS, ev)


def _adaptive_zero_identity(tables, variant):
    """C4b: the proposed method from P_0 = I (the paper gives no P_0; C4 is the scenario's P_0 = 0)."""
    i = _rows(_table(tables, "case1_p_structure"), variant=variant, p0="identity")
    if i.empty or CONVERGENCE.worst_ratio not in i.columns:
        raise _Missing("case1_p_structure (P_0 = I with worst_ratio: notebook 04)")
    last = i.loc[_count(i[PSTRUCT.trial], "trial").idxmax()]
    wr, fr, n = (_finite(last[CONVERGENCE.worst_ratio], "worst ratio"), _finite(last[CONVERGENCE.final_ratio], "final ratio"),
                 int(last[PSTRUCT.trial]))
    rises = _rises(last, "case1_p_structure")
    ev = (f"worst ratio {wr:.6f}, ||e_{n}||/||e_0|| = {fr:.3g} from P_0 = I (the paper gives no P_0; C4 is the "
          f"scenario's P_0 = 0){_definite_trials_text(tables, variant)}; eq. (52) residual "
          f"{float(last[PSTRUCT.lyapunov_residual]):.3g} of ||Q_d||_F = {float(last[PSTRUCT.qd_norm]):.3g} at trial "
          f"{n}")
    return _monotone_to_zero(rises == 0, fr, ev + f"; {_rises_text(rises)}")


def _qd_faster(tables, variant):
    t = _rows(_table(tables, "case1_convergence"), variant=variant, method="adaptive POILC")
    t = t.dropna(subset=[CONV1.qd_scale]).drop_duplicates(CONV1.qd_scale).sort_values(CONV1.qd_scale)
    if len(t) < 2:
        raise _Missing("case1_convergence (several qd_scale)")
    n = _n_trials(t.iloc[0])
    finals = t[error_column(n)].to_numpy(float)
    scales = t[CONV1.qd_scale].to_numpy(float)
    dec = np.diff(finals) < 0
    ev = f"||e_{n}||: " + ", ".join(f"x{s:g} {f:.3g}" for s, f in zip(scales, finals))
    eq = tables.get("case1_qd_w_equivalence")
    if eq is not None:
        sub = _rows(eq, variant=variant)
        if len(sub):
            ev += f"; same as w/c^2 to <= {sub[QDW.max_rel_diff_below].max():.0e}"  # notebook 04 writes the bound
    if dec.all():
        return "holds", ev
    return ("partly" if dec.any() else "fails"), ev


def _ilc_beats_lqr(tables, variant):
    row = _conv_row(tables, variant, "adaptive POILC", 1.0)
    e0, e2 = float(row[error_column(0)]), float(row[error_column(2)])
    ev = f"||e|| LQR alone {e0:.3g} -> ILC trial 2 {e2:.3g} ({e2 / e0:.2f}x)"
    verdict = "holds" if e2 < e0 else "fails"
    b = tables.get("case1_baselines")
    if b is not None and len(_rows(b, variant=variant)):
        sub = _rows(b, variant=variant)
        parts, never = [], 0
        for r in sub.to_dict("records"):
            j = r[BASELINES.ilc_beats_at_trial]
            never += pd.isna(j)
            label = str(r[BASELINES.baseline]).split(" (")[0]  # the name without its parenthetical detail
            parts.append(f"{label} {float(r[BASELINES.error_norm]):.3g}: "
                         + (f"trial {int(j)}" if not pd.isna(j) else f"not in {_count(r[BASELINES.n_trials], 'n_trials')}"))
        ev += ("; baselines (||e||: trial the ILC beats it): " + "; ".join(parts)
               + " (the least-squares preview uses the same perfect model as Case 1's ILC)")
        if verdict == "holds" and never:
            verdict = "partly"
            ev += " (trial 0 is the LQR, so any monotone ILC beats it at trial 1)"
    return verdict, ev + _bound_note(tables, variant)


def _gradient_cause(tables, variant) -> str:
    """Why gradient ILC is slow: the conditioning of H, from ilc_gradient_conditioning."""
    g = tables.get("ilc_gradient_conditioning")
    if g is None or not len(_rows(g, variant=variant)):
        return ""
    sub = _rows(g, variant=variant)
    others = g[g[GRAD.variant] != variant].drop_duplicates(GRAD.variant)
    ratio = float(sub[GRAD.sigma_ratio].iloc[0])
    other = "".join(f" ({r[GRAD.variant]}: {float(r[GRAD.sigma_ratio]):.3g})" for r in others.to_dict("records"))
    parts = [f"{r[GRAD.method]}: final ratio {float(r[GRAD.final_ratio]):.3g}, slowest mode predicted "
             f"{float(r[GRAD.slowest_mode_predicted]):.3g}, measured {float(r[GRAD.slowest_mode_measured]):.3g}"
             for r in sub.to_dict("records")]
    return (f"; why gradient ILC is slow: conditioning, not indefiniteness: sigma_min/sigma_max of H = {ratio:.3g}"
            f"{other}, and gradient ILC contracts the i-th singular direction by |1 - gamma sigma_i^2| whatever "
            "the sign of H + H^T (" + "; ".join(parts) + ")")


def _conventional_methods(tables, variant):
    t = _rows(_table(tables, "ilc_method_comparison"), variant=variant)
    conventional = t[~t[METHODS.method].astype(str).str.contains("POILC")]
    if conventional.empty:
        raise _Missing("ilc_method_comparison (conventional methods)")
    hht = str(t[METHODS.H_H_T].iloc[0])
    ad = t[t[METHODS.method].astype(str) == "adaptive POILC"]
    j_prop = ad.iloc[0][METHODS.trials_to_0_001] if len(ad) else np.nan
    parts, faster, others, reached = [], [], [], 0
    for _, r in conventional.sort_values(METHODS.trials_to_0_001, kind="stable").iterrows():
        j, n = r[METHODS.trials_to_0_001], _count(r[METHODS.trials_run], "trials_run")
        ok = not pd.isna(j)
        reached += ok
        text = f"{r[METHODS.method]}: " + (f"trial {int(j)}" if ok else
                                     f"not within {n} trials (final ratio {float(r[METHODS.final_ratio]):.3g})")
        (faster if ok and (pd.isna(j_prop) or j < j_prop) else others).append(text)
        parts.append(text)
    prop = f"trial {int(j_prop)}" if not pd.isna(j_prop) else "not reached"
    n_out = int(pd.to_numeric(t.get(METHODS.trials_outside_bound, pd.Series(dtype=float)), errors="coerce").fillna(0).sum())
    note = f" [rests on {n_out} trials outside the small-angle bound]" if n_out else ""
    body = "1e-3 ||e_0|| reached by " + "; ".join(parts) + f"; proposed (adaptive POILC): {prop}{note}"
    cause = _gradient_cause(tables, variant)
    n_conv = len(conventional)
    if hht != "indefinite":
        return NOT_TESTABLE, (f"H + H^T {hht}: the claim's premise (an indefinite H) does not arise for this "
                              f"variant; for context, {body}{cause}")
    head = f"{len(faster)} of {n_conv} conventional methods reach 1e-3 ||e_0|| before the proposed method ({prop})"
    if faster:  # the verdict rests on the methods that get there first, named in the headline
        return FAILS, (f"{head}: {', '.join(faster)}; the others: {'; '.join(others)}; "
                       f"proposed (adaptive POILC): {prop}{note}{cause}")
    if reached == 0:
        return HOLDS, f"none of {n_conv} conventional methods reaches 1e-3 ||e_0||; {body}{cause}"
    return PARTLY, f"{head}; {reached} reach it later; {body}{cause}"


def _gi_below_bound(tables, variant):
    """C7 on the variant's own H: a sweep of another variant's H is no evidence for it."""
    t = _table(tables, "gi_mu_sweep")
    t = _rows(t, variant=variant) if GI_MU.variant in t.columns else t.iloc[:0]
    frac = t[GI_MU.mu_fraction].astype(float)
    if not (frac < 1).any():
        return NOT_TESTABLE, f"gi_mu_sweep has no run with mu/bound < 1 on the {variant} H (notebook 03)"
    conv, div = _truthy(t[GI_MU.converged]), _truthy(t[GI_MU.diverged])
    below, above = frac < 1, frac > 1
    ev = (f"on the {variant} H (N = {_count(t[GI_MU.N].iloc[0], 'N')}): converged for mu/bound in "
          f"{sorted(frac[below & conv].round(3).tolist())}; diverged for {sorted(frac[above & div].round(3).tolist())}"
          + (f"; not converged for {sorted(frac[below & ~conv].round(3).tolist())}" if not conv[below].all() else ""))
    return (HOLDS if conv[below].all() else FAILS), ev


def _delta_small(tables, variant):
    """C8 is a bound (eq. (63)): the worst ||Delta|| found decides, the share of draws is context."""
    row = _rows(_table(tables, "case2_delta_distribution"), variant=variant).iloc[0]
    bound = 0.2
    found = [("the criterion's draws", _finite(row[DIST.delta_max], "largest ||Delta|| of the draws"))]
    wc = tables.get("case2_delta_worst_corner")
    corner = None
    if wc is not None and len(_rows(wc, variant=variant)):
        sub = _rows(wc, variant=variant)
        m = sub[sub[CORNER.reading].astype(str).str.contains("matrix")]
        if len(m):
            corner = _finite(m[CORNER.delta_max].max(), "worst corner ||Delta||")
            found.append(("the box's worst corner, vertex search", corner))
    sw = tables.get("sweep:case2_n300")
    if sw is not None and len(sw[sw[DRAWS.variant] == variant]):
        g = sw[sw[DRAWS.variant] == variant]
        found.append((f"{len(g)} draws of the case2_n300 sweep", _finite(g[DRAWS.delta_norm].max(), "sweep ||Delta||")))
    where, worst = max(found, key=lambda x: x[1])
    f = float(row[DIST.fraction_below_0_2])
    ev = (f"worst ||Delta||_2 found {worst:.3g} ({where}) {'<' if worst < bound else '>='} {bound:g}; "
          f"context: {100 * f:.0f}% of {_count(row[DIST.n_draws], 'n_draws')} draws below 0.2 "
          f"(median {row[DIST.delta_median]:.3g}, max {row[DIST.delta_max]:.3g}, seed "
          f"{_count(row[DIST.seed], 'seed')})")
    rd = tables.get("case2_delta_readings")
    if rd is not None and len(_rows(rd, variant=variant)):
        sub = _rows(rd, variant=variant)
        fr = pd.to_numeric(sub[READINGS.fraction_below_bound], errors="coerce")
        lo = sub.loc[fr.idxmin()]
        ev += (f"; the {len(sub)} readings of case2_delta_readings: {100 * fr.min():.0f}-{100 * fr.max():.0f}% "
               f"below 0.2 (lowest: {lo[READINGS.reading]})")
    if wc is not None and len(_rows(wc, variant=variant)):
        ev += "; worst corner of the box: " + ", ".join(
            f"{r[CORNER.reading].replace('worst corner ', '')} {float(r[CORNER.delta_max]):.3g}" for r in _rows(wc, variant=variant).to_dict("records"))
    hz = tables.get("case2_delta_horizon")
    if hz is not None and len(_rows(hz, variant=variant)):
        ev += "; median against horizon: " + ", ".join(
            f"{float(r[DELTA_HZ.horizon_s]):g} s {float(r[DELTA_HZ.delta_median]):.3g}" for r in _rows(hz, variant=variant).to_dict("records"))
    return (HOLDS if worst < bound else FAILS), ev


def _search_below_one(tables, variant, name="prop1_counterexamples") -> pd.DataFrame:
    t = _rows(_table(tables, name), variant=variant)
    t = t[t[SEARCH.delta_norm].astype(float) < 1.0]
    if t.empty:
        raise _Missing(f"{name} (||Delta|| < 1)")
    return t


def _conv_below_one(tables, variant):
    t = _search_below_one(tables, variant)
    causal = t[_truthy(t[SEARCH.causal])]
    other = t[~_truthy(t[SEARCH.causal])]
    ce = causal[_count(causal[SEARCH.n_rises], "n_rises") > 0]
    M = len(causal)
    fams = ", ".join(sorted(causal[SEARCH.family].unique()))
    n_other = int((_count(other[SEARCH.n_rises], "n_rises") > 0).sum())
    tail = (f"; not causal (closed-form worst case, dense Gaussian): {n_other} of {len(other)} rise"
            if len(other) else "")
    final = _finite(causal[SEARCH.final_ratio].astype(float).max(), "largest final ratio")
    conv = (f"; every one of the {M} causal runs ends below ||e_0|| (||e_n||/||e_0|| <= {final:.3g})"
            + _long_run_text(tables, variant) if final < 1 else
            f"; not every causal run ends below ||e_0|| (largest ||e_n||/||e_0|| = {final:.3g})")
    adv = _adversarial_text(tables, variant)
    if ce.empty:
        return "holds", (f"no counterexample among {M} causal Delta with ||Delta|| < 1 ({fams}); worst "
                         f"||e_(j+1)||/||e_j|| = {causal[SEARCH.worst_ratio].max():.4g}" + conv + adv + tail)
    w = ce.loc[ce[SEARCH.worst_ratio].astype(float).idxmax()]
    sm = ce.loc[ce[SEARCH.delta_norm].astype(float).idxmin()]
    return "fails", (f"{len(ce)} of {M} causal Delta with ||Delta|| < 1 make ||e_j|| rise; smallest ||Delta|| "
                     f"with a rise {float(sm[SEARCH.delta_norm]):.3g} ({sm[SEARCH.family]}, {sm[SEARCH.params]}); "
                     "worst "
                     f"||e_(j+1)||/||e_j|| = {float(w[SEARCH.worst_ratio]):.4g} ({w[SEARCH.family]}, "
                     f"{w[SEARCH.params]}, "
                     f"||Delta|| = {float(w[SEARCH.delta_norm]):.3g}); families tried: {fams}" + conv + adv + tail)


def _summary_row(tables, variant):
    """The variant's row of prop1_radius_summary, or None."""
    s = tables.get("prop1_radius_summary")
    return None if s is None or not len(_rows(s, variant=variant)) else _rows(s, variant=variant).iloc[0]


def _long_run_text(tables, variant) -> str:
    """C9: whether the slowest causal run of the search converges, from its long re-run (notebook 05)."""
    r = _summary_row(tables, variant)
    if r is None:
        return "; whether they converge is not shown (the slowest was not run longer)"
    n, long = _count(r[RADIUS.slowest_long_trials], "slowest_long_trials"), _finite(r[RADIUS.slowest_long_final_ratio], "long run")
    return (f"; the slowest ({r[RADIUS.slowest_causal_run]}, {float(r[RADIUS.slowest_sweep_final_ratio]):.3g} after "
            f"{int(r[RADIUS.slowest_sweep_trials])} trials) "
            f"{'converges all the same' if long < 0.1 else 'has not converged'}"
            f": run for {n} trials it reaches ||e_{n}||/||e_0|| = {long:.3g}; what fails is monotonicity")


def _adversarial_text(tables, variant) -> str:
    """The smallest fixed causal counterexample of the P1c adversarial search, if any."""
    r = _summary_row(tables, variant)
    if r is None or pd.isna(r[RADIUS.causal_counterexample]):
        return ""
    return (f"; the adversarial search of row P1c finds a smaller one: {float(r[RADIUS.causal_counterexample]):.3g} "
            f"({r[RADIUS.causal_counterexample_method]})")


def _eq60_bound(tables, variant):
    t = _search_below_one(tables, variant, "prop1_eq60_search")
    t = t[_truthy(t[EQ60.causal])]
    bad = t[_count(t[EQ60.eq60_violations], "eq60_violations") > 0]
    n_tr, n_viol = int(t[EQ60.n_trials].sum()), int(t[EQ60.eq60_violations].sum())
    ev = (f"eq. (60) violated in {len(bad)} of {len(t)} causal runs with ||Delta|| < 1 ({n_viol} of {n_tr} trials); "
          f"largest (LHS - RHS)/||e_j||^2 = {t[EQ60.eq60_max_violation_rel].max():.3g}; the derivation drops the "
          f"cross term -2 alpha <e_j - alpha g, Delta g> (largest {t[EQ60.cross_term_max_rel].max():.3g} ||e_j||^2)")
    return ("holds" if bad.empty else "fails"), ev


def _no_guarantee_large(tables, variant):
    t = _rows(_table(tables, "case2_convergence"), variant=variant)
    t = t[t[CONV2.delta_norm].astype(float) > 1.0]
    if t.empty:
        raise _Missing("case2_convergence (||Delta|| > 1)")
    parts, rising = [], 0
    for _, r in t.iterrows():
        rising += _rises(r, "case2_convergence") > 0  # counted at full precision, not read off the rounded ratio
        parts.append(f"{r[CONV2.case]}: worst ||e_(j+1)||/||e_j|| = {float(r[CONV2.worst_ratio]):.4g}, "
                     f"||e_end||/||e_0|| = {float(r[CONV2.final_ratio]):.3g}")
    n_out = int(pd.to_numeric(t.get(CONV2.trials_outside_bound, pd.Series(dtype=float)), errors="coerce").fillna(0).sum())
    note = f" [rests on {n_out} trials outside the small-angle bound]" if n_out else ""
    ev = f"{rising} of {len(t)} runs with ||Delta|| > 1 rise on some trial: " + "; ".join(parts) + note
    r = _summary_row(tables, variant)
    if r is not None:  # where they rise, and the bound that makes the verdict a theorem
        ev += (f"; where: {r[RADIUS.large_rise_text]}; the verdict also follows from the radius bound: on every trial "
               "the exact "
               f"one-step radius over all Delta is f(c, rho) <= f(1, rho) = 1 < 1.2 (largest "
               f"{_finite(r[RADIUS.r_unstructured_max], 'r_unstructured_max'):.3g}, first within 1e-8 of it at trial "
               f"{int(r[RADIUS.r_unstructured_max_trial])} of {int(r[RADIUS.n_trials])})")
    return ("holds" if rising else "fails"), ev


def _prop1_corrected(tables, variant):
    """P1c: the certified radius checked by every search, and the causal bracket."""
    r = _rows(_table(tables, "prop1_radius_summary"), variant=variant)
    if r.empty:
        raise _Missing(f"prop1_radius_summary ({variant})")
    r = r.iloc[0]
    n = {k: _count(r[k], k) for k in (RADIUS.verification_rises_certified, RADIUS.sweep_rises_below_rcert, RADIUS.n_trials,
                                      RADIUS.verification_trials_certified, RADIUS.r_cert_min_trial, RADIUS.verification_runs,
                                      RADIUS.sweep_runs_below_rcert, RADIUS.r_unstructured_min_trial, RADIUS.bracket_rows,
                                      RADIUS.bracket_rows_ordered, RADIUS.after_switch_rises_certified,
                                      RADIUS.after_switch_trials_certified, RADIUS.switch_runs, RADIUS.switch_rises)}
    rises = n[RADIUS.verification_rises_certified] + n[RADIUS.sweep_rises_below_rcert] + n[RADIUS.after_switch_rises_certified]
    checked = n[RADIUS.verification_trials_certified] + n[RADIUS.after_switch_trials_certified]
    proof = {"monotone": "proved, kappa_t non-increasing", "bounded": "proved: kappa_t <= kappa_1 although kappa_t is "
             "not monotone"}.get(str(r[RADIUS.r_cert_min_proof]), "measured, not proved")  # notebook 05
    ev = (f"r_cert = 1/sqrt(kappa_t) from {_finite(r[RADIUS.r_cert_min], 'r_cert'):.3g} (trial "
          f"{n[RADIUS.r_cert_min_trial]}: "
          f"sigma_min/sigma_max, {proof}) to {float(r[RADIUS.r_cert_last]):.3g} (trial {n[RADIUS.n_trials]}); {rises} "
          "rises at "
          f"certified trials ({checked} trials: {n[RADIUS.verification_runs]} search runs with ||Delta|| <= r_cert(t), "
          f"closest ||e_t||/||e_(t-1)|| = {float(r[RADIUS.closest_approach_ratio]):.4g}, and the fixed plant after "
          "each "
          f"gain step; {n[RADIUS.sweep_runs_below_rcert]} sweep runs below min r_cert, "
          f"{n[RADIUS.sweep_rises_below_rcert]} "
          f"rise); per trial on the nominal trajectory r_cert <= unstructured exact <= causal exact one-step radius "
          f"in {n[RADIUS.bracket_rows_ordered]} of {n[RADIUS.bracket_rows]} trials (unstructured min "
          f"{float(r[RADIUS.r_unstructured_min]):.3g}, trial {n[RADIUS.r_unstructured_min_trial]}; causal min "
          f"{float(r[RADIUS.r_causal_one_step_min]):.3g})")
    top = r[RADIUS.causal_counterexample]
    ev += (f"; fixed-plant causal bracket [{float(r[RADIUS.r_cert_min]):.3g}, "
           + (f"{float(top):.3g}] (smallest fixed causal counterexample, run from trial 1 along its own trajectory: "
              f"{r[RADIUS.causal_counterexample_method]})" if not pd.isna(top) else "not found]")
           + f", lower end {float(r[RADIUS.r_cert_refined]):.3g} with the exact trial-1 causal radius; scope: one "
             "plant "
           f"on trials t-1 and t; a plant gain step of +-0.5 r_cert(t0) between trials makes the error rise at the "
           f"switch in {n[RADIUS.switch_rises]} of {n[RADIUS.switch_runs]} gain steps (+0.5 r_cert(t0): "
           f"{r[RADIUS.switch_text]}): the input term "
           f"(change x H u_(t0-1)) is not bounded by the error, so no error-relative guarantee exists there; "
           f"monotone for ||Delta|| <= {float(r[RADIUS.cost_delta]):g} by a smaller step: {r[RADIUS.cost_text]}")
    ordered = n[RADIUS.bracket_rows_ordered] == n[RADIUS.bracket_rows]  # r_cert > r_unstructured would refute the certificate
    return (HOLDS if rises == 0 and ordered else FAILS), ev


CLAIMS = [
    Claim("C1", "The fin-to-pitch-rate channel is non-minimum phase", "Abstract; Sections 1, 2",
          "a zero of delta_f -> q in the right half-plane", "figures/01_pole_zero_map.png", _nmp_fin,
          reads=("model_poles_zeros",)),
    Claim("C2", "H + H^T is indefinite for the vehicle's ILC channel", "Section 4.1",
          "eigenvalues of H + H^T of both signs (default design, chosen to make them so: the map's count is given)",
          "figures/02_eigenvalues_HHt.png", _hht_indefinite,
          reads=("case1_setup", "design_sensitivity")),
    Claim("C2b", "Some eigenvalues of H are positive and some negative", "Section 4.1",
          "literal reading (eigenvalues of H of both signs) and meant reading (of H + H^T): partly if only the "
          "meant one holds, fails if neither does", "figures/02_eigenvalues_HHt.png", _h_eigs_mixed,
          reads=("case1_setup",)),
    Claim("C3", "Classical POILC does not reach zero error", "Sections 3, 4.1; Conclusion (Figure 3)",
          "classical POILC stalls at the default design: a fixed point (supercav.ilc.stall: the normalised "
          "first-order decrease at rounding level and ||e|| unchanged over the later Case 1 trials, above the "
          "reachable floor), whatever its level; the count over the design map is reported",
          "figures/02_definiteness_map.png", _classical_no_zero,
          reads=("case1_setup", "design_sensitivity")),
    Claim("C3b", "Classical POILC error norms decrease monotonically (eq. 46)", "Section 3, eq. (46)-(47)",
          "eq. (46) is strict: ||e_(j+1)|| < ||e_j|| on every trial, judged from the closed form of eq. (47) at full "
          "precision (strict wherever X_j = <e_j, H e_j> != 0; a trial with X_j = 0 fails it), never from rounded "
          f"norms; the trials from which the decrease no longer shows ({CSV_DIGITS} digits, double precision) are "
          f"stated; the non-strict reading (no trial raises ||e|| by more than {RISE_RTOL:g} ||e_j||, counted at full "
          "precision) is reported",
          "figures/fig3_error_norm.png", _classical_monotone,
          reads=("case1_convergence", "case1_strict_decrease")),
    Claim("C3c", "Zero convergence of classical POILC is possible only if H + H^T is sign-definite",
          "Section 3 (after eq. (47))",
          "a counterexample is an indefinite design (notebook 02's map; the design_map sweep is reported) where "
          "classical POILC reaches ||e_n|| < 1e-3 ||e_0||; one fails the claim; not testable without an indefinite "
          "design; the stalls are fixed points (supercav.ilc.stall), with the trial at which each begins; the "
          "verdict is the paper's words' ('possible only if'), the reading 'guaranteed only if' is given too",
          "figures/02_definiteness_map.png", _classical_only_if,
          reads=("design_sensitivity", "sweep:design_map", "sweep_status")),
    Claim("C4", "The proposed method converges monotonically to zero, from P_0 = 0", "Sections 3.1, 4.1 (Figure 3)",
          f"monotone (no trial raises ||e|| by more than {RISE_RTOL:g} ||e_j||, counted at full precision) and "
          "||e_n||/||e_0|| < 1e-2 with the scenario's P_0 = 0 (the "
          "paper gives no P_0); the evidence also says why (sign of H P_j + P_j^T H^T, checked on every trial, and "
          "the residual of eq. (52)) and what P_0 = I does", "figures/case1_p_structure.png",
          _adaptive_zero,
          reads=("case1_convergence", "case1_p_structure")),
    Claim("C4b", "The proposed method converges monotonically to zero, from P_0 = I", "Sections 3.1, 4.1 (Figure 3)",
          "as C4, from P_0 = I: the paper gives no P_0 (errata P7), so neither row is the paper's choice",
          "figures/case1_p_structure.png", _adaptive_zero_identity,
          reads=("case1_p_structure", "case1_p_definiteness")),
    Claim("C5", "A larger Q_d converges faster", "Section 4.1 (Figure 4); Conclusion",
          "||e_n|| strictly decreasing in the Q_d scale", "figures/fig4_qd_scaling.png", _qd_faster,
          reads=("case1_convergence", "case1_qd_w_equivalence")),
    Claim("C6", "The ILC beats the LQR within two trials", "Section 4.1 (Figure 5)",
          "||e_2|| < ||e_0|| (trial 0 = LQR alone); partly if a fair baseline (zero output, LQR with N_r = 0, fin "
          "preview feed-forward) is not beaten within the Case 1 trials", "figures/fig5_baselines.png",
          _ilc_beats_lqr,
          reads=("case1_convergence", "case1_baselines")),
    Claim("C7", "GI converges for mu below bound (56)", "Section 3.2, eqs. (55)-(56)",
          "every mu/bound < 1 converges, on the variant's own H (not testable without a sweep on it)",
          "figures/03_gi_residual_vs_mu.png", _gi_below_bound,
          reads=("gi_mu_sweep",)),
    Claim("C8", "10% parameter uncertainty keeps ||Delta|| < 0.2", "Section 4.2, eq. (63)",
          "all seeded draws of the reading 'every entry of A, B, C within +-10 %, uniform, 3 s horizon' give "
          "||Delta||_2 < 0.2: eq. (63) is a bound, so the worst case found decides (the draws, the seeded vertex "
          "search of the box and the case2_n300 sweep); the share of draws below 0.2, the other readings and the "
          "horizon are context",
          "figures/case2_delta_histogram.png", _delta_small,
          reads=("case2_delta_distribution", "case2_delta_worst_corner", "sweep:case2_n300", "case2_delta_readings", "case2_delta_horizon")),
    Claim("C9", "Monotone convergence (||e_(j+1)|| <= ||e_j|| on every trial) holds for ||Delta|| < 1",
          "Section 3.3 (Proposition 1); Section 4.2 (Figure 6)",
          "no causal Delta with ||Delta||_2 < 1 makes ||e_j|| rise on any trial (the committed sweeps: shifts c S^k "
          "over k and sign, LTI Toeplitz, causal random, causal worst case, parameter draws, at N = 300 and 2000; "
          "one rise is a counterexample); whether the runs still converge is reported",
          "figures/prop1_counterexamples.png", _conv_below_one,
          reads=("prop1_counterexamples", "prop1_radius_summary")),
    Claim("C9b", "The bound of eq. (60) holds on every trial when ||Delta|| < 1", "Section 3.3, eq. (60)",
          "||e_(j+1)||^2 + w alpha^2 <= RHS of eq. (60) on every trial of every causal run with ||Delta|| < 1 "
          "(one violation fails)", "figures/prop1_counterexamples.png", _eq60_bound,
          reads=("prop1_eq60_search",)),
    Claim("C10", "There is no guarantee for ||Delta|| = 1.2", "Section 4.2 (Figure 7)",
          "a run of Figure 7 (||Delta|| = 1.2) rises on some trial (where is given); it also follows from the radius "
          "bound f(c, rho) <= f(1, rho) = 1, so only the runs can fail it", "figures/fig7_uncertainty_large.png",
          _no_guarantee_large,
          reads=("case2_convergence", "prop1_radius_summary")),
    Claim("C11", "With an indefinite H, norm convergence with conventional methods is challenging",
          "Section 4.1", "conventional ILC (Arimoto P-type, gradient with three steps, norm-optimal, model inverse) "
          "on the same H: fails if one reaches 1e-3 ||e_0|| before the proposed method, holds if none reaches it "
          "within the trials of notebook 02, partly otherwise; not testable where H + H^T is definite (the "
          "premise); the methods it rests on are named, the cause of a slow one is given", "figures/02_methods_paper.png",
          _conventional_methods,
          reads=("ilc_method_comparison", "ilc_gradient_conditioning")),
    Claim("P1c", "Beyond the paper: Proposition 1 corrected: with P_0 = 0, Q_d = q I, mu below bound (56) and a plant "
          "(I + Delta) H the same on trials t-1 and t, ||e_t|| <= ||e_(t-1)|| if ||Delta||_2 <= r_cert(t) = "
          "1/sqrt(kappa(H P_t)), any Delta; not for a plant that changes between trials",
          "not in the paper (Section 3.3's Proposition 1 is false: C9, C9b); proof in notebook 05",
          "holds if no search finds a rise at a trial t with ||Delta|| <= r_cert(t) (notebook 05's per-trial "
          "search, the committed sweeps, the fixed plant after each gain step of prop1_trial_varying) and r_cert <= "
          "the exact radius on every trial; the per-trial and fixed-plant brackets, the rise at a plant change and "
          "the cost of a monotone step are reported", "figures/prop1_radius.png", _prop1_corrected,
          reads=("prop1_radius_summary",)),
]

#: The notebook tables and committed sweeps the C and P rows read (their :attr:`Claim.reads`).
TABLES_USED, SWEEPS_USED = tables_read(CLAIMS)




# --------------------------------------------------------------------------------------
# errata of Sections 1, 3 and 4 (the model's errata are in tables/linearization_errata.csv)
# --------------------------------------------------------------------------------------
def _csv(tables_dir: Path, name: str) -> pd.DataFrame | None:
    p = Path(tables_dir) / f"{name}.csv"
    return pd.read_csv(p) if p.is_file() else None


def _h_eigs_effect(td):
    t = _csv(td, "case1_setup")
    if t is None:
        return "not evaluated (case1_setup missing)"
    return "; ".join(f"{r[SETUP.variant]}: eig(H) = h_l = {r[SETUP.h_l]:.4g} (all equal), H+H^T {r[SETUP.HHt_verdict]}"
                     for r in t.to_dict("records"))


def _eq60_effect(td):
    t = _csv(td, "case2_proposition1_summary")
    if t is None:
        return "not evaluated (case2_proposition1_summary missing)"
    t = t[t[PROP1.delta_norm] < 1]
    return (f"eq. (60) held on {int(t[PROP1.eq60_holds].sum())} of {int(t[PROP1.trials].sum())} trials with ||Delta|| "
            "< 1, "
            f"while ||e|| decreased on {int(t[PROP1.monotone].sum())}")


def _p0_effect(td):
    t = _csv(td, "gi_p0_effect")
    if t is None:
        return "not evaluated (gi_p0_effect missing)"
    parts = [f"P0 = {r[P0_EFFECT.P0]}: ||e_end||/||e_0|| = {r[P0_EFFECT.e_final_e_0]:.3g}" for _, r in t.iterrows()
             if r[P0_EFFECT.P0] in ("zero", "identity")]
    return "; ".join(parts) + f" after {int(t[P0_EFFECT.trials].iloc[0])} trials ({t[P0_EFFECT.variant].iloc[0]} model)"


#: |(55) - (56)| / (56) is rounding noise (two formulas for one number); written as this bound.
BOUND_IDENTITY_TOL = 1e-14


def _bound_effect(td):
    t = _csv(td, "gi_exact_comparison")
    if t is None:
        return "not evaluated (gi_exact_comparison missing)"
    rows = t[t[GI_EXACT.check].astype(str).str.startswith("|(55) - (56)|")]
    if rows.empty:
        return "not evaluated (no bound row)"
    r = rows.iloc[0]
    if GI_EXACT.value_below in rows and not pd.isna(r[GI_EXACT.value_below]):  # notebook 03 writes the bound
        return f"{r[GI_EXACT.check]}: <= {float(r[GI_EXACT.value_below]):.0e} (rounding)".replace("e-0", "e-")
    return f"{r[GI_EXACT.check]}: {bound_text(abs(float(r[GI_EXACT.value])), BOUND_IDENTITY_TOL)} (rounding)"


def _horizon_effect(td):
    t = _csv(td, "ilc_definiteness_horizon")
    if t is None:
        return "not evaluated (ilc_definiteness_horizon missing)"
    out = []
    for v, sub in t.groupby(DEF_HZ.variant, sort=False):
        ind = sub[sub[DEF_HZ.verdict] == "indefinite"]
        out.append(f"{v}: indefinite from {ind[DEF_HZ.horizon_s].min():g} s" if len(ind)
                   else f"{v}: definite at every horizon tried")
    return "; ".join(out)


def _middle_line_effect(td):
    t = _csv(td, "case2_proposition1_summary")
    return ("none on the code: the eq. (60) checks use alpha^2 ||Delta g||^2; the printed middle line is n times it"
            if t is not None else "not evaluated (case2_proposition1_summary missing)")


PAPER_ERRATA = [
    ("P1", "eq. (1) vs eq. (52)", "G X + X^T G^T = -Q_d in eq. (1), H P + P^T H^T = Q_d in eq. (52)",
     "one sign convention is needed; this repository uses eq. (52), so the paper's Q_d = -I is qd = -1",
     lambda td: "none (convention); either sign gives a definite H P + P^T H^T"),
    ("P2", "eqs. (44), (50)", "the gain uses e_k", "e_j (the error of the trial just run) is meant",
     lambda td: "none (notation)"),
    ("P3", "text after eq. (48)", "'by substituting new control law, i.e. (43)'", "the control law is eq. (48)",
     lambda td: "none (cross-reference)"),
    ("P4", "Section 4.1", "'some eigenvalues of matrix H were positive and some negative'",
     "H is lower triangular with constant diagonal h_l: all its eigenvalues are h_l; only H + H^T can be indefinite",
     _h_eigs_effect),
    ("P5", "Section 3.3, eq. (58)", "e_{j+1} = H' e_j", "e_{j+1} = (I - alpha_{j+1} H' P_{j+1}) e_j with H' = (I + "
                                                        "Delta) H",
     lambda td: "none on the code; the bound (60) is checked with the corrected recursion"),
    ("P6", "Section 3.3, eq. (60)", "J(alpha_{j+1}) < ||e_j||^2 - (1 - sigma^2) X/n - w sigma^2 X/n^2",
     "the expansion of ||e - alpha (I + Delta) g||^2 has a cross term -2 alpha <e - alpha g, Delta g> that the bound "
     "drops; "
     "it is not a valid inequality, and causal Delta with ||Delta|| < 1 exist that make ||e|| rise (claim C9)",
     _eq60_effect),
    ("P7", "Section 3.1-3.2", "P_0 (the first compensation matrix) is not given",
     "it matters: P_0 = 0 makes the first update a gradient step; P_0 = I starts far from a solution of eq. (52)", _p0_effect),
    ("P8", "eqs. (55)-(56)", "bound (56) stated for A = H, B = H^T", "confirmed: (55) reduces to (56) exactly",
     _bound_effect),
    ("P9", "Section 4.2", "a 'Figure 8' shows the divergent case", "there is no Figure 8; Figure 7 is meant",
     lambda td: "none (text)"),
    ("P10", "eq. (42)", "y_{j+1} = H u_{j+1}", "the output also has the trial-invariant free response d "
     "(reference through the fin loop): e_j = r - d - H u_j; d cancels in the error recursion",
     lambda td: "none on the recursion; d is in every table's e_0"),
    ("P11", "Section 4", "the sample time, horizon, command, weights and P_0 are not given",
     "chosen in data/scenarios/default.toml, each with its reason; definiteness of H + H^T depends on them",
     _horizon_effect),
    ("P12", "text after eq. (28)", "'coefficients of the linear state form of (17) are seen in (18-19)'",
     "eqs. (24)-(28) are meant", lambda td: "none (cross-reference)"),
    ("P13", "Section 3.3, eq. (60), middle line",
     "(<Delta H P e, Delta H P e> / (w + ||H P e||^2)) <e, H P e>^2",
     "alpha^2 ||Delta g||^2 = <e, g>^2 ||Delta g||^2 / n^2 with n = w + ||g||^2, g = H P e: the printed term "
     "divides by n where n^2 is needed", _middle_line_effect),
]


def paper_errata_table(tables_dir: str | Path) -> pd.DataFrame:
    """Errata of the paper outside the linearisation, with their effect measured in this run."""
    rows = []
    for eid, where, printed, correct, effect in PAPER_ERRATA:
        rows.append({"id": eid, "where": where, "printed": printed, "corrected": correct,
                     "effect_in_this_run": effect(Path(tables_dir))})
    return pd.DataFrame(rows)
