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
# # 05 · Case 2: bounded uncertainty (paper Sections 3.3 and 4.2, Figures 6–7)
#
# **Uncertainty model.** The ILC update always uses the nominal lifted model H; the errors come
# from a true plant H_true. The uncertainty is multiplicative, H_true = (I + Δ) H, so
# Δ = H_true H⁻¹ − I (computed with a triangular solve). The error then evolves as
# e_{j+1} = e_j − α_{j+1} (I + Δ) H P_{j+1} e_j; the free response d of the true loop drops out
# of this recursion.
#
# Three sources of Δ are used:
# 1. **parameter perturbations** (eq. (57)): every entry of the continuous A, B, C multiplied by
#    1 + U(−10 %, +10 %), seeded; the fin LQR stays the nominal design; ‖Δ‖₂ is reported;
# 2. **random Δ** of a prescribed spectral norm (Gaussian, rescaled, seeded);
# 3. a **constructed worst case** Δ = −σ I, which for σ > 1 reverses the sign of the plant.
#
# Proposition 1's bound (eq. (60)) is checked on every trial.

# %% tags=["parameters"]
implementation: str = "auto"  # adaptive POILC: exact fast path (auto) or the literal dense GI step (literal); one of 'auto', 'literal'
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML
variants: list[str] = ["paper", "consistent"]  # model variants to run; 1 to 2 items; each one of 'paper', 'consistent'
n_draws: int = 0  # random parameter draws (0: the scenario's); in [0, 1000]
n_trials_small: int = 0  # trials for ||Delta|| up to 0.2 (0: the scenario's); in [0, 5000]
n_trials_large: int = 0  # trials for ||Delta|| of 1.2 (0: the scenario's); in [0, 5000]
figure_draws: int = 8  # draws of Figures 6 and 0.2-1, smallest ||Delta|| first (0: all); in [0, 1000]
n_reading_draws: int = 10  # draws per reading of '10 % uncertainty' (||Delta|| readings); in [2, 1000]
sweeps_dir: str = "reports/sweeps"  # committed sweeps of the Proposition 1 search, read and never run
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "05_case2")

# %%
import pandas as pd
from supercav.report import plots
from supercav.studies.experiments import DeltaCase, run_uncertainty_cases, uncertainty_draws
from supercav.report.figures import save_figure
from supercav.report.tables import write_table
from supercav.studies import case2
from supercav.studies.notebook import notebook_context
from supercav.vehicle.scenario import build_vehicle_ilc

ctx = notebook_context(params)  # style, root, output folders, scenario and its vehicle, the sweeps' folder
ilc, unc = dict(ctx.scenario.ilc), dict(ctx.scenario.uncertainty)
n_draws = params.n_draws or unc["n_draws"]
n_small = params.n_trials_small or unc["n_trials_small"]
n_large = params.n_trials_large or unc["n_trials_large"]
seed = unc["seed"]
BOUND = ctx.scenario.validity["small_angle_bound"]  # rad, [validity] of the scenario file
setups = {v: build_vehicle_ilc(ctx.vehicle, v, ctx.scenario) for v in params.variants}
print(f"seed = {seed}, draws = {n_draws}, spread = {unc['relative_spread']:g}")

# %% [markdown]
# ## Does 10 % parameter uncertainty give ‖Δ‖ < 0.2?

# %%
draws = {v: uncertainty_draws(ctx.vehicle, v, ctx.scenario, s, unc["relative_spread"], n_draws, seed)
         for v, s in setups.items()}
dist = case2.delta_distribution(draws, unc, seed)
write_table(dist, ctx.out["root"], "case2_delta_distribution", title="||Delta||_2 under 10 % perturbations of A, B, C")
dist

# %%
fig = plots.delta_histogram({v: [d.delta_norm for d in ds] for v, ds in draws.items()}, unc["bound_small"],
                            "Uncertainty size of 10 % parameter perturbations")
