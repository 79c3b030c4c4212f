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
# # 04 · Case 1: perfect model (paper Section 4.1, Figures 1–5)
#
# The fin LQR loop (trial 0, the paper's "conventional LQR") plus the cavitator ILC
# feed-forward, with the ILC update using the exact lifted model of the loop. For each model
# variant (`paper`: eqs. (27)–(28) as printed; `consistent`: the Jacobian of the nonlinear
# model) this notebook reproduces
#
# * Figure 1 — the block diagram, drawn from the loop that is implemented;
# * Figure 2 — pitch rate against the command for several trials;
# * Figure 3 — ||e_j|| over the trials, proposed (adaptive compensation) against classical POILC;
# * Figure 4 — ||e_j|| for several Q_d;
# * Figure 5 — the ILC after two trials against the LQR alone, with the input signals;
#
# and checks that scaling Q_d by c acts like dividing w by c² (reproduction notes §4).
# Every design choice comes from the scenario file in `data/scenarios/`.

# %% tags=["parameters"]
implementation: str = "auto"  # adaptive POILC: exact fast path (auto) or the literal dense GI step (literal); one of 'auto', 'literal'
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML
variants: list[str] = ["paper", "consistent"]  # model variants to run; 1 to 2 items; each one of 'paper', 'consistent'
n_trials: int = 0  # ILC trials (0: the scenario's [ilc] n_trials); in [0, 5000]
horizon: float = 0.0  # trial length in s (0: the scenario's); in [0.0, 20.0]
figure2_trials: list[int] = [0, 1, 2, 5, 20, 200]  # trials drawn in Figure 2 (one beyond n_trials is named, not drawn); each in [0, 5000], 1 to 20 items
qd_equivalence_factors: list[float] = [2.0, 3.0]  # factors c in Q_d -> c Q_d; each above 0, 1 to 10 items
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "04_case1")

# %%
import numpy as np
import pandas as pd
from supercav.report import plots
from supercav.studies.experiments import (BASELINE_DIGITS, CONVERGENCE_DIGITS, ERROR_NORM_DIGITS,
                                          classical_strict_decrease, qd_w_equivalence)
from supercav.report.figures import save_figure
from supercav.report.tables import ROUNDING_BOUND, write_table
from supercav.vehicle.scenario import build_vehicle_ilc
from supercav.studies import case1
from supercav.studies import penalty
from supercav.studies.notebook import notebook_context

ctx = notebook_context(params)  # style, root, output folders, scenario and its vehicle
ilc = dict(ctx.scenario.ilc)
BOUND = ctx.scenario.validity["small_angle_bound"]  # rad, [validity] of the scenario file
horizon_s = params.horizon if params.horizon > 0 else ctx.scenario.sampling["horizon"]
setups = {v: build_vehicle_ilc(ctx.vehicle, v, ctx.scenario, horizon=horizon_s) for v in params.variants}
setup_table = case1.setup_table(setups)
write_table(setup_table, ctx.out["root"], "case1_setup", title="Case 1 set-up: fin LQR and definiteness of H + H^T")
setup_table

# %% [markdown]
# ## Figure 1 — the loop as implemented
# δ_f = −K x + N_r r (fin LQR, `control.dlqr`), δ_c = u_j (ILC feed-forward), output q.

# %%
first = params.variants[0]
fig = plots.block_diagram(setups[first].fin.K, setups[first].fin.N_r, first)
save_figure(fig, ctx.out["figures"] / "fig1_block_diagram.png")

# %% [markdown]
# ## Classical POILC against adaptive compensation (Figure 3)
# Classical: eqs. (40), (44). Proposed: eqs. (48)–(51) with one GI step of eq. (54) per trial,
# Q_d = qd·I in the convention of eq. (52), P_0 and μ from the scenario file. With
# `implementation = "auto"` the adaptive runs use the exact fast path of `supercav/ilc/fast.py`
# (same iterates, different arithmetic; `"literal"` forces the dense GI step of eq. (54)).

# %%
qd_scales = sorted(set(ilc["qd_scales"]) | {1.0})  # the Q_d = qd I run (c = 1) is the "proposed" run of Figure 3
runs, qd_runs = case1.method_runs(setups, ilc, qd_scales, params.n_trials, params.implementation)
fig = plots.error_norms(case1.error_norm_series(runs), "Figure 3: norm of the error, proposed vs classical POILC")
save_figure(fig, ctx.out["figures"] / "fig3_error_norm.png")

