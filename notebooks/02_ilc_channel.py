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
# # 02 · The ILC channel: sign-definiteness of H + H^T and the ILC methods (paper Sections 3, 3.1)
#
# The ILC channel is the cavitator feed-forward u_j = δ_c into the fin-stabilised loop
# (fin LQR δ_f = −K x + N_r r), output q; its lifted model is e_j = r − d − H u_j with H
# lower-triangular Toeplitz (eq. (37)). Classical parameter-optimal ILC (POILC, eqs. (40)–(47))
# drives ||e_j|| to zero only if H + H^T is sign-definite; the adaptive compensation of
# Section 3.1 (eqs. (48)–(52)) is the paper's remedy. This notebook shows, for both model
# variants (`paper`: eqs. (27)–(28) as printed; `consistent`: the Jacobian of the nonlinear
# model),
#
# * the eigenvalues of H + H^T for the default design and for a definite design;
# * a map of the definiteness over the fin LQR weight on q and the sample time, and why the
#   default scenario is chosen;
# * classical against adaptive POILC and the peer methods (Arimoto P-type, gradient,
#   norm-optimal, model-inverse) on the same trials;
# * the Rayleigh quotient e_j^T (H + H^T) e_j / ||e_j||^2 of classical POILC, which goes to 0
#   where it stalls.

# %% tags=["parameters"]
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML
variants: list[str] = ["paper", "consistent"]  # model variants to run; 1 to 2 items; each one of 'paper', 'consistent'
n_trials: int = 200  # ILC trials per method; in [1, 5000]
q_pitch_rate_grid: list[float] = [0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0]  # fin LQR weights on q of the definiteness map (s^2/rad^2); each above 0, 1 to 50 items
dt_grid: list[float] = [0.005, 0.01, 0.02]  # sample times of the definiteness map (s); each at least 0.0001, 1 to 10 items
map_horizon: float = 0.0  # trial length of the definiteness map in s (0: the scenario's); in [0.0, 20.0]
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "02_ilc_channel")

# %%
import numpy as np
import pandas as pd
from supercav.report import plots
from supercav.studies import section3 as s3
from supercav.report.figures import save_figure
from supercav.report.tables import ROUNDING_BOUND, write_table
from supercav.studies.notebook import notebook_context
from supercav.vehicle.scenario import build_vehicle_ilc, definiteness, definiteness_map

ctx = notebook_context(params)  # style, root, output folders, scenario and its vehicle
ilc = dict(ctx.scenario.ilc)
Q_DEFAULT = ctx.scenario.fin_lqr["q_pitch_rate"]
DT_DEFAULT = ctx.scenario.sampling["dt"]
Q_DEFINITE = 10.0          # heavy pitch-rate weight: the contrast design (reproduction notes §3)
ARIMOTO_FRACTION = 0.5     # P-type gain 0.5 / h_l: I - gamma H has spectral radius 0.5
NORM_OPTIMAL_R = 1.0       # r of the norm-optimal cost ||e_{j+1}||^2 + r ||u_{j+1} - u_j||^2
HORIZONS = [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0]   # trial lengths (s) for the horizon check
print(f"default design: q weight {Q_DEFAULT:g}, dt {DT_DEFAULT:g} s, horizon {ctx.scenario.sampling['horizon']:g} s")

# %% [markdown]
# ## Eigenvalues of H + H^T (Section 3)
# H is lower triangular with h_l on its diagonal, so its own eigenvalues all equal h_l (< 0
# here); the paper's "some eigenvalues of H were positive and some others negative"
# (Section 4.1) can only refer to the symmetric part H + H^T, which is what decides POILC's
# zero convergence.

# %%
setups = {}
for v in params.variants:
    setups[(v, f"default (q weight {Q_DEFAULT:g})")] = build_vehicle_ilc(ctx.vehicle, v, ctx.scenario)
    setups[(v, f"definite (q weight {Q_DEFINITE:g})")] = build_vehicle_ilc(ctx.vehicle, v, ctx.scenario,
                                                                          q_pitch_rate=Q_DEFINITE)
dfn_table = s3.definiteness_rows(setups, definiteness)
write_table(dfn_table, ctx.out["root"], "ilc_definiteness", title="Eigenvalues of H + H^T on the ILC channel")
eigs = {f"{v}, {d}": definiteness(s.H)["eigenvalues"] for (v, d), s in setups.items()}
fig = plots.eigenvalue_figure(eigs, f"Eigenvalues of H + H^T (dt = {DT_DEFAULT:g} s, N = {dfn_table['N'].iloc[0]})")
save_figure(fig, ctx.out["figures"] / "02_eigenvalues_HHt.png")
dfn_table