save_figure(fig, ctx.out["figures"] / "case2_delta_histogram.png")

# %% [markdown]
# ### What "parameters within 10 % of nominal" means for ‖Δ‖ (claim C8)
# The histogram above is one reading: every entry of the continuous A, B, C multiplied by
# 1 + U(−10 %, +10 %) (eq. (57)), horizon 3 s. The table below shows the others
# (`supercav/studies/delta_size.py`): each matrix alone, normal draws (standard deviation 5 %, so
# 95 % fall inside ±10 %), the physical parameters of the vehicle file re-linearised (mass,
# I_yy, l_c, x_fin, R_n, k1–k3, speed, fin effectiveness), and the worst corner of the ±10 %
# box found by a seeded vertex search. The fin LQR is always the nominal design.

# %%
dz = case2.delta_readings(setups, unc["relative_spread"], params.n_reading_draws, seed, unc["bound_small"])
readings_table, corners, horizon_delta = dz["readings"], dz["corners"], dz["horizon"]
write_table(readings_table, ctx.out["root"], "case2_delta_readings",
            title="||Delta||_2 under each reading of '10 % parameter uncertainty' (fraction below 0.2)")
write_table(corners, ctx.out["root"], "case2_delta_worst_corner", title="Worst corner of the +-10 % box (seeded vertex search)")
write_table(horizon_delta, ctx.out["root"], "case2_delta_horizon",
            title="||Delta||_2 against the trial length (entries of A, B, C, uniform; the same draws at every horizon)")
fig = plots.delta_horizon_figure(horizon_delta, unc["bound_small"],
                                 "||Delta|| under 10 % entry perturbations against the trial length")
save_figure(fig, ctx.out["figures"] / "case2_delta_vs_horizon.png")
display(readings_table[["variant", "reading", "delta_median", "fraction_below_bound", "delta_max"]])
display(corners[["variant", "reading", "delta_max", "evaluations"]])
horizon_delta

# %% [markdown]
# ## Figure 6 — ‖Δ‖ ≤ 0.2, 100 trials
# Shown: every parameter draw with ‖Δ‖ ≤ 0.2 (thin lines), plus a random Δ with ‖Δ‖ = 0.2 exactly.

# %%
case_options = dict(seed=seed, bound=BOUND, implementation=params.implementation)
small = run_uncertainty_cases(
    setups, ilc, n_small, [DeltaCase("random Delta 0.2", "random", unc["bound_small"],
                                     "random ||Delta|| = 0.2 ({n_draws} draws <= 0.2 thin)", ls="--")],
    draws={v: [d for d in ds if d.delta_norm <= unc["bound_small"]] for v, ds in draws.items()},
    max_draws=params.figure_draws, **case_options)
fig = plots.error_norms(small.series, "Figure 6: norm of the error, ||Delta|| <= 0.2", ylabel="||e_j|| / ||e_0||",
                        unlabelled_lw=0.6)
save_figure(fig, ctx.out["figures"] / "fig6_uncertainty_small.png")

# %% [markdown]
# ## Beyond Figure 6: 0.2 < ‖Δ‖ < 1
# Proposition 1 claims convergence for every ‖Δ‖ ≤ σ < 1, not only for 0.2. Shown: the
# parameter draws with 0.2 < ‖Δ‖ < 1, random Δ with ‖Δ‖ = 0.5 and 0.9, and Δ = −0.9 I
# (the true plant is 0.1 H: same direction, a tenth of the gain).

# %%
mid = run_uncertainty_cases(
    setups, ilc, n_small, [DeltaCase("random Delta 0.5", "random", 0.5, "random ||Delta|| = 0.5", ls="--"),
                           DeltaCase("random Delta 0.9", "random", 0.9, "random ||Delta|| = 0.9", ls="-."),
                           DeltaCase("constructed -0.9 I", "scaled_identity", 0.9,
                                     "Delta = -0.9 I ({n_draws} draws in (0.2, 1) thin)", ls=":")],
    draws={v: [d for d in ds if unc["bound_small"] < d.delta_norm < 1.0] for v, ds in draws.items()},
    max_draws=params.figure_draws, **case_options)
