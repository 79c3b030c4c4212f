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
# # 03 · The gradient-iterative solver of A X + X^T B = F (paper Section 3.2)
#
# The adaptive compensation of Section 3.1 needs P with H P + P^T H^T = Q_d (eq. (52)). The
# paper solves it with the gradient-iterative (GI) algorithm of eq. (54) for the general
# equation A X + X^T B = F (eq. (53)), convergent for 0 < μ < μ_0 of eq. (55), which with
# A = H, B = H^T becomes the bound 1/λ_max(H H^T) of eq. (56). This notebook checks
#
# * convergence against μ, including steps past the bound (they diverge);
# * the GI limit against the exact solution P = ½ H^{-1} Q_d, the minimum-norm solution and
#   the non-uniqueness of the solution (P + H^{-1} S, S skew);
# * the general form with A ≠ B^T against a Kronecker (vec) solution, and that (55) reduces to
#   (56);
# * the effect of the initial iterate P_0 (the paper does not give it) on GI and on the
#   adaptive POILC of the vehicle's ILC channel.
#
# Sign convention: eq. (52) as written, H P + P^T H^T = Q_d, with the paper's Q_d = −I.

# %% tags=["parameters"]
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML
variant: str = "paper"  # model variant (the mu sweep runs on every variant); one of 'paper', 'consistent'
gi_horizon: float = 1.0  # trial length of the H used by GI (s); in [0.05, 10.0]
mu_fractions: list[float] = [0.25, 0.5, 0.9, 0.99, 1.05, 1.5]  # GI step / eq. (56) bound; each above 0, 1 to 20 items
max_iter: int = 20000  # GI iteration limit per run; in [1, 200000]
n_trials: int = 200  # ILC trials for the P0 comparison; in [1, 5000]
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "03_gi_solver")

# %%
import numpy as np
import pandas as pd
from supercav.report import plots
from supercav.studies import section3 as s3
from supercav.report.figures import save_figure
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.report.tables import bound_rounding, write_table
from supercav.studies.notebook import notebook_context
from supercav.vehicle.model import VARIANTS
from supercav.vehicle.scenario import build_vehicle_ilc, definiteness

ctx = notebook_context(params)  # style, root, output folders, scenario and its vehicle
ilc = dict(ctx.scenario.ilc)
SEED = 3          # random test matrices (small cases, skew S)
SMALL_N = 10      # size of the random Lyapunov case solved by Kronecker lstsq (N^2 unknowns)
GENERAL_SIZES = [(6, 6), (4, 6)]   # (n, m) of the random A X + X^T B = F cases
TOL = 1e-8        # relative residual that counts as converged in the mu sweep

gi_setup = build_vehicle_ilc(ctx.vehicle, params.variant, ctx.scenario, horizon=params.gi_horizon)
H = gi_setup.H.dense()
N = H.shape[0]
Qd = ilc["qd"] * np.eye(N)
bound = gi_lyapunov_bound(H)
print(f"{params.variant} model, horizon {params.gi_horizon:g} s: H is {N} x {N}, "
      f"||H||_2 = {np.linalg.norm(H, 2):.4g}, cond(H) = {np.linalg.cond(H):.3g}, bound (56) = {bound:.4g}, "
      f"H + H^T {definiteness(H)['verdict']} (GI does not need definiteness)")

# %% [markdown]
# ## Convergence against μ
# GI from P_0 = 0, μ = fraction × bound (56), stopped at relative residual
# ||Q_d − H P − P^T H^T||_F / ||Q_d||_F ≤ 1e−8 or when the residual exceeds 1e12 × its initial
# value (`allow_unstable_mu=True` lets the steps past the bound run). For this special case the
# bound is tight: the largest singular value of P ↦ H P + P^T H^T is 2 σ_max(H), so the top
# mode is multiplied by 1 − 2 μ σ_max² per step, which leaves (−1, 1) as soon as μ > bound.
#
#
# The sweep runs on each variant's own H (claim C7 judges each variant on its own); the
# figure shows the `variant` parameter's.