# %% [markdown]
# ## Definiteness map over the fin weight on q and the sample time
# Each point rebuilds the fin LQR (`control.dlqr`, Q = diag(q_α, q_weight), R = r_fin) and the
# lifted H, and counts the positive eigenvalues of H + H^T. The red square marks the default
# scenario.
#
# Indefiniteness of H + H^T is necessary for classical POILC to stall, not sufficient
# (whether the iterates reach a point with e^T (H + H^T) e = 0 at non-zero error depends on r
# and d). So at every map point classical POILC is also run (`section3.design_point`), and
# the second row of panels shows its final ratio. **A stall is a fixed point**
# (`supercav.ilc.stall`, the one test of every table and claim that says "stall"): at some trial j
# the normalised first-order decrease |⟨e_j, H e_j⟩| / (||e_j|| ||H e_j||) is at rounding level
# (≤ 10⁻⁸), ||e|| stays unchanged (to 10⁻¹⁰ relative) over every later trial, and ||e_j|| is above
# the floor ||e*|| that no input reaches (here at rounding level: H has full rank). The level of
# ||e_n|| / ||e_0|| plays no part; `design_sensitivity.csv` gives the trial j as `stall_trial`.

# %%
map_h = params.map_horizon if params.map_horizon > 0 else ctx.scenario.sampling["horizon"]
dmap = definiteness_map(ctx.vehicle, ctx.scenario, params.variants, params.q_pitch_rate_grid, params.dt_grid,
                        horizon=map_h)
dmap = s3.mark_chosen(dmap, Q_DEFAULT, DT_DEFAULT)
dmap.insert(3, "horizon_s", map_h)
write_table(dmap, ctx.out["root"], "ilc_definiteness_map",
            title=f"Definiteness of H + H^T over the fin q weight and dt (horizon {map_h:g} s)")
# design sensitivity (claim C3): does classical POILC stall at each map point?
design = pd.DataFrame([s3.design_point(ctx.vehicle, ctx.scenario, r.variant, ctx.scenario.fin_lqr["q_alpha"], r.q_pitch_rate,
                                       ctx.scenario.fin_lqr["r_fin"], r.dt_s, horizon=map_h, n_trials=params.n_trials,
                                       n_positive=r.n_positive)  # the map's eigenvalue count, not recomputed
                       for r in dmap.itertuples()])
# 8 significant digits: the final ratios end 200 trials of an iteration whose rounding differs
# between CPUs at the 11th-12th digit (docs/reproducibility.md); 8 are more than any check needs
write_table(design[list(s3.DESIGN_COLUMNS)], ctx.out["root"], "design_sensitivity", markdown=False, csv_digits=8)
fig = plots.definiteness_map_plot(dmap, chosen=(Q_DEFAULT, DT_DEFAULT), design=design)
save_figure(fig, ctx.out["figures"] / "02_definiteness_map.png")
map_summary = s3.describe_map(dmap)
chosen_rows = dmap[dmap["chosen"]][["variant", "q_pitch_rate", "dt_s", "N", "eig_max", "n_positive", "verdict"]]
display(map_summary)
chosen_rows

# %% [markdown]
# ### The trial length matters too
# At the default fin design the positive eigenvalue of the printed model appears only for
# long enough trials: H + H^T of a shorter leading block is a principal submatrix, so its
# largest eigenvalue can only grow with N (Cauchy interlacing).

# %%
hz = s3.definiteness_vs_horizon(lambda v, **kw: build_vehicle_ilc(ctx.vehicle, v, ctx.scenario, **kw), definiteness,
                                params.variants, HORIZONS)
write_table(hz, ctx.out["root"], "ilc_definiteness_horizon",
            title=f"Definiteness of H + H^T against the trial length (default design, dt = {DT_DEFAULT:g} s)")
hz