fig = plots.error_norms(mid.series, "Norm of the error for 0.2 < ||Delta|| < 1", ylabel="||e_j|| / ||e_0||",
                        unlabelled_lw=0.6)
save_figure(fig, ctx.out["figures"] / "case2_uncertainty_mid.png")

# %% [markdown]
# ## Figure 7 — ‖Δ‖ = 1.2, 10 trials
# A random Δ with ‖Δ‖ = 1.2, and the constructed worst case Δ = −1.2 I (the true plant is
# −0.2 H: every model-based step goes the wrong way).

# %%
sig = unc["bound_large"]
large = run_uncertainty_cases(
    setups, ilc, n_large, [DeltaCase("random Delta 1.2", "random", sig, f"random Delta, ||Delta|| = {sig:g}", marker="o"),
                           DeltaCase("worst case -1.2 I", "scaled_identity", sig, f"Delta = -{sig:g} I (worst case)",
                                     ls="--", marker="s")],
    **case_options)
fig = plots.error_norms(large.series, "Figure 7: norm of the error, ||Delta|| = 1.2", ylabel="||e_j|| / ||e_0||")
save_figure(fig, ctx.out["figures"] / "fig7_uncertainty_large.png")

# %% [markdown]
# ## Tables: convergence per case and Proposition 1 (eq. (60)) trial by trial

# %%
conv = case2.convergence_table(small.rows + mid.rows + large.rows)
write_table(conv, ctx.out["root"], "case2_convergence", title="Case 2: convergence under uncertainty")
prop = case2.proposition1_trials(small.checks + mid.checks + large.checks)
write_table(prop, ctx.out["root"], "case2_proposition1_trials", markdown=False)
prop_summary = (prop.groupby(["variant", "case"], sort=False)
                .agg(delta_norm=("delta_norm", "first"), trials=("trial", "size"),
                     eq60_holds=("bound_holds", "sum"), monotone=("monotone", "sum")).reset_index())
write_table(prop_summary, ctx.out["root"], "case2_proposition1_summary",
            title="Proposition 1: trials where eq. (60) holds and where ||e|| decreased")
prop_summary

# %% [markdown]
# ## Proposition 1 against causal uncertainty: a search for counterexamples
#
# **The exact one-trial error.** The update is computed on the model: g = H P_{j+1} e_j and
# α = ⟨e_j, g⟩ / (w + ‖g‖²) (eq. (50)). The true plant is (I + Δ) H, so
# e_{j+1} = e_j − α (I + Δ) g = v − α Δ g with v = e_j − α g, and
#
#   ‖e_{j+1}‖² = ‖v‖² − 2 α ⟨v, Δ g⟩ + α² ‖Δ g‖²,   with   ‖v‖² + w α² = ‖e_j‖² − ⟨e_j, g⟩² / (w + ‖g‖²)  (eq. (51)).
#
# Adding w α² to both sides: J = ‖e_{j+1}‖² + w α² = J_nominal − 2 α ⟨e_j − α g, Δ g⟩ + α² ‖Δ g‖².
# Eq. (60) keeps only the second-order term α² ‖Δ g‖² (bounded with σ²); the **cross term
# −2 α ⟨e_j − α g, Δ g⟩** is first order in Δ and can have either sign, so no bound of the
# form (60) holds on every trial, and the error can rise for ‖Δ‖ < 1 if Δ lines Δ g up
# against v. The cell below checks the expression against the simulation (`run_trials`
# with the true plant), recovering g from the recorded inputs (u_{j+1} − u_j = α P e_j).
#
# **The uncertainty must be a plant.** A dense Gaussian Δ makes (I + Δ) H non-causal. The
# search therefore uses causal families (`supercav/studies/uncertainty.py`): shifts Δ = c S^k
# (true plant (1 + c z^−k) G, over k and the sign of c), random lower-triangular Toeplitz
# (LTI) and random lower-triangular Δ, the causal part of the one-trial worst case, and the
# parameter perturbations above (whose Δ is lower-triangular Toeplitz). The closed-form
# worst case per trial, Δ = −σ sign(α) v gᵀ / (‖v‖ ‖g‖), is run too, labelled not causal;
# dense Gaussian draws are a labelled extra. Every run uses the exact SVD fast path.