# %% [markdown]
# ### Eq. (46) at full precision (claim C3b)
# For classical POILC, ‖e_{j+1}‖² = ‖e_j‖² − X²(2w + ‖He_j‖²)/(w + ‖He_j‖²)² with X = ⟨e_j, He_j⟩
# (eq. (47)): the decrease is strict on every trial with X ≠ 0. Where the run approaches C3's
# fixed point the decrease becomes too small to show, first in the tables' 12 digits, then in
# double precision; a count of "trials without a decrease" in the rounded norms measures the
# arithmetic, not the method. The table judges the strict decrease from the closed form.

# %%
strict_table = pd.DataFrame([classical_strict_decrease(v, runs[(v, "classical POILC")], s.H, ilc["w"])
                             for v, s in setups.items()])
write_table(strict_table, ctx.out["root"], "case1_strict_decrease",
            title="Classical POILC: eq. (46) judged from the closed form of eq. (47) (trials from which the decrease "
                  "no longer shows)")
strict_table

# %% [markdown]
# ## Figure 2 — pitch rate against the command
# The outputs are simulated in the time domain with `control.forced_response` of the closed
# loop (independent of the lifted model); the largest difference from the lifted prediction
# d + H u_j is printed as a check. A trial of `figure2_trials` beyond `n_trials` is not drawn,
# and the output and the figure say so.

# %%
for v, s in setups.items():
    tr = case1.tracking_outputs(s, runs[(v, "adaptive POILC")], params.figure2_trials, params.n_trials)
    if tr["note"]:
        print(f"{v}: {tr['note']}")
    agree = ROUNDING_BOUND * max(1.0, np.abs(s.r_full).max())  # the difference is rounding noise: its bound
    assert tr["max_lifted_difference"] <= agree
    print(f"{v}: max |q_sim - q_lifted| <= {agree:.0e} rad/s")
    fig = plots.tracking_plot(s.t_full, s.r_full, tr["outputs"], f"Figure 2 ({v}): pitch-rate command tracking",
                              note=tr["note"])
    save_figure(fig, ctx.out["figures"] / f"fig2_tracking_{v}.png")

# %% [markdown]
# ## Figure 4 — several Q_d

# %%
fig = plots.error_norms(case1.qd_series(qd_runs, ilc["qd"]), "Figure 4: norm of the error for different desired Lyapunov matrices")
save_figure(fig, ctx.out["figures"] / "fig4_qd_scaling.png")

# %% [markdown]
# ### Why a bigger Q_d converges faster: it is a smaller w
# With P_0 = 0 the GI iterates scale exactly with Q_d, so the update with c·Q_d and w equals
# the update with Q_d and w / c². The two runs below agree to rounding.

# %%
eq_rows = [{"variant": v, **qd_w_equivalence(s, ilc, c, params.n_trials, params.implementation)}
           for v, s in setups.items() for c in params.qd_equivalence_factors]
eq_table = pd.DataFrame(eq_rows)
# the difference is rounding noise: checked against a bound, and the bound is what the table says
QD_W_BOUND = 1e-11
assert (eq_table["max_rel_diff"] <= QD_W_BOUND).all(), eq_table["max_rel_diff"].max()
eq_table = eq_table.drop(columns="max_rel_diff").assign(max_rel_diff_below=QD_W_BOUND)
write_table(eq_table, ctx.out["root"], "case1_qd_w_equivalence", title="Q_d -> c Q_d against w -> w / c^2")
eq_table

# %% [markdown]
# ## Figure 5 — two ILC trials against the LQR alone

# %% [markdown]
# Baselines (claim C6): the ILC starts from the LQR trial, so "better than the LQR after two
# trials" holds for any monotone ILC. Fairer references: zero output (||r||), the LQR with
# N_r = 0 (the loop stays at rest, so the same), and a finite-horizon preview feed-forward on
# the fin, δ_f = −K x + v with v chosen over the whole horizon (`supercav/studies/baselines.py`):
# once with the LQR's own weight ratio and once (almost) pure least squares, the best the fin
# alone can do. H depends only on K, so none of these changes H.

