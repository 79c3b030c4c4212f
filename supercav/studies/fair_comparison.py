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

from supercav.ilc.learnable import DEFAULT_TARGET, learnable_split
from supercav.report.tables import Columns, digits_fixed, significant, write_npz
from supercav.studies import nmp_family as nf
from supercav.studies import speed_robustness as sr
from supercav.studies import tuning
from supercav.vehicle.scenario import build_vehicle_ilc

__all__ = ["NMP_FAMILY", "SPEED_ROBUSTNESS", "TUNED_PEERS", "FAMILY_SUMMARY", "vehicle_setup", "named_setup", "learnable_rows", "export_plant", "front_table", "tuned_table", "family_summary",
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


def named_setup(plant: str, vehicle=None, scenario=None) -> SimpleNamespace:
    """The set-up of one plant by its table name: ``double_mass``, a ``data/plants`` stem, ``vehicle_<variant>``.

    The same set-ups as :func:`supercav.studies.other_plants.reference_setup` and
    :func:`~supercav.studies.other_plants.plant_setup` (tests/test_speed_robustness.py compares them),
    built here because the sweep tasks import this module and ``other_plants`` imported the claims,
    which import the sweeps' tasks (a cycle; since the claims moved to :mod:`supercav.studies.claims`,
    ``other_plants`` no longer imports them).
    """
    from supercav.ilc.lifted import ILCProblem
    from supercav.ilc.plants import load_plant, plant_problem, plant_system
    from supercav.ilc.problems import double_mass_problem
    from supercav.paths import repo_root

    if plant == "double_mass":
        G_r, G_u, r, _ = double_mass_problem(T=np.pi)  # other_plants.REFERENCE_HORIZON
        problem = ILCProblem.from_systems(G_r, G_u, r)
        return SimpleNamespace(name=plant, key=plant, system=G_u, problem=problem, H=problem.plant, dt=problem.dt,
                               ilc={"w": 1e-6, "qd": -1.0, "mu_fraction": 0.9})
    if plant.startswith("vehicle_"):
        return vehicle_setup(vehicle, plant.removeprefix("vehicle_"), scenario)
    spec = load_plant(repo_root() / "data" / "plants" / f"{plant}.toml")
    problem = plant_problem(spec)
    return SimpleNamespace(name=spec.name, key=spec.name, system=plant_system(spec), problem=problem, H=problem.plant,
                           dt=spec.dt, ilc={"w": spec.w, "qd": spec.qd, "mu_fraction": spec.mu_fraction})


#: Significant digits of each array's largest entry in ``data/plants/<plant>.npz``: the double-mass
#: reference's lifted problem differs by 1.28e-9 of its largest entry between OpenBLAS's Haswell and
#: Sandybridge kernels (its d; H by 2.3e-10), so the file keeps the digits the kernels fix.
PLANT_EXPORT_DIGITS = digits_fixed(1.28e-9)
#: Significant digits (and decimals of the log10) of a sigma_min / sigma_max that double precision
#: resolves: the double mass's differs by 1.39e-8 between the two kernel families. The values from
#: extended precision were identical at the table's 8 digits (measured) and keep them.
SIGMA_RATIO_DIGITS = digits_fixed(1.39e-8)


def kernel_fixed_sigma(sig: dict) -> dict:
    """:func:`supercav.studies.nmp_family.true_sigma_ratio`'s values to the digits the CPU's kernels fix, as
    notebook 10's r_cert(1) (:func:`supercav.studies.other_plants.true_r_cert`): in double precision
    :data:`SIGMA_RATIO_DIGITS` significant digits and decimals of the log10; values from extended
    precision as they are.

    Examples
    --------
    >>> kernel_fixed_sigma({"sigma_ratio_double": 0.00717871234, "log10_sigma_ratio": -2.14395401234,
    ...                     "extended_precision": False})["sigma_ratio_double"]
    0.0071787
    """
    out = dict(sig)
    if bool(out.get("extended_precision")):
        return out
    if np.isfinite(out.get("sigma_ratio_double", np.nan)):
        out["sigma_ratio_double"] = significant(out["sigma_ratio_double"], SIGMA_RATIO_DIGITS)
    if np.isfinite(out.get("log10_sigma_ratio", np.nan)):
        out["log10_sigma_ratio"] = round(float(out["log10_sigma_ratio"]), SIGMA_RATIO_DIGITS)
    return out


def learnable_rows(setups) -> pd.DataFrame:
    """Per set-up and reference (its own, and the reachable r = d + H u*): sigma ratio and the split."""
    rows = []
    for s in setups:
        sig = kernel_fixed_sigma(nf.true_sigma_ratio(s))
        for ref, problem in (("own", s.problem), ("reachable", nf.reachable_problem(s.problem))):
            e0 = problem.r - problem.d
            sp = learnable_split(s.H, e0)
            wide = learnable_split(s.H, e0, RTOL_WIDE)
            rows.append({"plant": s.key, "reference": ref, "N": problem.N, **sig,
                         "e0_norm": float(np.linalg.norm(e0)), "rank": sp.rank, "rtol": sp.rtol,
                         "unlearnable_norm": sp.unlearnable_norm, "learnable_fraction": sp.learnable_fraction,
                         "rank_rtol_1e-3": wide.rank, "unlearnable_norm_rtol_1e-3": wide.unlearnable_norm,
                         "learnable_fraction_rtol_1e-3": wide.learnable_fraction})
    return rounding_bounds(pd.DataFrame(rows))


#: Below this fraction of ||e_0||, ||e*|| is rounding (the split's own error is ~ N eps ||e_0||).
ROUNDING_RTOL = 1e-12


#: Columns of ``tables/nmp_family.csv`` (notebook 11: the ``nmp_family`` sweep through :func:`rounding_bounds`;
#: claims F1, F2).
NMP_FAMILY = Columns((
    "method", "family", "n_trials", "position_index", "samples", "kind", "position", "zero_radius", "N",
    "reference", "sigma_ratio_double", "sigma_ratio_double_below", "log10_sigma_ratio", "extended_precision",
    "digits", "n_below_floor", "e0_norm", "learnable_fraction", "rank", "rtol", "unlearnable_norm",
    "unlearnable_norm_below", "rule", "trials_to_0.001_learnable", "trials_to_0.001_e0", "final_ratio",
    "final_ratio_below", "final_learnable_ratio", "final_learnable_ratio_below", "plateau", "plateau_below",
    "plateau_vs_unlearnable", "plateau_vs_unlearnable_below", "diverged_at"), table="nmp_family")


def rounding_bounds(df: pd.DataFrame) -> pd.DataFrame:
    """Values at rounding level as bounds: ``sigma_ratio_double`` below the floor N eps (extended precision
    has the true value) and ``||e*||`` below ``ROUNDING_RTOL ||e_0||`` become NaN, with ``*_below`` columns."""
    out = df.copy()

    def set_bound(col, where, bound):
        """Empty ``col`` where ``where`` and put ``bound`` in ``col_below`` (kept where the rows had one)."""
        below = pd.to_numeric(out[f"{col}_below"], errors="coerce") if f"{col}_below" in out else \
            pd.Series(np.nan, index=out.index)
        below = below.where(~where, bound)
        if f"{col}_below" not in out:
            out.insert(out.columns.get_loc(col) + 1, f"{col}_below", below)
        else:
            out[f"{col}_below"] = below
        out.loc[where, col] = np.nan

    if "sigma_ratio_double" in out:
        ext = out["extended_precision"].astype(bool)
        set_bound("sigma_ratio_double", ext, out["N"] * np.finfo(float).eps)
    for col in ("unlearnable_norm", "unlearnable_norm_rtol_1e-3"):
        if col in out:
            low = (out[col] < ROUNDING_RTOL * out["e0_norm"]) | (out[col].isna() & out.get(
                f"{col}_below", pd.Series(np.nan, index=out.index)).notna())
            set_bound(col, low, ROUNDING_RTOL * out["e0_norm"])
            if col == "unlearnable_norm" and "plateau_vs_unlearnable" in out:
                out.loc[low, "plateau_vs_unlearnable"] = np.nan  # relative to rounding: no number
    return out


def export_plant(setup, folder) -> object:
    """``folder/<plant>.npz`` with H, r, d (its own reference) and r_reachable, so the split can be rechecked;
    each array to :data:`PLANT_EXPORT_DIGITS` significant digits of its largest entry (the key
    ``significant_digits`` says so)."""
    from pathlib import Path

    reach = nf.reachable_problem(setup.problem)
    return write_npz(Path(folder) / f"{setup.key}.npz", significant_digits=PLANT_EXPORT_DIGITS, H=setup.H.dense(),
                     r=setup.problem.r, d=setup.problem.d, r_reachable=reach.r)


#: Columns of ``tables/speed_robustness.csv`` (:func:`front_table`; claim F3).
SPEED_ROBUSTNESS = Columns((
    "plant", "method", "tuning", "trials_to_1e-3", "radius_trial_1", "radius_min", "certified_radius_trial_1",
    "tuning_parameter", "rule_member", "band_rule_accepted", "band_rule_margin", "pareto", "pareto_without_inverse",
    "applicable", "final_ratio", "final_ratio_below", "final_learnable_ratio", "final_learnable_ratio_below",
    "monotone", "converges", "diverged_at", "note"), table="speed_robustness")


def front_table(results: pd.DataFrame, learnable: pd.DataFrame | None = None) -> pd.DataFrame:
    """The committed ``speed_robustness`` sweep as the table ``speed_robustness``, with the Pareto column.

    Columns start with ``plant, method, tuning, trials_to_1e-3, radius_trial_1, radius_min``; ``pareto``
    (:func:`supercav.studies.speed_robustness.pareto_front`) is computed per plant over every method's
    family; ``rule_member`` marks the member the stated rule picks. With ``learnable``
    (:func:`learnable_rows`), ``certified_radius_trial_1`` is the corrected Proposition 1's certified
    radius at trial 1 where a method has one: adaptive POILC with P0 = 0, r_cert(1) = sigma_min / sigma_max
    (true value; notebook 05, :mod:`supercav.studies.other_plants`).
    """
    df = results.rename(columns={f"trials_to_{DEFAULT_TARGET:g}": "trials_to_1e-3"}).copy()
    order = {p: i for i, p in enumerate(dict.fromkeys(df["plant"]))}
    df = df.sort_values(["plant", "method", "tuning"], key=lambda c: c.map(order) if c.name == "plant" else c,
                        kind="stable").reset_index(drop=True)
    df["applicable"] = df["applicable"].astype(bool)
    df["pareto"] = False
    df["pareto_without_inverse"] = False
    for plant, g in df[df["applicable"]].groupby("plant", sort=False):
        df.loc[g.index, "pareto"] = sr.pareto_front(g, speed="trials_to_1e-3").to_numpy()
        g = g[g["method"] != "model inverse"]  # the inverse needs H^-1 exactly: the front of the others
        df.loc[g.index, "pareto_without_inverse"] = sr.pareto_front(g, speed="trials_to_1e-3").to_numpy()
    df["certified_radius_trial_1"] = np.nan
    if learnable is not None:
        ratio = learnable[learnable["reference"] == "own"].set_index("plant")["log10_sigma_ratio"]
        at = df["method"] == "adaptive POILC (P0 = 0)"
        df.loc[at, "certified_radius_trial_1"] = np.power(10.0, df.loc[at, "plant"].map(ratio).to_numpy(float))
    cols = ["plant", "method", "tuning", "trials_to_1e-3", "radius_trial_1", "radius_min", "certified_radius_trial_1",
            "tuning_parameter",
            "rule_member", "band_rule_accepted", "band_rule_margin", "pareto", "pareto_without_inverse", "applicable",
            "final_ratio", "final_ratio_below", "final_learnable_ratio", "final_learnable_ratio_below", "monotone",
            "converges", "diverged_at", "note"]
    return df[[c for c in cols if c in df.columns]]


#: Columns of ``tables/tuned_peers.csv`` (:func:`tuned_table`; claim F1).
TUNED_PEERS = Columns((
    "plant", "method", "rule", "trials_to_1e-3", "final_ratio", "final_ratio_below", "final_learnable_ratio",
    "final_learnable_ratio_below", "rule_member_converges", "band_rule_accepted", "band_rule_margin", "family",
    "family_verdict"), table="tuned_peers")


def tuned_table(front: pd.DataFrame) -> pd.DataFrame:
    """Each method's rule member (``rule_member``) per plant, with the verdict over its stated family.

    ``family_verdict`` (:func:`supercav.studies.tuning.family_verdict`): "converges" if a member of the
    method's family converges (:func:`supercav.studies.speed_robustness.converges`), "diverges (every
    member)" if every member diverges (the runner stopped it at 1e6 ||e_0||), else "no member converges
    in the trials run" (with how many members end above ||e_0||).
    """
    rows = []
    for (plant, method), g in front.groupby(["plant", "method"], sort=False):
        rule = g[g["rule_member"].astype(bool)]
        if rule.empty:
            continue
        r = rule.iloc[0]
        fam = g[g["applicable"]]
        diverged = fam["diverged_at"].notna()  # the runner's divergence: ||e_j|| > 1e6 ||e_0|| or not finite
        verdict = (tuning.family_verdict(fam["converges"].astype(bool), diverged) if len(fam) else "not applicable")
        if verdict.startswith("no member"):
            verdict += f" ({int((fam['final_ratio'] > 1.0).sum())} of {len(fam)} end above ||e_0||)"  # NaN: a bound
        rows.append({"plant": plant, "method": method, "rule": f"{r['tuning_parameter']} = {r['tuning']:g}",
                     "trials_to_1e-3": r["trials_to_1e-3"], "final_ratio": r.get("final_ratio", np.nan),
                     "final_ratio_below": r.get("final_ratio_below", np.nan),
                     "final_learnable_ratio": r.get("final_learnable_ratio", np.nan),
                     "final_learnable_ratio_below": r.get("final_learnable_ratio_below", np.nan),
                     "rule_member_converges": bool(r.get("converges", False)) if r["applicable"] else False,
                     "band_rule_accepted": r.get("band_rule_accepted", np.nan),
                     "band_rule_margin": r.get("band_rule_margin", np.nan),
                     "family": f"{r['tuning_parameter']} in {sorted(g['tuning'].astype(float).tolist())}",
                     "family_verdict": verdict})
    return TUNED_PEERS.frame(rows)


#: Columns of ``tables/nmp_family_summary.csv`` (:func:`family_summary`; claims F1-F3 recompute it).
FAMILY_SUMMARY = Columns((
    "statement", "cases", "holds_in", "verdict", "counterexamples"), table="nmp_family_summary")


def family_summary(family: pd.DataFrame, tuned: pd.DataFrame | None = None, front: pd.DataFrame | None = None,
                   target: float = DEFAULT_TARGET) -> pd.DataFrame:
    """The statements that can fail, counted over the family's members (both references) and the plants.

    * adaptive POILC (P0 = 0 and P0 = I) reaches 1e-3 of the learnable part wherever norm-optimal ILC
      does (family: the rule members of nmp_family; plants: :func:`tuned_table`'s rule members);
    * the plateau equals the unlearnable part: ``| ||e_n|| - ||e*|| | / ||e*|| <= 1e-2``, counted over the
      runs that reach the target with ``||e*|| >= 1e-3 ||e_0||``, over all that reach it (||e*|| above
      rounding: a run that just reaches it still carries a residual up to ``1e-3 ||e_0 - e*||``), and over
      the runs that do not reach it (their plateau is then set by slow learnable directions, not e*);
    * the paper's adaptive POILC (P0 = 0) is on the front of the vehicle (``front``, both variants).
    """
    col = f"trials_to_{target:g}_learnable"
    key = ["kind", "position", "N", "reference"]
    no = family[family["method"].str.startswith("norm-optimal")].set_index(key)[col]
    rows = []
    for m in ("adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)"):
        ad = family[family["method"] == m].set_index(key)[col]
        where = no.notna()
        sel = ad.reindex(where.index[where])
        missed = [f"{k[0]} {k[1]:g} N={k[2]} {k[3]}" for k, v in sel.items() if not np.isfinite(v)]
        text = f"{m} reaches {target:g} of the learnable part wherever norm-optimal ILC does"
        rows.append({"statement": text + " (family)", "cases": int(where.sum()), "holds_in": int(sel.notna().sum()),
                     "verdict": "holds" if not missed else "fails",
                     "counterexamples": "; ".join(missed[:6]) + (f" and {len(missed) - 6} more" if len(missed) > 6 else "")})
        if tuned is not None:
            t = tuned.set_index(["plant", "method"])["trials_to_1e-3"]
            plants = [p for p in dict.fromkeys(tuned["plant"])
                      if np.isfinite(t.get((p, "norm-optimal (r = k ||H||^2)"), np.nan))]
            miss = [p for p in plants if not np.isfinite(t.get((p, m), np.nan))]
            rows.append({"statement": text + " (plants, rule members)", "cases": len(plants),
                         "holds_in": len(plants) - len(miss), "verdict": "holds" if not miss else "fails",
                         "counterexamples": "; ".join(miss)})
    unl = family["unlearnable_norm"]  # NaN at rounding level (rounding_bounds)
    for text, sel in (("runs that reach the target, ||e*|| >= 1e-3 ||e_0||",
                       family[col].notna() & (unl >= 1e-3 * family["e0_norm"])),
                      ("runs that reach the target, ||e*|| above rounding", family[col].notna() & unl.notna()),
                      ("runs that do not reach the target, ||e*|| above rounding", family[col].isna() & unl.notna())):
        d = family[sel]
        n_ok = int((d["plateau_vs_unlearnable"] <= 1e-2).sum())
        rows.append({"statement": f"the plateau ||e_n|| equals ||e*|| within 1 % ({text})", "cases": int(len(d)),
                     "holds_in": n_ok, "verdict": (("holds" if n_ok == len(d) else "fails")
                                                   + f"; worst relative difference {d['plateau_vs_unlearnable'].max():.3g}"
                                                   + f", smallest {d['plateau_vs_unlearnable'].min():.3g}")
                     if len(d) else "no such run", "counterexamples": ""})
    if front is not None:
        for plant in ("vehicle_paper", "vehicle_consistent"):
            f = front[(front["plant"] == plant) & (front["method"] == "adaptive POILC (P0 = 0)")]
            on = f[f["pareto"].astype(bool)]
            on2 = f[f["pareto_without_inverse"].astype(bool)]
            rows.append({"statement": f"the paper's adaptive POILC (P0 = 0) is on the front of {plant}",
                         "cases": int(len(f)), "holds_in": int(len(on)),
                         "verdict": ("holds" if len(on) else "fails") + f" (without the model inverse: "
                                    f"{'on it' if len(on2) else 'not on it'})",
                         "counterexamples": "; ".join(f"w / ||H e_0||^2 = {k:g}: trials {t:g}, radius_min {r:.3g}"
                                                      for k, t, r in f[["tuning", "trials_to_1e-3",
                                                                        "radius_min"]].to_numpy(float))})
    return FAMILY_SUMMARY.frame(rows)