# %%
from supercav.studies.uncertainty import COUNTEREXAMPLE_COLUMNS, EQ60_COLUMNS, nominal_channel, search_rows_from_sweeps

exact = case2.exact_expression(setups, draws, ilc, min(n_small, 30), params.implementation)
write_table(exact, ctx.out["root"], "prop1_exact_expression",
            title="Exact ||e_(j+1)||^2 = ||e_j - alpha g||^2 - 2 alpha <e_j - alpha g, Delta g> + alpha^2 ||Delta g||^2 against the simulation")
exact

# %% [markdown]
# ### The search, from the committed sweeps
# The search over causal Δ runs as sweeps (`data/sweeps/prop1_*.toml`, `case2_n300`,
# `case2_n2000`; committed in `reports/sweeps/`, run with `python -m supercav sweep`), finer than
# a notebook can afford: ‖Δ‖ from 0.05 to 0.99, shifts up to 200 samples, N = 300 and 2000,
# 2000 parameter draws per variant. This notebook reads them (never runs them), checks that
# their inputs are still the ones they ran with, and writes the tables the claims use.

# %%
from supercav.studies import sweep_report as sr

SEARCH_SWEEPS = ("prop1_shift", "prop1_random", "prop1_lti", "prop1_worst", "case2_n300", "case2_n2000")
status = sr.sweep_status(ctx.sweeps, ctx.root, SEARCH_SWEEPS + ("prop1_adversarial",))
for row in status.itertuples():
    print(f"{row.sweep:18s} {row.done}/{row.tasks} tasks, inputs {'current' if row.current else 'CHANGED since it ran'}")
search = search_rows_from_sweeps({name: sr.read_results(ctx.sweeps, name) for name in SEARCH_SWEEPS})
search = search[search.variant.isin(params.variants)]
# one row per Delta tried (thousands): CSV only; the summary below goes into the reports README
write_table(search[list(COUNTEREXAMPLE_COLUMNS)], ctx.out["root"], "prop1_counterexamples", markdown=False)
write_table(search[list(EQ60_COLUMNS)], ctx.out["root"], "prop1_eq60_search", markdown=False)
summary = (search.assign(counterexample=(search["n_rises"] > 0) & search["causal"] & (search["delta_norm"] < 1),
                         below_one=search["delta_norm"] < 1, eq60_violated=search["eq60_violations"] > 0)
           .groupby(["variant", "sweep", "N", "causal", "family"], sort=True)
           .agg(tried=("n_rises", "size"), below_one=("below_one", "sum"), counterexamples=("counterexample", "sum"),
                smallest_counterexample=("delta_norm", lambda x: x[search.loc[x.index, "n_rises"] > 0].min()),
                worst_ratio=("worst_ratio", "max"), eq60_violated_runs=("eq60_violated", "sum")).reset_index())
summary["inputs_current"] = summary["sweep"].map(dict(zip(status.sweep, status.current)))
write_table(summary, ctx.out["root"], "prop1_search_summary",
            title="Proposition 1 search (committed sweeps): Delta tried per family, counterexamples (||e|| rose on a trial), eq. (60) violations")
summary

# %% [markdown]
# The worst causal counterexample of the N = 300 sweeps for each variant (largest
# ‖e_{j+1}‖ / ‖e_j‖ among causal Δ with ‖Δ‖ < 1), re-run here against the nominal run:

