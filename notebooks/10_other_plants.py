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
# `supercav/ilc/problems.py` as the reference. Each plant's `provenance` (in the plants table) says how
# far its numbers were checked: Moore's example is Moore, Chen & Ahn, "Iterative learning control: a
# tutorial and big picture view", 45th IEEE CDC (2006), *secondary* (as cited by public codes; the
# tutorial was not read); the Freeman, Lewin & Rogers (2005) facility runs in both readings, the zero
# at s = 4 as recalled and at s = 1 as in the one public copy found (`freeman2005_nmp_facility_s1`),
# both *unverified*; Longman's (2000) robot joint is *unverified* (recalled); the discrete plant
# (`owens_chu2010_discrete_nmp`) is our constructed example. The family of notebook 11, each member
# built by a stated formula, carries the conclusions.
#
#
# * classical POILC (eq. (44)); the paper's adaptive POILC with one GI step per trial
#   (eqs. (48)–(54), Q_d = qd I, μ = 0.9 × bound (56)) from P_0 = 0 and from P_0 = I;
# * the peers of notebook 02: Arimoto P-type (0.5/h_l), gradient ILC (three steps), norm-optimal
#   ILC (r = 0.01 ||H||²), model-inverse ILC, and a zero-phase Q-filtered P-type law.
#
# Perfect model, u_0 = 0, reference r(t) = amplitude · sin²(π t / horizon). A method that cannot be
# set up on a plant is listed as "not applicable" with the reason. The certified radius of the
# corrected Proposition 1 (notebook 05) at trial 1 is r_cert(1) = σ_min(H)/σ_max(H). A value at or
# below the double-precision floor N·eps is written as that bound (`*_below` columns), with its true
# value from extended precision (mpmath) beside it (`r_cert_trial1_true`).

# %% tags=["parameters"]
plant_files: list[str] = ["data/plants/freeman2005_nmp_facility.toml", "data/plants/freeman2005_nmp_facility_s1.toml", "data/plants/longman2000_robot_joint.toml", "data/plants/owens_chu2010_discrete_nmp.toml", "data/plants/moore2006_tutorial.toml"]  # plant TOML files (the double-mass reference always runs); 1 to 10 items
n_trials: int = 200  # ILC trials per method and plant; in [1, 1000]
horizon_scales: list[float] = [0.25, 0.5, 1.0, 2.0]  # trial lengths of the stall search, as multiples of each plant's horizon; each in (0.0, 2.0], 1 to 10 items
stall_trials: int = 1000  # classical POILC trials of the stall search (a fixed point needs trials after it); in [20, 5000]
certificate_scales: list[float] = [0.125, 0.25, 0.5, 1.0]  # trial lengths of claims O5 and O6 (r_cert(1), the model inverse), as multiples of each plant's horizon; each in (0.0, 2.0], 1 to 10 items
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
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
# definiteness of H + H^T, σ_min/σ_max of H, which is r_cert(1) (the double-precision bound and the true
# value), and each plant's provenance. In the figure the singular values at or below the floor are not
# drawn (rounding noise); the legend gives the true σ_min/σ_max.

# %%
plants = op.plant_rows(setups)
write_table(plants.drop(columns="source"), ctx.out["root"], "other_plants",
            title="The plants of notebook 10: zeros, H + H^T, sigma_min / sigma_max = r_cert(1), provenance")
fig = plots.singular_values_figure({s.name: op.singular_values(s) for s in setups},
                                   "Singular values of H: a zero outside the unit circle leaves one near 0",
                                   true_min=dict(zip(plants["plant"], plants["r_cert_trial1_true"])))
save_figure(fig, ctx.out["figures"] / "10_singular_values.png")
plants.drop(columns="source")

# %% [markdown]
# ## Every method on every plant

