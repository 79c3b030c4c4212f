"""Notebook 11's tables: the learnable part on every plant and the vehicle, peers tuned by a stated rule,
speed against robustness, and the family's summary rows.

The set-ups are notebook 10's (:func:`supercav.studies.other_plants.reference_setup`,
:func:`~supercav.studies.other_plants.plant_setup`) and the vehicle's ILC channel
(:func:`supercav.vehicle.scenario.build_vehicle_ilc`, both variants, as plants ``vehicle_paper`` and
``vehicle_consistent``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd

from supercav.ilc.algorithms import run_trials
from supercav.ilc.learnable import DEFAULT_TARGET, learnable_split, relative_to_learnable, trials_to_target
from supercav.report.tables import write_npz
from supercav.studies import nmp_family as nf
from supercav.studies import speed_robustness as sr
from supercav.studies import tuning
from supercav.vehicle.scenario import build_vehicle_ilc

__all__ = ["vehicle_setup", "learnable_rows", "export_plant", "tuned_rows", "front_rows", "family_summary",
           "RTOL_WIDE"]

#: A second, wider rank tolerance: directions with sigma < 1e-3 sigma_max (learnt, if ever, very slowly).
RTOL_WIDE = 1e-3


def vehicle_setup(vehicle, variant: str, scenario) -> SimpleNamespace:
    """The vehicle's ILC channel as a set-up like notebook 10's (``system``: delta_c -> q of the closed loop)."""
    v = build_vehicle_ilc(vehicle, variant, scenario)
    ilc = scenario.ilc
    return SimpleNamespace(name=f"vehicle_{variant}", key=f"vehicle_{variant}", problem=v.problem, H=v.H, dt=v.dt,
                           system=v.closed_loop[0, 1], ilc={"w": ilc["w"], "qd": ilc["qd"],
                                                             "mu_fraction": ilc["mu_fraction"]})


def learnable_rows(setups) -> pd.DataFrame:
    """Per set-up and reference (its own, and the reachable r = d + H u*): sigma ratio and the split."""
    rows = []
    for s in setups:
        sig = nf.true_sigma_ratio(s)
        for ref, problem in (("own", s.problem), ("reachable", nf.reachable_problem(s.problem))):
            e0 = problem.r - problem.d
            sp = learnable_split(s.H, e0)
            wide = learnable_split(s.H, e0, RTOL_WIDE)
            rows.append({"plant": s.key, "reference": ref, "N": problem.N, **sig,
                         "e0_norm": float(np.linalg.norm(e0)), "rank": sp.rank, "rtol": sp.rtol,
                         "unlearnable_norm": sp.unlearnable_norm, "learnable_fraction": sp.learnable_fraction,
                         "rank_rtol_1e-3": wide.rank, "unlearnable_norm_rtol_1e-3": wide.unlearnable_norm,
                         "learnable_fraction_rtol_1e-3": wide.learnable_fraction})
    return pd.DataFrame(rows)


def export_plant(setup, folder) -> object:
    """``folder/<plant>.npz`` with H, r, d (its own reference) and r_reachable, so the split can be rechecked."""
    from pathlib import Path

    reach = nf.reachable_problem(setup.problem)
    return write_npz(Path(folder) / f"{setup.key}.npz", H=setup.H.dense(), r=setup.problem.r, d=setup.problem.d,
                     r_reachable=reach.r)


def _run(alg, problem, n_trials):
    try:
        return run_trials(alg, problem, n_trials, stop_on_divergence=False)
    except ValueError:
        return None


def _converges(res) -> bool:
    """Converged: no divergence, and the last update at most 1e-3 of the first (a fixed point is being reached)."""
    if res is None or res.diverged_at is not None:
        return False
    du = np.linalg.norm(np.diff(res.u, axis=0), axis=1)
    return bool(du[0] == 0 or du[-1] <= 1e-3 * du[0]) and bool(res.error_norms[-1] <= res.error_norms[0])


def tuned_rows(setups, n_trials: int, target: float = DEFAULT_TARGET) -> pd.DataFrame:
    """Each method by its rule (tuning.rule_methods) on each set-up, with the verdict over its stated family.

    ``family_verdict``: for the P-type laws, whether any member of the family (gamma = k/G(1), k in
    tuning.GAMMA_FACTORS; Q-filtered at the rule's cutoff) converges; for the others the rule's member.
    """
    rows = []
    for s in setups:
        e0 = s.problem.r - s.problem.d
        e_star = learnable_split(s.H, e0).e_star
        grid = tuning.method_grid(s, e0)
        for label, rule, alg in tuning.rule_methods(s, e0):
            res = _run(alg, s.problem, n_trials)
            if res is None:
                rows.append({"plant": s.key, "method": label, "rule": rule, "applicable": False})
                continue
            rel = relative_to_learnable(res.e, e_star)
            en = res.error_norms
            verdict = "converges" if _converges(res) else "does not converge"
            if "P-type" in label:
                prefix = "Arimoto" if label.startswith("Arimoto") else "Q-filtered"
                members = [a for m, _, _, a in grid if m.startswith(prefix)]
                verdict = tuning.family_verdict(_converges(_run(a, s.problem, n_trials)) for a in members)
                verdict += f" (family gamma = k/G(1), k in {list(tuning.GAMMA_FACTORS)})"
            rows.append({"plant": s.key, "method": label, "rule": rule, "applicable": True,
                         f"trials_to_{target:g}": trials_to_target(rel, target),
                         f"trials_to_{target:g}_of_e0": trials_to_target(en / en[0], target),
                         "final_ratio": float(en[-1] / en[0]), "final_learnable_ratio": float(rel[-1]),
                         "diverged_at": np.nan if res.diverged_at is None else int(res.diverged_at),
                         "verdict": verdict})
    return pd.DataFrame(rows)


def front_rows(setups, n_trials: int) -> pd.DataFrame:
    """Speed against robustness over every method's family (tuning.method_grid), with the Pareto column."""
    frames = []
    for s in setups:
        e0 = s.problem.r - s.problem.d
        df = sr.speed_robustness_rows(s, s.key, tuning.method_grid(s, e0), learnable_split(s.H, e0).e_star, n_trials)
        df["pareto"] = sr.pareto_front(df)
        frames.append(df)
    out = pd.concat(frames, ignore_index=True)
    out["tuning"] = out["tuning"].astype(float)
    return out


def family_summary(family: pd.DataFrame, target: float = DEFAULT_TARGET) -> pd.DataFrame:
    """The family's two statements, counted over its members (both references).

    * adaptive POILC (P0 = 0 and P0 = I) reaches 1e-3 of the learnable part wherever norm-optimal ILC does;
    * the plateau equals the unlearnable part: ``| ||e_n|| - ||e*|| | / ||e*||`` for the runs that reach
      the target where ``||e*|| > 1e-6 ||e_0||`` (a floor above rounding level).
    """
    col = f"trials_to_{target:g}_learnable"
    key = ["kind", "position", "N", "reference"]
    no = family[family["method"].str.startswith("norm-optimal")].set_index(key)[col]
    rows = []
    for m in ("adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)"):
        ad = family[family["method"] == m].set_index(key)[col]
        where = no.notna()
        both = (ad[where.index[where]].notna()).sum()
        missed = [f"{k[0]} {k[1]:g} N={k[2]} {k[3]}" for k, v in ad[where.index[where]].items() if not np.isfinite(v)]
        rows.append({"statement": f"{m} reaches {target:g} of the learnable part wherever norm-optimal ILC does",
                     "cases": int(where.sum()), "holds_in": int(both), "verdict": "holds" if both == where.sum()
                     else "fails", "counterexamples": "; ".join(missed[:8]) + (" ..." if len(missed) > 8 else "")})
    reach = family[family[col].notna() & (family["unlearnable_norm"] > 1e-6 * family["e0_norm"])]
    worst = reach["plateau_vs_unlearnable"].max() if len(reach) else np.nan
    rows.append({"statement": "the plateau equals the unlearnable part (runs that reach the target, ||e*|| > 1e-6 "
                              "||e_0||): worst | ||e_n|| - ||e*|| | / ||e*||", "cases": int(len(reach)),
                 "holds_in": int((reach["plateau_vs_unlearnable"] <= 1e-2).sum()),
                 "verdict": f"worst relative difference {worst:.3g}", "counterexamples": ""})
    return pd.DataFrame(rows)