# %%
from supercav.studies.sweep_tasks import prop1_delta_spec

channels = {v: nominal_channel(s, ilc) for v, s in setups.items()}
series = case2.worst_causal_series(channels, search, n_small, prop1_delta_spec)
fig = plots.error_norms(series, "Proposition 1: worst causal Delta found with ||Delta|| < 1", ylabel="||e_j|| / ||e_0||")
save_figure(fig, ctx.out["figures"] / "prop1_counterexamples.png")

# %% [markdown]
#
# %% [markdown]
# ## What is true: Proposition 1 corrected (claim P1c)
#
# **Proposition (P1c).** Let P_0 = 0, Q_d = q I (q ≠ 0) and 0 < μ < 1/σ_max(H)² (bound (56)).
# Let S_t = H P_t, and κ_t the condition number of S_t. If the true plant is (I + Δ) H on
# trials t − 1 and t — one Δ, any matrix, causal or not — with ‖Δ‖₂ ≤ 1/√κ_t, then the update
# (48)–(50) gives ‖e_t‖ ≤ ‖e_{t−1}‖. In particular a fixed plant with ‖Δ‖₂ ≤ min_t 1/√κ_t
# makes every trial monotone. The same holds for the incremental recursion
# e_t = e_{t−1} − α (I + Δ_t) g with another Δ_t on every trial (the change acts on the input
# increment only). It does **not** hold for a plant that changes between trials (below).
#
# **Proof.**
# 1. *S_t is symmetric and sign-definite.* Write H = U diag(σ) Vᵀ. With P_0 = 0 and
#    Q_d = q I the GI step (54) keeps P_t = V diag(x_t) Uᵀ, with
#    x ← x + μ σ (q − 2 σ x) per mode, so S_t = U diag(λ_t) Uᵀ with
#    λ_i(t) = (q/2)(1 − (1 − 2 μ σ_i²)^t) (`prop1_radius.mode_gains`; checked against the GI
#    iterate in the tests). For 0 < μ σ_i² < 1 the factor |1 − 2 μ σ_i²| < 1, so every λ_i(t)
#    has the sign of q: M_t = sign(q) S_t is symmetric positive definite with condition number
#    κ_t = max_i λ_i(t) / min_i λ_i(t).
# 2. *One trial.* On one plant e_{t−1} = e_0 − (I + Δ) H u_{t−1} and e_t = e_0 − (I + Δ) H u_t,
#    so with e = e_{t−1}, g = S_t e = H (u_t − u_{t−1})/α, α = ⟨e, g⟩/(w + ‖g‖²) (eq. (50)),
#    e_t = e − α (I + Δ) g = v − α Δ g with v = e − α g, and by the triangle inequality
#    ‖e_t‖ ≤ ‖v‖ + |α| ‖Δ‖ ‖g‖ (with equality for the rank-one Δ = −δ sign(α) v gᵀ/(‖v‖ ‖g‖)).
# 3. *In terms of an angle.* Let c = ⟨e, M e⟩/(‖e‖ ‖M e‖) be the cosine of e and M e, and
#    ρ = ‖g‖²/(w + ‖g‖²) ∈ (0, 1). From α's own formula, |α| ‖g‖ = c ρ ‖e‖ and
#    |α| ⟨e, M e⟩ = c² ρ ‖e‖², so ‖v‖² = ‖e‖² (1 − c² ρ (2 − ρ)). Hence ‖e_t‖ ≤ ‖e‖ whenever
#    √(1 − c² ρ (2 − ρ)) + δ c ρ ≤ 1, i.e. δ ≤ f(c, ρ) = (2 − ρ) c / (1 + √(1 − ρ (2 − ρ) c²)).
# 4. *Monotonicity of f.* f increases with c (numerator up, denominator down). With
#    τ = 1 − ρ, f = c (1 + τ)/(1 + R) with R = √(1 − c² + c² τ²), and ∂f/∂τ has the sign of
#    R (1 + R) − c² τ (1 + τ) = R + (1 − c²) − c² τ ≥ c τ − c² τ ≥ 0 (R ≥ c τ, c ≤ 1):
#    f decreases with ρ. So f(c, ρ) ≥ f(c_K, 1) for any c ≥ c_K and ρ < 1.
# 5. *Kantorovich.* For a symmetric positive definite M with condition number κ,
#    ⟨e, M e⟩ ≥ (2√κ/(1 + κ)) ‖e‖ ‖M e‖ for every e: c ≥ c_K = 2√κ/(1 + κ). With it,
#    √(1 − c_K²) = (κ − 1)/(κ + 1), and f(c_K, 1) = c_K/(1 + √(1 − c_K²)) = 1/√κ. ∎
#
# The bound uses nothing about Δ but its norm, so it holds for causal plants a fortiori, and
# it does not depend on e: on a fixed plant, trial by trial, whatever happened before. Since
# f(1, ρ) = 1, no trial's exact radius exceeds 1 (claim C10 follows). With w > 0 and
# ρ ≤ ρ̄ = λ_max² ‖e_0‖²/(w + λ_max² ‖e_0‖²) it improves to f(c_K, ρ̄) (column `r_cert_rho`);
# this **assumes ‖e_{t−1}‖ ≤ ‖e_0‖, i.e. that every earlier trial was monotone** (on a fixed
# plant within f(c_K, ρ̄) on every earlier trial, by induction; not after a plant change). It
# gains less than 1e−4 relative here (`r_cert_rho_gain_max_if_monotone`), so every other cell
# uses 1/√κ_t.
#
# **The smallest radius is at trial 1.** κ_1 = (σ_max/σ_min)², so r_cert(1) = σ_min/σ_max. With
# x_i = μ σ_i² ∈ (0, 1) and F_t(x) = 1 − (1 − 2x)^t, κ_t = max_i F_t(x_i)/min_i F_t(x_i)
# (`prop1_radius.rcert_minimum_case` says which case below applies):
# * if 2 x_max ≤ 1, F_t is increasing and concave with F_t(0) = 0, so F_t(x)/x decreases and
#   κ_t = F_t(x_max)/F_t(x_min) ≤ x_max/x_min = κ_1; with a = 1 − 2x_max ≤ b = 1 − 2x_min,
#   κ_{t+1} ≤ κ_t ⇔ a^t Σ_{k<t} b^k ≤ b^t Σ_{k<t} a^k ⇔ Σ_{m=1..t} b^{−m} ≤ Σ_{m=1..t} a^{−m}: κ_t is
#   non-increasing;
# * if 2 x_max > 1 (here μ = 0.9/σ_max², 2 x_max = 1.8: the factor 1 − 2x of the top modes is
#   negative and κ_t oscillates, e.g. κ_2 < κ_3 for `paper`), κ_t is not monotone, but
#   max(1, 2x) ≥ F_t(x) ≥ min(2x, 4x(1 − x)) for every t (odd and even t separately), so
#   κ_t ≤ 2x_max / min_i min(2x_i, 4x_i(1 − x_i)) = x_max/x_min = κ_1 whenever
#   x_min ≤ min(1/2, 2 x_max (1 − x_max)) (the minimum of the concave 4x(1 − x) is at x_min or
#   x_max). Both variants satisfy it (x_min ≤ 0.022 ≤ 0.18), so min_t r_cert = σ_min/σ_max
#   is proved, not only measured; without the condition it can fail (x = {0.5, 0.99}: κ_1 = 1.98,
#   κ_2 = 25).
#
# **Checked below** (`supercav.studies.case2.corrected_proposition1` computes the tables;
# `tests/test_case2_study.py` asserts what they rest on): (i) no search finds a rise at a trial t with ‖Δ‖ ≤ r_cert(t) (this
# notebook's per-trial search and the committed sweeps; the closest approach is reported);
# (ii) the per-trial bracket on the nominal trajectory: r_cert(t) ≤ the exact one-step radius
# over all Δ (rank one, ‖v‖ + |α| δ ‖g‖) ≤ the exact one-step radius over causal Δ
# (`prop1_radius.causal_worst_case`: the smallest lower-triangular Δ that makes trial t rise from
# the nominal e_{t−1}), in every row by construction (the causal Δ are a subset); (iii) the
# top of the fixed-plant bracket [min r_cert, ·], the smallest **fixed causal** Δ found that
# makes ‖e_j‖ rise (the `prop1_adversarial` sweep: the exact one-step causal worst case aimed at
# one trial, re-aimed along its own trajectory, and causal FIR of bounded H∞ norm, bisected on
# ‖Δ‖ and each level checked by a full run from trial 1), re-verified here. It runs along its
# own perturbed trajectory, not the nominal one, so it is not an upper end of (ii) and is kept
# in its own column (`r_fixed_causal_counterexample`, at the trial where its run first rises);
# (iv) the cost of a monotone method: α scaled by the largest β_t ≤ 1 with f(c_t, β_t ρ_t) ≥ δ.
#
# **A plant that changes between trials.** If trial t runs on (I + Δ_t) H, then
# e_t = e_0 − (I + Δ_t) H u_t and e_t = e_{t−1} − α (I + Δ_t) g − (Δ_t − Δ_{t−1}) H u_{t−1}:
# the last term is the change times the previous trial's output, not a multiple of the error.
# With ‖Δ_t‖ ≤ r_cert(t) steps 2–5 bound the rest, so at a switching trial
#
#   i − 1 ≤ ‖e_t‖/‖e_{t−1}‖ ≤ 1 + i,   i = ‖(Δ_t − Δ_{t−1}) H u_{t−1}‖/‖e_{t−1}‖,
#
# and since H u_{t−1} tends to (I + Δ)⁻¹ e_0 while e_{t−1} → 0, i grows without bound: no
# error-relative guarantee can exist at a switch, however small the change. From the next trial
# on the plant is fixed again and the certificate holds from whatever e_t the switch left.
# `tables/prop1_trial_varying` checks both on gain steps Δ_t = ±0.5 r_cert(t0) I from trial t0 on.