# %%
tables = []
for s in setups:
    table, runs = op.run_plant(s, params.n_trials)
    tables.append(table)
    # ||e_j|| / ||e_0|| clipped to [ROUNDING_BOUND, 1e2], to the digits the kernels fix (op.figure_ratios)
    series = [{"trial": r.table["trial"], "value": op.figure_ratios(r.error_norms),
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
# classical POILC stalls. A stall is a fixed point (`supercav.ilc.stall`, the same test as claim
# C3's on the vehicle): at trial `stall_trial` the normalised first-order decrease
# |⟨e_j, H e_j⟩| / (||e_j|| ||H e_j||) is at rounding level (≤ 10⁻⁸) and ||e|| stays unchanged
# (to 10⁻¹⁰ relative) over every later trial, while ||e_j|| is above the floor ||e*|| that no
# input reaches (`floor_ratio` = ||e*|| / ||e_0||, at the default rank tolerance N·eps·σ_max of H).
# The level of ||e_n|| plays no part. On the plants with a discrete zero outside the unit circle
# the floor is not at rounding level once the horizon is long enough (the smallest singular values
# of H fall below the tolerance: Freeman facility and robot joint at every horizon, the discrete
# plant from 2 s); elsewhere it is, and the table writes the bound (`floor_ratio_below`). The search runs
# `stall_trials` trials: a fixed point needs trials after it to be seen (the double-mass runs
# reach theirs after about 300-450 trials). The final Rayleigh quotient e_n^T (H + H^T) e_n / ||e_n||²
# is 0 at a fixed point of the classical update.

# %%
stalls = op.stall_search(op.horizon_cases(specs, params.horizon_scales), params.stall_trials)
write_table(stalls, ctx.out["root"], "other_plants_stalls", csv_digits=8,
            title="Classical POILC over the plants and horizons: H + H^T and the fixed-point stall test")
stalls

# %% [markdown]
# ## The certificate and the model inverse, per horizon
# Claims O5 and O6 depend on the horizon: r_cert(1) = σ_min/σ_max falls like |z|^−N for a zero z
# outside the unit circle, and cond(H) = 1/r_cert(1) grows like |z|^N. Per plant at each multiple
# `certificate_scales` of its horizon: r_cert(1) in double precision, or at or below the floor N·eps
# its bound (`r_cert_trial1_below`) with the true value from extended precision; whether it certifies
# 10⁻³; and whether model-inverse ILC sets up (cond(H) ≤ 10¹²).

# %%
horizons = op.horizon_rows(op.horizon_cases(specs, params.certificate_scales))
write_table(horizons, ctx.out["root"], "other_plants_horizons", csv_digits=8,
            title="r_cert(1) (bound and true value) and the model inverse per (plant, horizon): claims O5, O6")
horizons.drop(columns="model_inverse_reason")

# %% [markdown]
# ## The gain penalty: constant w against w_j = w_0 ||e_j||²
# As notebook 04 for the vehicle: classical and adaptive POILC with each plant's constant w, and with
# the error-scaled penalty w_0 = f · w / ||e_0||² (f = 1, 10⁻², 10⁻⁴), whose gain is invariant under
# e → c e. `removes_slowdown`: does the constant-w run slow down because of w (its last
# ρ = ||g||² / (w + ||g||²) < 0.5), and if so does the error-scaled penalty remove that (last ρ ≥ 0.5 or
# rounding level reached, 10⁻³ no later, final ratio no higher)? Adaptive POILC takes the exact SVD path.

# %%
penalty_table = op.penalty_rows(setups, params.n_trials)  # exact SVD path, to the digits the kernels fix
write_table(penalty_table, ctx.out["root"], "other_plants_penalty", csv_digits=8,
            title="Constant w against the error-scaled penalty w_j = w_0 ||e_j||^2 on the plants of notebook 10")
penalty_table[["plant", "method", "penalty", "w0_factor", "trials_to_1e-3", "final_ratio", "final_ratio_below",
               "final_rho", "removes_slowdown"]]

# %% [markdown]
# ## Claims rows
# Rows O1–O7 are judged once, in notebook 07's claims table (`tables/claims.csv`, and the reports
# summary), from the tables this notebook has just written; each row's computation is one function
# of `supercav/studies/claims/other_plants.py`, listed in `supercav.studies.claims.ROWS`. The
# headline table goes to this notebook's summary section.

# %%
section = ctx.out["summary_sections"] / "10_other_plants.md"
section.write_text("**Beyond the vehicle: ILC methods on other plants (notebook 10)**\n\n" + to_markdown(headline)
                   + "\n\nRows O1–O7 of the claims table (notebook 07) are judged from these tables.\n",
                   encoding="utf-8")

# %% [markdown]
# ## What this shows
# The numbers quoted here are from the full run (200 trials, horizons × 0.25, 0.5, 1, 2, 1000 trials
# of the stall search); the tables above are what this run computed.
#
# * **A zero outside the unit circle makes H nearly singular, whatever the method.** σ_min(H)/σ_max(H)
#   is below the double-precision floor (written as ≤ 4.4e−14, N·eps) on the four non-minimum-phase
#   plants at their file horizons; its true value (extended precision) is 3.6e−114 on the Freeman
#   facility (2.7e−114 in the s = 1 reading), 2.7e−107 on the robot joint and 4.0e−20 on the discrete
#   plant: the lifted inverse grows like |z₀|^N (3.5^200 for the sampling zero of the Freeman facility,
#   1.25^199 for the discrete plant). So the certified radius of the corrected Proposition 1 at trial 1
#   is vacuous there (claim O5 fails), and model-inverse ILC is not applicable (cond(H) > 1e12, O6
#   holds). Both depend on the horizon (`other_plants_horizons`): on the discrete plant at 0.25 s
#   r_cert(1) = 3.8e−3 (cond(H) = 262), so O5 holds there, the one of its 16 (plant, horizon) cases;
#   its model inverse runs at 0.25, 0.5 and 1 s (cond(H) = 262, 7.2e4, 5.1e9), where O6 fails (it holds
#   at 13 of 16). Every method that converges levels off at the same plateau: on the discrete plant adaptive
#   POILC, gradient and norm-optimal ILC all end at 4.69e−3 ||e_0||, on the Freeman facility between
#   0.18 and 0.25 ||e_0||; in its s = 1 reading the plateau is lower (adaptive POILC 9.6e−4,
#   norm-optimal 2.0e−3, gradient 0.019 to 0.032). This is the two-phase behaviour Owens & Chu (2010) describe for norm-optimal ILC
#   on non-minimum-phase plants (fast reduction, then very slow convergence), here for every method:
#   the part of r along the near-null singular directions cannot be learnt in a few hundred trials.
# * **Where H + H^T is indefinite, classical POILC stalls** (claim O1 holds, 20 of 20 cases, with the
#   fixed-point test): H + H^T is indefinite at every horizon of every plant except the minimum-phase
#   tutorial example (Moore 2006, positive definite at every N), and every one of these runs ends at a
#   fixed point above the reachable floor. The level matters not: the robot joint at 2 s and 4 s and
#   the discrete plant at 4 s are fixed points at 5.6e−3, 9.1e−4 and 1.8e−3 of ||e_0|| (from trials
#   62, 64 and 31), which the earlier level test (||e_n|| ≥ 10⁻² ||e_0||) called converging. The
#   double-mass runs reach their fixed points late (trials 291 to 438 of `stall_trials`), after the
#   200 trials of the method comparison above, where they are not yet stalls. Where H + H^T is
#   definite classical POILC never stalls (O2 holds, M = 4, one plant).
# * **The paper's remedy helps wherever classical POILC stalls, but is no faster than the peers**
#   (O7 holds, on the four plants whose classical run is a fixed point within the 200 trials):
#   adaptive POILC (P_0 = 0) ends at 0.185 against 0.962 on the Freeman facility (9.6e−4 against 0.23
#   in its s = 1 reading), 3.5e−5 against
#   5.6e−3 on the robot joint and 4.7e−3 against 1.1e−2 on the discrete plant (on the double-mass
#   benchmark, not yet a stall at trial 200, 3.7e−3 against 0.136). It is
#   monotone on every plant (O4 holds, as the cost identity (51) promises on a perfect model), but
#   reaches 1e−3 ||e_0|| in 200 trials only on the robot joint (3 trials), the tutorial example and
#   the Freeman facility's s = 1 reading (193 trials) (O3 fails); norm-optimal ILC with
#   r = 0.01 ||H||² ends lower on three plants (1.6e−3 on the double mass, 2.1e−5 on the robot joint),
#   equal on the discrete plant and higher on the Freeman facility (6 % at s = 4, 2.1 times at s = 1).
#   P_0 = I ends higher than P_0 = 0 on four plants and lower on both readings of the Freeman facility
#   (0.14 % at s = 4, 0.25 % at s = 1).
# * **The error-scaled penalty removes the late slowdown where w causes it, not the plateau of a
#   non-minimum-phase plant** (`other_plants_penalty`). On the double-mass benchmark adaptive POILC
#   (P_0 = 0) with the constant w = 1e−6 ends at 3.7e−3 ||e_0||, its last ρ at 0.006; with
#   w_j = w_0 ||e_j||² it reaches 10⁻³ at trial 90 (f = 1) or 88 (f ≤ 10⁻²) and ends at 1.4e−6 to
#   3.1e−6, so whether this case of claim O3 reaches 10⁻³ depends on the penalty. On the robot joint the
#   trials to 10⁻³ stay (3 and 14) and the final ratios halve or better; on the tutorial example every
#   POILC method ends at rounding level instead of about 1e−6. On the Freeman facility every run has
#   ρ ≈ 1 (nothing to remove: 0.18 ||e_0|| is the plant's plateau; in the s = 1 reading the constant
#   w leaves ρ = 0.76 at trial 200 and the error-scaled penalty reaches 10⁻³ at trial 192 (all f; 191 from
#   P_0 = I) instead of 193), and on the discrete plant adaptive
#   POILC ends at 4.69e−3 with every penalty and every w_0 (f = 1 to 10⁻⁴), its last ρ at 0.003
#   each time (||H P e||² / ||e||² ≈ 0.003 w_0): the error left lies in the near-null singular
#   directions, and a smaller penalty does not make the progress there faster.
# * **The P-type law diverges** on every plant but the tutorial example: its gain 0.5/h_l is huge
#   where h_l is small (a sampled relative-degree-3 plant), and the zero-phase Q-filter does not
#   save it (the growth is at the low frequencies the filter passes).