# %%
sweeps, histories = [], {}
for v in VARIANTS:
    H_v = H if v == params.variant else build_vehicle_ilc(ctx.vehicle, v, ctx.scenario, horizon=params.gi_horizon).H.dense()
    sweep_v, histories[v] = s3.mu_sweep(H_v, ilc["qd"] * np.eye(len(H_v)), params.mu_fractions, params.max_iter, tol=TOL)
    sweeps.append(sweep_v.assign(variant=v, N=len(H_v))[["variant", "N", *sweep_v.columns]])
sweep = pd.concat(sweeps, ignore_index=True)
write_table(sweep, ctx.out["root"], "gi_mu_sweep", title=f"GI on H P + P^T H^T = Qd against mu, each variant's H (N = {N})")
fig = plots.gi_residual_figure(histories[params.variant], np.linalg.norm(Qd),
                               f"GI residual against mu ({params.variant} model, N = {N})")
save_figure(fig, ctx.out["figures"] / "03_gi_residual_vs_mu.png")
sweep[["variant", "mu_fraction", "mu", "converged", "iterations", "final_relative_residual", "diverged", "residual_monotone"]]

# %% [markdown]
# The iteration count falls like 1/μ while μ is well inside the bound (the slow modes set
# it) and rises again close to the bound (the fastest mode then oscillates with factor
# |1 − 2μ/bound|); anywhere inside the bound the residual norm never increases, past it the
# run diverges.
#
# ## Against the exact, the minimum-norm and the other solutions
# * On the vehicle's H: P_exact = ½ H^{-1} Q_d, the GI limit from P_0 = 0 (to 1e−12), their
#   difference, and the **min-norm certificate** ||Y − Y^T|| / ||Y|| of Y = H^{-T} P: the map
#   L(P) = H P + P^T H^T has adjoint L*(R) = 2 H^T R on symmetric R, so a solution is the
#   minimum-norm one iff it is H^T Y with Y symmetric (this works at N = 100, where the
#   Kronecker form with N² = 10⁴ unknowns is out of reach).
# * Non-uniqueness: P_exact + H^{-1} S for a random skew S also solves eq. (52).
# * A small random case (N = 10, dense H, random symmetric negative-definite Q_d ≠ q I), where
#   the Kronecker least-squares solution (`solve_ax_xtb_kron`) gives the minimum-norm solution
#   directly; K has rank N(N+1)/2, its null space being the N(N−1)/2 skew directions.
# * The general form with A ≠ B^T (random n × m, consistent F): n = m (unique solution) and
#   n < m (underdetermined: GI from zero and lstsq both give the minimum-norm solution).
# * Bound (55) with A = H, B = H^T against bound (56).

# %%
rng = np.random.default_rng(SEED)
rows, P_gi = s3.lyapunov_exact_checks(H, Qd, rng, case=f"vehicle H ({params.variant})",
                                      tol=1e-12, max_iter=max(params.max_iter, 1000))
rows += s3.small_case_checks(SMALL_N, rng)
for n, m in GENERAL_SIZES:
    rows += s3.general_form_checks(n, m, rng)
rows += s3.bound_identity(H)
# residuals of exact solutions and identities are rounding noise (<= 2e-15 here): written as the
# bound 1e-14 (column value_below), not as one CPU's digits
exact = bound_rounding(pd.DataFrame(rows), ["value"], bound=1e-14)
exact.insert(0, "seed", SEED)  # the draws above all come from default_rng(SEED)
write_table(exact, ctx.out["root"], "gi_exact_comparison", title="GI against exact, minimum-norm and Kronecker solutions")
pd.set_option("display.max_colwidth", 70)
exact

