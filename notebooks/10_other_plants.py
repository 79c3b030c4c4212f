# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     notebook_metadata_filter: -jupytext.text_representation.jupytext_version
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 10 · Beyond the vehicle: the method and its peers on non-minimum-phase plants
#
# The paper shows its adaptive POILC on one plant. This notebook runs the same comparison as
# notebook 02 on other plants, each a TOML file of `data/plants/` (equation, parameters and the
# source of each value; `supercav/ilc/plants.py` validates them and builds the lifted problem
# e = r − H u of eq. (37)), and on the minimum-phase double-mass benchmark of
# `supercav/ilc/problems.py` as the reference:
#
# * classical POILC (eq. (44)); the paper's adaptive POILC with one GI step per trial
#   (eqs. (48)–(54), Q_d = qd I, μ = 0.9 × bound (56)) from P_0 = 0 and from P_0 = I;
# * the peers of notebook 02: Arimoto P-type (0.5/h_l), gradient ILC (three steps), norm-optimal
#   ILC (r = 0.01 ||H||²), model-inverse ILC, and a zero-phase Q-filtered P-type law.
#
# Perfect model, u_0 = 0, reference r(t) = amplitude · sin²(π t / horizon). A method that cannot be
# set up on a plant is listed as "not applicable" with the reason. The certified radius of the
# corrected Proposition 1 (notebook 05) at trial 1 is r_cert(1) = σ_min(H)/σ_max(H).

# %% tags=["parameters"]
plant_files: list[str] = ["data/plants/freeman2005_nmp_facility.toml", "data/plants/longman2000_robot_joint.toml", "data/plants/owens_chu2010_discrete_nmp.toml", "data/plants/moore2006_tutorial.toml"]  # plant TOML files (the double-mass reference always runs); 1 to 10 items
n_trials: int = 200  # ILC trials per method and plant; in [1, 1000]
horizon_scales: list[float] = [0.25, 0.5, 1.0, 2.0]  # trial lengths of the stall search, as multiples of each plant's horizon; each in (0.0, 2.0], 1 to 10 items
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.runner.nbparams import validate_parameters
params = validate_parameters(globals(), "10_other_plants")

# %%
import numpy as np
import pandas as pd
from supercav.ilc.plants import load_plant
from supercav.report import plots
from supercav.report.figures import save_figure
from supercav.report.tables import ROUNDING_BOUND, to_markdown, write_table
from supercav.studies import other_plants as op
from supercav.studies.notebook import notebook_context

ctx = notebook_context(params)  # style, root, output folders
specs = [load_plant(ctx.root / f) for f in params.plant_files]
setups = [op.reference_setup()] + [op.plant_setup(s) for s in specs]
for s in specs:
    print(f"{s.name}: {s.description}\n    source: {s.source}")

# %% [markdown]
# ## The plants
# Discrete zeros (after the zero-order hold for a continuous plant), the relative degree l, the
# definiteness of H + H^T, and σ_min/σ_max of H, which is r_cert(1).

# %%
plants = op.plant_rows(setups)
write_table(plants.drop(columns="source"), ctx.out["root"], "other_plants",
            title="The plants of notebook 10: zeros, H + H^T, sigma_min / sigma_max = r_cert(1)")
fig = plots.singular_values_figure({s.name: op.singular_values(s) for s in setups},
                                   "Singular values of H: a zero outside the unit circle leaves a tail near 0")
save_figure(fig, ctx.out["figures"] / "10_singular_values.png")
plants.drop(columns="source")

# %% [markdown]
# ## Every method on every plant

# %%
tables = []
for s in setups:
    table, runs = op.run_plant(s, params.n_trials)
    tables.append(table)
    # ||e_j|| / ||e_0|| clipped to [ROUNDING_BOUND, 1e2]: a diverging run does not hide the others, and
    # rounding noise (below the bound) is drawn as the bound, not as one CPU's digits
    series = [{"trial": r.table["trial"], "value": np.clip(r.error_norms / r.error_norms[0], ROUNDING_BOUND, 1e2),
               "label": name + ("" if r.diverged_at is None else f" (diverged at trial {r.diverged_at})"),
               "name": name, "ls": "-" if "POILC" in name else "--"} for name, r in runs.items()]
    fig = plots.methods_figure(series, f"{s.name}: the ILC methods",
                               ylabel=f"||e_j|| / ||e_0|| (clipped to [{ROUNDING_BOUND:g}, 100])")
    save_figure(fig, ctx.out["figures"] / f"10_methods_{s.key}.png")
methods = pd.concat(tables, ignore_index=True)
# 8 significant digits, as design_sensitivity: the values end long iterations (docs/reproducibility.md)
write_table(methods, ctx.out["root"], "other_plants_methods", csv_digits=8,
            title=f"ILC methods on the plants of notebook 10 ({params.n_trials} trials, perfect model)")