# %%
baselines_table, fig5_curves = case1.baseline_study(setups, runs, ctx.scenario.fin_lqr, BOUND)
for v, s in setups.items():
    fig = plots.lqr_vs_ilc_plot(s.t_full, s.r_full, fig5_curves[v],
                                f"Figure 5 ({v}): proposed ILC after two trials vs conventional LQR and baselines")
    save_figure(fig, ctx.out["figures"] / f"fig5_lqr_vs_ilc_{v}.png")
write_table(baselines_table, ctx.out["root"], "case1_baselines", csv_digits=BASELINE_DIGITS,
            title="Baselines against adaptive POILC (ilc_beats_at_trial: first trial with a smaller ||e||; empty: never)")
series, lines = case1.baseline_lines(setups, runs, baselines_table)  # N_r = 0 left out: identical to y = 0
fig = plots.baselines_figure(series, lines, "Adaptive POILC against the baselines (horizontal lines)")
save_figure(fig, ctx.out["figures"] / "fig5_baselines.png")
baselines_table

# %% [markdown]
# ## Convergence tables
# `worst_ratio` is max ‖e_{j+1}‖/‖e_j‖ as the table writes it (12 digits); whether a run is monotone
# (claims C3b, C4) is `rises_beyond_rounding`, the trials whose error rose by more than 1e−12 ‖e_j‖,
# counted here on the run's full-precision norms (a rise the 12 digits would hide still counts).

# %%
conv, error_norms_long = case1.convergence_tables(setups, runs, qd_runs, ilc["w"], BOUND)
write_table(conv, ctx.out["root"], "case1_convergence", csv_digits=CONVERGENCE_DIGITS,
            title="Case 1: convergence (||e_j|| in rad/s)")
write_table(error_norms_long, ctx.out["root"], "case1_error_norms", markdown=False, csv_digits=ERROR_NORM_DIGITS)
conv[["variant", "method", "qd_scale", "e_0", "e_2", "trials_to_0.01", "worst_ratio", "rises_beyond_rounding",
      "final_ratio", "alpha_max_rad", "delta_f_max_rad", "trials_outside_bound"]]

# %% [markdown]
# ## The gain penalty w: a choice the paper leaves open
# Eq. (43) asks only w > 0; the scenario picks w = 2.5e−7. The gain α = ⟨e, g⟩ / (w + ||g||²)
# (g = H e classical, g = H P e adaptive) is ρ = ||g||² / (w + ||g||²) of the w → 0 gain, so once
# ||g||² is comparable with w a constant w, not the method, sets the late convergence. The table
# runs the three POILC methods over seven decades of w (two points per decade, the scenario's
# value among them; `w_rel` = w / ||H e_0||², which transfers between plants) and gives the trials
# to 10⁻³ ||e_0|| (empty: not within the run), the final ratio and ρ of the last update
# (`final_rho`). These runs always take the exact fast paths (15 values of w, three methods per variant).

# %%
w_table = penalty.w_sensitivity(setups, ilc, params.n_trials)
write_table(w_table, ctx.out["root"], "w_sensitivity", csv_digits=8,
            title=f"Trials to 1e-3 ||e_0|| against the gain penalty w ({params.n_trials} trials, Case 1)")
fig = plots.w_sensitivity_figure(w_table, ilc["w"], params.n_trials,
                                 "Case 1: trials to 1e-3 of ||e_0|| against the gain penalty w")
save_figure(fig, ctx.out["figures"] / "04_w_sensitivity.png")
w_table.pivot(index="w", columns=["variant", "method"], values="trials_to_1e-3")

# %% [markdown]
# ### A scale-free penalty: w_j = w_0 ||e_j||²
# With `penalty="error_scaled"` the penalty of trial j is w_0 ||e_j||², so α is invariant under
# e → c e and the step cannot shrink because the error got small. w_0 = f · w / ||e_0||² (f = 1:
# the same penalty as the scenario's at trial 0). `removes_slowdown` says whether the constant-w
# run slows down because of w (its last ρ < 0.5) and, if so, whether the error-scaled run removes
# that (last ρ ≥ 0.5 or rounding level reached, 10⁻³ no later, final ratio no higher). Notebook 10
# makes the same comparison on the other plants.