# %% [markdown]
# ### Why the default design is chosen
# The paper states (Section 4.1) that H + H^T of its vehicle is **indefinite** and that
# classical methods therefore struggle; the adaptive compensation is motivated by exactly that
# case. The paper does not give its feedback design, so the default scenario picks the fin LQR
# of the reproduction notes §3 with a light pitch-rate weight (q weight 0.01, dt = 0.01 s):
#
# * **printed model (`paper`)**: the default design gives an indefinite H + H^T with one
#   positive eigenvalue (≈ +1.7 against a most negative ≈ −40, N = 300), i.e. it reproduces
#   the situation the paper describes. On the full map, every weight up to 0.1 is indefinite
#   at all three sample times and 0.3 is indefinite at dt ≤ 0.01 s (one or two positive
#   eigenvalues); from weight 1 upwards H + H^T is negative definite at every dt. A heavy
#   q weight (10) gives a negative-definite design, the contrast case.
#   This needs a long enough trial: at the default design the printed model's H + H^T is
#   negative definite for horizons up to about 1.25 s and indefinite from 1.5 s on (one
#   positive eigenvalue up to 3 s, two at 4 s, three at 6 s), so the default 3 s horizon is
#   inside the indefinite range (a map with a short `map_horizon`, as in quick runs, can show
#   the default point as definite).
# * **consistent model**: H + H^T is negative definite at **every** tested point (largest
#   eigenvalue ≤ −3.3 over the grid), so with the model that matches the printed nonlinear
#   equations the indefiniteness the paper reports does not arise for this loop.
#
# So the indefiniteness is a property of the printed linearisation together with a lightly
# damped fin loop; the default scenario is chosen because it is the notes' design and it
# reproduces the paper's indefinite case with the printed model. (The numbers quoted here are
# from the full run on the default grids; the tables above are what this run computed.)

# %% [markdown]
# ## Classical against adaptive POILC and the peer methods (Sections 3, 3.1)
# Same problem, same number of trials, perfect model, u_0 = 0 (trial 0 is the LQR alone):
#
# * classical POILC (eq. (44)) and adaptive POILC (eqs. (48)–(54): one GI step per trial,
#   Q_d, μ, P_0 and w from the scenario file);
# * Arimoto P-type u ← u + γ e with γ = 0.5 / h_l (asymptotically stable: I − γH has all
#   eigenvalues 0.5, but monotone decrease of ||e|| is not guaranteed);
# * gradient ILC u ← u + β H^T e with β = 1/||H||², 1.9/||H||² and an exact line search;
#   norm-optimal ILC with r = 1; model-inverse ILC.

# %%
runs, conv_rows = {}, []
for v in params.variants:
    s = setups[(v, f"default (q weight {Q_DEFAULT:g})")]
    methods = s3.comparison_methods(s, ilc, ARIMOTO_FRACTION, NORM_OPTIMAL_R)
    runs[v] = s3.run_comparison(methods, s.problem, params.n_trials)
    table_v = s3.comparison_table(runs[v], s.dt, {"variant": v, "H+H^T": definiteness(s.H)["verdict"]})
    for col, vals in s3.peak_columns(s, runs[v], ctx.scenario.validity["small_angle_bound"]).items():
        table_v[col] = vals  # peak |alpha|, |q|, |delta_f|, |delta_c| over each run's trials
    conv_rows.append(table_v)
    # below FIGURE_FLOOR ||e_0|| an error norm is not resolved (noise of ROUNDING_BOUND ||e_0||): drawn at the floor band
    e_floor = s3.FIGURE_FLOOR * runs[v]["classical POILC"].error_norms[0]  # every run starts from u_0 = 0
    series = [{"trial": r.table["trial"], "value": s3.at_floor(r.error_norms, e_floor), "label": name,
               "ls": "-" if "POILC" in name else "--"} for name, r in runs[v].items()]
    fig = plots.methods_figure(series, f"{v} model, default design: ||e_j|| of the ILC methods", ylabel="||e_j|| (rad/s)",
                               floor=(e_floor, f"below {s3.FIGURE_FLOOR:g} ||e_0||: not resolved (rounding {ROUNDING_BOUND:g} ||e_0||)"))
    save_figure(fig, ctx.out["figures"] / f"02_methods_{v}.png")
comparison = pd.concat(conv_rows, ignore_index=True)
grad = pd.DataFrame([row for v in params.variants
                     for row in s3.gradient_conditioning(setups[(v, f"default (q weight {Q_DEFAULT:g})")], runs[v])])
write_table(grad, ctx.out["root"], "ilc_gradient_conditioning",
            title="Gradient ILC: conditioning of H and the slowest mode's contraction, predicted and measured")
display(grad)
write_table(comparison, ctx.out["root"], "ilc_method_comparison",
            title=f"ILC methods on the vehicle channel ({params.n_trials} trials, ||e_j|| in rad/s)")
comparison[["variant", "H+H^T", "method", "e_0", "e_1", "e_10", "final_ratio", "trials_to_0.01",
            "worst_ratio_above_floor", "monotone", "diverged_at", "alpha_max_rad", "trials_outside_bound"]]

# %% [markdown]
# ## Where classical POILC stalls: e^T (H + H^T) e / ||e||^2
# POILC's cost identity (notes §4) makes ||e_j|| monotone for any H; its limit points satisfy
# e^T (H + H^T) e = 0. The runner records this quotient in the `sym_rayleigh` column (row j
# holds the quotient of e_{j−1}, the error used to form u_j); it is checked here against a
# direct computation from the stored errors (to the bound printed: their difference is rounding
# noise; the last quotient rounded as `final_sym_rayleigh` is). For adaptive POILC the same column holds
# e^T (H P + P^T H^T) e / ||e||², which tends to the value of Q_d = −I (−1) as P converges.