headline = methods[["plant", "method", "applicable", "final_ratio", f"trials_to_{op.TARGET:g}", "monotone",
                    "diverged_at", "stalls"]]
headline

# %%
methods.loc[~methods["applicable"], ["plant", "method", "not_applicable_reason"]]

# %% [markdown]
# ## Where classical POILC stalls, over the plants and their horizons
# For each plant at each multiple of its horizon: the positive eigenvalues of H + H^T and whether
# classical POILC stalls (claim C3's criterion: ||e_n|| ≥ 10⁻² ||e_0|| and less than 1 % decrease
# over the last fifth of the trials), with the final Rayleigh quotient e_n^T (H + H^T) e_n / ||e_n||²
# (0 at a limit point of the classical update).

# %%
stalls = op.stall_search(op.horizon_cases(specs, params.horizon_scales), params.n_trials)
write_table(stalls, ctx.out["root"], "other_plants_stalls", csv_digits=8,
            title="Classical POILC over the plants and horizons: H + H^T and the stall criterion")
stalls

# %% [markdown]
# ## Claims rows
# Rows O1–O7 of the claims table (notebook 07 appends them), evaluated here from the tables just
# written; the headline table goes to the reports summary.

# %%
claims = op.evaluate_plant_claims(ctx.out["tables"])
section = ctx.out["summary_sections"] / "10_other_plants.md"
section.write_text("**Beyond the vehicle: ILC methods on other plants (notebook 10)**\n\n" + to_markdown(headline)
                   + "\n\n" + to_markdown(claims[["claim_id", "claim", "verdict_paper", "evidence_paper"]]),
                   encoding="utf-8")
claims[["claim_id", "claim", "verdict_paper", "evidence_paper"]]

# %% [markdown]
# ## What this shows
# The numbers quoted here are from the full run (200 trials, horizons × 0.25, 0.5, 1, 2); the
# tables above are what this run computed.
#
# * **A zero outside the unit circle makes H nearly singular, whatever the method.** σ_min(H)/σ_max(H)
#   is at rounding level (≤ 4.4e−14, below N·eps) on the three non-minimum-phase plants at their
#   file horizons: the lifted inverse grows like |z₀|^N (3.5^200 for the sampling zero of the
#   Freeman facility, 1.25^199 for the discrete plant). So the certified radius of the corrected
#   Proposition 1 at trial 1 is vacuous there (claim O5 fails), model-inverse ILC is not applicable
#   (cond(H) > 1e12; at half the horizon the discrete plant's 1.25^99 is still invertible), and every
#   method that converges levels off at the same plateau: on the discrete plant adaptive POILC,
#   gradient and norm-optimal ILC all end at 4.69e−3 ||e_0||, on the Freeman facility between 0.18
#   and 0.25 ||e_0||. This is the two-phase behaviour Owens & Chu (2010) describe for norm-optimal ILC
#   on non-minimum-phase plants (fast reduction, then very slow convergence), here for every method:
#   the part of r along the near-null singular directions cannot be learnt in a few hundred trials.
# * **Indefinite H + H^T is not the same as a stall** (claim O1 fails, as claim C3 found on the
#   vehicle): H + H^T is indefinite at every horizon of every plant except the minimum-phase tutorial
#   example (Moore 2006, positive definite at every N), and classical POILC stalls in 13 of these 16
#   cases, but on the robot joint at 2 s and 4 s and on the discrete plant at 4 s it keeps
#   converging (9.1e−4 and 1.8e−3 of ||e_0|| at 4 s). Where H + H^T is definite it never stalls
#   (O2 holds, M = 4, one plant).
# * **The paper's remedy helps wherever classical POILC stalls, but is no faster than the peers**
#   (O7 holds): adaptive POILC (P_0 = 0) ends at 3.7e−3 against 0.136 on the double-mass benchmark,
#   0.185 against 0.962 on the Freeman facility, 4.7e−3 against 1.1e−2 on the discrete plant. It is
#   monotone on every plant (O4 holds, as the cost identity (51) promises on a perfect model), but
#   reaches 1e−3 ||e_0|| in 200 trials only on the robot joint (3 trials) and the tutorial example
#   (O3 fails); norm-optimal ILC with r = 0.01 ||H||² ends lower on three plants (1.6e−3 on the
#   double mass, 2.1e−5 on the robot joint), equal on the discrete plant and 6 % higher on the
#   Freeman facility. P_0 = I ends higher than P_0 = 0 on three plants and the same on two.
# * **The P-type law diverges** on every plant but the tutorial example: its gain 0.5/h_l is huge
#   where h_l is small (a sampled relative-degree-3 plant), and the zero-phase Q-filter does not
#   save it (the growth is at the low frequencies the filter passes).