# %%
scaled = penalty.penalty_comparison({v: (s, ilc) for v, s in setups.items()}, params.n_trials)
write_table(scaled, ctx.out["root"], "penalty_error_scaled", csv_digits=8,
            title="Constant w (the scenario's) against the error-scaled penalty w_j = w_0 ||e_j||^2 (Case 1)")
scaled[["variant", "method", "penalty", "w0_factor", "trials_to_1e-3", "final_ratio", "final_ratio_below",
        "final_rho", "removes_slowdown"]]

# %% [markdown]
# **What the full run shows** (200 trials; the tables above are what this run computed). Adaptive
# POILC from P_0 = 0 reaches 10⁻³ ||e_0|| at trial 94 (paper) and 39 (consistent) with the
# scenario's w, at trial 50 and 7 with w / 100, and no earlier for any smaller w of the grid (down
# to 2.5e−12); from w = 2.5e−6 on it does not get there in 200 trials. Its last ρ is below 0.007
# at every w: however small w is, the constant penalty throttles the late step. With the
# error-scaled penalty it reaches 10⁻³ at trial 50 and 7 for every w_0 tried and ends at rounding
# level, so the late slowdown on the vehicle comes from w. Classical POILC on the consistent model
# reaches 10⁻³ at trial 12 for every w up to 2.5e−6; on the paper model it stops at 0.658 ||e_0||
# and adaptive POILC from P_0 = I at 0.705 and 0.528 at every w, with ρ = 1: the penalty is not
# what holds them (a fixed point of the classical update; P_0 = I, notebook 03), and the
# error-scaled penalty changes neither.

# %% [markdown]
# ## What makes the proposed method converge (claim C4)
# With P_0 = 0 and Q_d = q I every GI iterate has the form P_j = Hᵀ s_j(H Hᵀ) for a
# polynomial s_j (reproduction notes §6), so H P_j is symmetric and H P_j + P_jᵀ Hᵀ has the
# sign of q from the first trial on: each update is a spectrally filtered gradient step. The
# table checks this with dense P_j at a few trials (extreme eigenvalues, symmetry defect
# ||H P − (H P)ᵀ||_F / ||H P||_F and the residual of eq. (52)); the figure shows the extreme
# eigenvalues on every trial. With P_0 = I, H P_0 + P_0ᵀ Hᵀ = H + Hᵀ is indefinite and stays
# so for several trials, and the run converges far more slowly (notebook 03, `gi_p0_effect`);
# `case1_p_definiteness` checks the sign-definiteness on **every** trial for both P_0 (a
# Cholesky factorisation of S X + Xᵀ S in the SVD basis). The paper does not give P_0, so
# claim C4 is judged from the scenario's P_0 = 0 and claim C4b from P_0 = I (the table's
# final ratio and rises beyond rounding).

# %%
ps = case1.p_structure_study(setups, ilc, runs, params.n_trials)  # final, worst ratios, rises of each run: C4, C4b
p_structure, p_definite = ps["structure"], ps["definite"]
write_table(p_definite, ctx.out["root"], "case1_p_definiteness", markdown=False)
display(p_definite[~p_definite.definite].groupby(["variant", "p0"]).trial.agg(["size", "max"]))
write_table(p_structure, ctx.out["root"], "case1_p_structure", csv_digits=CONVERGENCE_DIGITS,
            title="Adaptive POILC: H P_j + P_j^T H^T (extreme eigenvalues), symmetry of H P_j, residual of eq. (52)")
fig = plots.error_norms(ps["series"], "P_0 = 0: H P_j + P_j^T H^T is negative definite from trial 1", ylabel="value")
save_figure(fig, ctx.out["figures"] / "case1_p_structure.png")
p_structure

# %% [markdown]
# ## Data to re-run the Case 1 loop independently
# `reports/data/case1_<variant>.npz` holds H, r, d, w, μ, Q_d, P_0, n_trials and t: enough to
# re-implement eqs. (48)–(54) from scratch and compare with `case1_error_norms.csv` (each array to
# 12 significant digits of its largest entry, the key `significant_digits`: the digits that do not
# depend on the CPU's vector kernels).

# %%
case1.write_loop_data(setups, ilc, params.n_trials, ctx.out["data"])