# %% [markdown]
# With Q_d = q I (the paper's −I), P_exact = ½ q H^{-1} = H^T (½ q (H H^T)^{-1}) is itself of the
# form H^T Y with Y symmetric, so it **is** the minimum-norm solution and GI from zero converges
# to it; for a general Q_d (the random case) the two differ by a term H^{-1} S.
#
# ## The effect of P_0
# The adaptive update after trial j uses P_{j+1} = P_j + μ H^T (Q_d − H P_j − P_j^T H^T) (one GI
# step first; `AdaptivePOILC`, `lyapunov="gi_step"`), so the first ILC update is
# u_1 = α_1 P_1 e_0:
#
# * P_0 = 0: P_1 = μ H^T Q_d = −μ H^T, so u_1 is a gradient (adjoint) ILC step — checked below
#   as the cosine between u_1 and the first input of gradient ILC;
# * P_0 = I: P_1 = I + μ H^T (Q_d − H − H^T). That is classical POILC only if the correction
#   is small against I; the table gives ||P_1 − P_0||_2 and the cosine of u_1 with the
#   first input of classical POILC.
#
# GI part on the H above (N from `gi_horizon`); ILC part on the full channel of the scenario.

# %%
gi_rows, gi_hist = s3.p0_gi_comparison(H, Qd, mu_fraction=ilc["mu_fraction"], tol=TOL, max_iter=params.max_iter)
channel = build_vehicle_ilc(ctx.vehicle, params.variant, ctx.scenario)
ilc_rows, ilc_runs = s3.first_update_diagnostics(channel, ilc, params.n_trials)
p0_table = pd.DataFrame([{"P0": k, "variant": params.variant, "gi_N": N, "ilc_N": channel.H.N,
                          **gi_rows.get(k, {}), **ilc_rows[k]} for k in ("zero", "identity", "classical")])
p0_table = bound_rounding(p0_table, ["gi_limit_min_norm_certificate"])  # from P_0 = 0 it is rounding noise
write_table(p0_table, ctx.out["root"], "gi_p0_effect", title="Effect of P0 on GI and on adaptive POILC")
fig = plots.p0_effect_figure(gi_hist, np.linalg.norm(Qd), ilc_runs,
                          f"Effect of P0 ({params.variant} model; GI N = {N}, ILC N = {channel.H.N})")
save_figure(fig, ctx.out["figures"] / "03_gi_p0_effect.png")
p0_table.T

# %% [markdown]
# ## What this shows
# (Numbers from the full run with the default parameters, `paper` model, N = 100 for GI and
# N = 300 for the ILC runs.)
#
# * GI converges for every μ inside the bound (56) with a non-increasing residual and diverges
#   for μ = 1.05 and 1.5 × bound, on each variant's H: the bound is sharp for this special case.
#   The fastest of the tested steps is 0.9 × bound (≈ 380 iterations to 1e−8 on either H),
#   0.99 × bound needs about twice as many.
# * P_exact solves eq. (52) to rounding (below 1e−14), the GI limit to its tolerance, and they agree
#   to ~1e−12: for Q_d = −I both are the minimum-norm solution. Adding H^{-1} S (S skew) gives
#   other exact solutions. In the random case with a general Q_d, GI from zero matches the
#   Kronecker minimum-norm solution to ~1e−12 while P_exact is a different (larger) solution.
# * The general form with A ≠ B^T converges to the Kronecker solution; (55) with A = H,
#   B = H^T equals (56) to rounding.
# * P_0 = 0 makes the first ILC update exactly a gradient step (cosine 1). P_0 = I does **not**
#   give classical POILC's first update here: the GI correction has spectral norm ≈ 1.7 (larger
#   than I itself), and the cosine of u_1 with classical POILC's u_1 is about −0.84 for the
#   `paper` model. From P_0 = I, GI converges to a solution that is not the minimum-norm one,
#   and adaptive POILC converges much more slowly on the vehicle channel (≈ 0.70 of ||e_0||
#   after 200 trials against ≈ 3e−4 from P_0 = 0). The notes' statement "with P_0 = I the first
#   update is classical POILC" holds only for an update that uses P_0 before the first GI step.