# %%
adv = sr.read_results(ctx.sweeps, "prop1_adversarial")
adv = adv[adv.variant.isin(params.variants) & adv.found.astype(bool)] if adv is not None else pd.DataFrame()
p1c = case2.corrected_proposition1(channels, search, adv, large.runs, n_trials=n_small, seed=seed,
                                   bound_small=float(unc["bound_small"]), cost_trials=ilc["n_trials"],
                                   delta_spec=prop1_delta_spec)
radius_summary, trial_varying, step_cost = p1c["summary"], p1c["trial_varying"], p1c["step_cost"]
write_table(p1c["radius_rows"], ctx.out["root"], "prop1_radius", markdown=False)
write_table(radius_summary, ctx.out["root"], "prop1_radius_summary",
            title="Corrected Proposition 1: certified radius, its verification, the brackets, the cost, its scope")
write_table(trial_varying, ctx.out["root"], "prop1_trial_varying",
            title="A plant that changes between trials: gain step of +-0.5 r_cert(t0) from trial t0 on (outside P1c's scope)")
write_table(step_cost, ctx.out["root"], "prop1_step_cost",
            title="A monotone step for ||Delta|| <= delta: alpha scaled by beta_t (online: measured cosine; a_priori: Kantorovich)")
fig = plots.prop1_radius_figure(p1c["radius"], adv, p1c["bracket_top"])
save_figure(fig, ctx.out["figures"] / "prop1_radius.png")
display(radius_summary.T)
display(trial_varying)
step_cost