# %%
ray_series, checks = [], []
for v in params.variants:
    s = setups[(v, f"default (q weight {Q_DEFAULT:g})")]
    cl = runs[v]["classical POILC"]
    trials, col = s3.rayleigh_by_error_trial(cl)
    direct = s3.sym_rayleigh(s.H, cl.e[:-1])
    tol = 1e-9 * max(1.0, np.nanmax(np.abs(direct)))  # rounding noise below it: printed as the bound checked
    assert float(np.nanmax(np.abs(col - direct))) <= tol
    checks.append({"variant": v, "max |column - direct| below": tol, "first": float(direct[0]),
                   "last": float(np.round(direct[-1], s3.RAYLEIGH_DECIMALS)) + 0.0,  # as final_sym_rayleigh
                   "final ||e||/||e_0||": float(cl.error_norms[-1] / cl.error_norms[0])})
    ray_series.append({"trial": trials, "value": col, "label": f"{v}: classical, M = H + H^T",
                       "color": plots.VARIANT_COLORS[v], "ls": "-"})
    t_ad, col_ad = s3.rayleigh_by_error_trial(runs[v]["adaptive POILC"])
    ray_series.append({"trial": t_ad, "value": col_ad, "label": f"{v}: adaptive, M = H P + P^T H^T",
                       "color": plots.VARIANT_COLORS[v], "ls": "--"})
lam = max(float(np.max(np.abs(definiteness(setups[(v, f"default (q weight {Q_DEFAULT:g})")].H)["eigenvalues"])))
          for v in params.variants)
fig = plots.rayleigh_figure(ray_series, "Rayleigh quotient of the POILC updates (magnitude)",
                            floor=(s3.FIGURE_FLOOR * lam, f"below {s3.FIGURE_FLOOR:g} max|eig(H + H^T)|: not resolved"))
save_figure(fig, ctx.out["figures"] / "02_rayleigh.png")
pd.DataFrame(checks)

# %% [markdown]
# ## What this shows
# * Indefinite is not stalled: on the printed model classical POILC stalls (criterion above)
#   at most, but not all, of the indefinite map points; at the others (q weight 0.1 and 0.3,
#   and 0.03 at dt = 0.02 s in the full run) it converges although H + H^T has a positive
#   eigenvalue. It never stalls at a definite point (`design_sensitivity.csv`, claim C3).
# * With the printed model and the default design, H + H^T is indefinite (one positive
#   eigenvalue); classical POILC then decreases ||e_j|| monotonically but stalls: a fixed point
#   from trial 60 at about 66 % of ||e_0|| in the full run (not the 97 % of the notes' own
#   set-up), with the Rayleigh quotient going to 0 (≈ 1e−15 by trial 200), as the theory says. Adaptive POILC
#   keeps converging (≈ 3e−4 of ||e_0|| after 200 trials).
# * With the consistent model H + H^T is negative definite and classical POILC converges
#   (≈ 1e−5 of ||e_0||), its quotient staying ≤ λ_max(H + H^T) < 0.
# * The peer methods that use H more fully (norm-optimal, model-inverse) reach machine
#   precision in a few trials on this perfect model; gradient ILC is monotone but slow
#   (≈ 0.19 of ||e_0|| after 200 trials on the printed model); the P-type law converges to
#   rounding level but on the printed model its error first grows (worst trial-to-trial
#   ratio ≈ 1.06, ||e_10|| > ||e_0||) before it collapses around trial 15–20. The
#   `monotone` column ignores ratios once ||e_j|| < 1e−10 ||e_0|| (rounding noise). This
#   comparison is on a perfect model only; Case 2 (notebook 05) treats model uncertainty.
# * Gradient ILC is slow because of the conditioning of H, not its indefiniteness: each left
#   singular direction contracts by |1 − β σ_i²| whatever the sign of H + H^T, and
#   σ_min/σ_max of H is far smaller for the printed model than for the consistent one
#   (`ilc_gradient_conditioning`: the slowest mode's predicted contraction equals the measured
#   one). A larger step (1.9/||H||²) or an exact line search barely helps (claim C11).
# * On the consistent model adaptive POILC (P_0 = 0, one GI step per trial) is *slower* than
#   classical POILC in the long run (≈ 4e−4 against ≈ 1e−5 of ||e_0|| after 200 trials):
#   compensation is only an advantage where H + H^T is indefinite.
