# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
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
implementation = "auto"
scenario_file = "data/scenarios/default.toml"
variants = ["paper", "consistent"]
n_draws = 0
n_trials_small = 0
n_trials_large = 0
search_draws = 4
out_dir = "reports"

# %%
from supercav.nbparams import validate_parameters
params = validate_parameters(globals(), "05_case2")

# %%
import numpy as np
import pandas as pd
from supercav import plots
from supercav.experiments import (adaptive_from_scenario, delta_generator, convergence_summary, long_error_table,
                                  problem_with_true_plant, proposition1_check, random_delta,
                                  uncertainty_draws)
from supercav.figures import apply_deterministic_style, save_figure
from supercav.ilc import run_trials
from supercav.nbparams import repo_root
from supercav.params import load_scenario, load_vehicle
from supercav.report import output_dirs, write_table
from supercav.scenario import build_vehicle_ilc, trial_peaks

apply_deterministic_style()
ROOT = repo_root()
OUT = output_dirs(ROOT / params.out_dir)
scenario = load_scenario(ROOT / params.scenario_file)
vehicle = load_vehicle(scenario.vehicle_path(ROOT))
ilc, unc = dict(scenario.ilc), dict(scenario.uncertainty)
n_draws = params.n_draws or unc["n_draws"]
n_small = params.n_trials_small or unc["n_trials_small"]
n_large = params.n_trials_large or unc["n_trials_large"]
seed = unc["seed"]
BOUND = scenario.validity["small_angle_bound"]  # rad, [validity] of the scenario file
setups = {v: build_vehicle_ilc(vehicle, v, scenario) for v in params.variants}
print(f"seed = {seed}, draws = {n_draws}, spread = {unc['relative_spread']:g}")

# %% [markdown]
# ## Does 10 % parameter uncertainty give ‖Δ‖ < 0.2?

# %%
draws = {v: uncertainty_draws(vehicle, v, scenario, s, unc["relative_spread"], n_draws, seed)
         for v, s in setups.items()}
dist_rows = []
for v, ds in draws.items():
    dn = np.array([d.delta_norm for d in ds])
    dist_rows.append({"variant": v, "seed": seed, "n_draws": dn.size, "spread": unc["relative_spread"],
                      "delta_min": dn.min(), "delta_median": np.median(dn), "delta_p90": np.quantile(dn, 0.9),
                      "delta_max": dn.max(), "fraction_below_0.2": float(np.mean(dn < unc["bound_small"])),
                      "fraction_below_1": float(np.mean(dn < 1.0))})
dist = pd.DataFrame(dist_rows)
write_table(dist, OUT["root"], "case2_delta_distribution", title="||Delta||_2 under 10 % perturbations of A, B, C")
dist

# %%
import matplotlib.pyplot as plt
fig, ax = plt.subplots(figsize=(7, 4))
for v, ds in draws.items():
    ax.hist([d.delta_norm for d in ds], bins=20, alpha=0.6, label=v, color=plots.VARIANT_COLORS[v])
ax.axvline(unc["bound_small"], color="k", ls="--", label="0.2 (eq. 63)")
ax.axvline(1.0, color="k", ls=":", label="1 (eq. 59)")
ax.set_xlabel("||Delta||_2"); ax.set_ylabel("draws"); ax.legend(); ax.set_title("Uncertainty size of 10 % parameter perturbations")
fig.tight_layout()
save_figure(fig, OUT["figures"] / "case2_delta_histogram.png")

# %% [markdown]
# ### What "parameters within 10 % of nominal" means for ‖Δ‖ (claim C8)
# The histogram above is one reading: every entry of the continuous A, B, C multiplied by
# 1 + U(−10 %, +10 %) (eq. (57)), horizon 3 s. The table below shows the others
# (`supercav/delta_size.py`): each matrix alone, normal draws (standard deviation 5 %, so
# 95 % fall inside ±10 %), the physical parameters of the vehicle file re-linearised (mass,
# I_yy, l_c, x_fin, R_n, k1–k3, speed, fin effectiveness), and the worst corner of the ±10 %
# box found by a seeded vertex search. The fin LQR is always the nominal design.

# %%
from supercav.delta_size import MATRIX_SETS, horizon_rows, nominal_loop, reading_row, vertex_search

HORIZONS_DELTA = [1.0, 1.5, 3.0, 6.0]   # s: how ||Delta|| grows with the trial length
n_reading = max(4, n_draws // 2)
spread = unc["relative_spread"]
reading_rows, corner_rows, horizon_table = [], [], []
for vi, (v, s) in enumerate(setups.items()):
    loop = nominal_loop(s)
    readings = [(f"entries of {name}, {dist}", "matrix", which, dist)
                for name, which in MATRIX_SETS.items() for dist in ("uniform", "normal")]
    readings += [(f"physical parameters, {dist}", "physical", (), dist) for dist in ("uniform", "normal")]
    for ri, (name, kind, which, dist) in enumerate(readings):
        reading_rows.append(reading_row(loop, name, kind, which, dist, spread, n_reading, (seed, 8, vi, ri),
                                        bound=unc["bound_small"]))
    for ki, kind in enumerate(("matrix", "physical")):
        corner_rows.append(vertex_search(loop, kind, spread, (seed, 9, vi, ki)))
    loop_long = nominal_loop(s, n_max=int(round(max(HORIZONS_DELTA) / s.dt)) - s.problem.l + 1)
    horizon_table += horizon_rows(loop_long, HORIZONS_DELTA, spread, n_reading, (seed, 10, vi), bound=unc["bound_small"])
readings_table = pd.DataFrame(reading_rows)
write_table(readings_table, OUT["root"], "case2_delta_readings",
            title="||Delta||_2 under each reading of '10 % parameter uncertainty' (fraction below 0.2)")
corners = pd.DataFrame(corner_rows)
write_table(corners, OUT["root"], "case2_delta_worst_corner", title="Worst corner of the +-10 % box (seeded vertex search)")
horizon_delta = pd.DataFrame(horizon_table)
write_table(horizon_delta, OUT["root"], "case2_delta_horizon",
            title="||Delta||_2 against the trial length (entries of A, B, C, uniform; the same draws at every horizon)")
fig, ax = plt.subplots(figsize=(7, 4))
for v, sub in horizon_delta.groupby("variant", sort=False):
    ax.plot(sub["horizon_s"], sub["delta_median"], "o-", color=plots.VARIANT_COLORS[v], label=f"{v}: median")
    ax.plot(sub["horizon_s"], sub["delta_max"], "s--", color=plots.VARIANT_COLORS[v], label=f"{v}: max")
ax.axhline(unc["bound_small"], color="k", ls="--", lw=0.8, label="0.2 (eq. 63)")
ax.axhline(1.0, color="k", ls=":", lw=0.8, label="1 (eq. 59)")
ax.set_yscale("log"); ax.set_xlabel("horizon (s)"); ax.set_ylabel("||Delta||_2"); ax.legend(fontsize=8)
ax.set_title("||Delta|| under 10 % entry perturbations against the trial length")
fig.tight_layout()
save_figure(fig, OUT["figures"] / "case2_delta_vs_horizon.png")
display(readings_table[["variant", "reading", "delta_median", "fraction_below_bound", "delta_max"]])
display(corners[["variant", "reading", "delta_max", "evaluations"]])
horizon_delta

# %% [markdown]
# ## Figure 6 — ‖Δ‖ ≤ 0.2, 100 trials
# Shown: every parameter draw with ‖Δ‖ ≤ 0.2 (thin lines), plus a random Δ with ‖Δ‖ = 0.2 exactly.

# %%
runs, checks, rows = {}, [], []
def run_case(v, label, problem, sigma, n, seed_key=""):
    s = setups[v]
    res = run_trials(adaptive_from_scenario(s, ilc, name="adaptive POILC", implementation=params.implementation),
                     problem, n, model=s.H,
                     stop_on_divergence=False, divergence_factor=1e8)
    chk = proposition1_check(res, ilc["w"], sigma)
    runs[(v, label)] = res
    checks.append(chk.assign(variant=v, case=label, delta_norm=sigma))
    pk = trial_peaks(s, res.u, BOUND)  # the nominal loop driven by the run's inputs
    rows.append(convergence_summary(res, s.dt, {"variant": v, "case": label, "delta_norm": sigma, "seed_key": seed_key,
                                                "alpha_max_rad": pk["alpha_max_rad"].max(), "q_max_rad_s": pk["q_max_rad_s"].max(),
                                                "delta_f_max_rad": pk["delta_f_max_rad"].max(),
                                                "delta_c_max_rad": pk["delta_c_max_rad"].max(),
                                                "trials_outside_bound": int((~pk["inside_bound"]).sum()),
                                                "eq60_holds_fraction": float(chk["bound_holds"].mean()) if len(chk) else np.nan,
                                                "monotone_fraction": float(chk["monotone"].mean()) if len(chk) else np.nan,
                                                "diverged_at": res.diverged_at if res.diverged_at is not None else np.nan},
                                     checkpoints=(0, 1, 2, 5, 10, 20, 50, 100)))
    return res

series = []
for v, s in setups.items():
    small = [d for d in draws[v] if d.delta_norm <= unc["bound_small"]]
    for d in small:
        res = run_case(v, f"draw {d.index}", d.problem, d.delta_norm, n_small, f"{seed}/draw {d.index}")
        series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                       "label": None, "color": plots.VARIANT_COLORS[v], "ls": "-"})
    rng, key = delta_generator(seed, v, "random Delta 0.2")
    res = run_case(v, "random Delta 0.2", problem_with_true_plant(s.problem, random_delta(s.H.N, unc["bound_small"], rng)),
                   unc["bound_small"], n_small, key)
    series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                   "label": f"{v}: random ||Delta|| = 0.2 ({len(small)} draws <= 0.2 thin)", "color": plots.VARIANT_COLORS[v], "ls": "--"})
fig = plots.error_norms(series, "Figure 6: norm of the error, ||Delta|| <= 0.2", ylabel="||e_j|| / ||e_0||")
for line in fig.axes[0].lines:
    if line.get_label().startswith("_"):
        line.set_linewidth(0.6)
save_figure(fig, OUT["figures"] / "fig6_uncertainty_small.png")

# %% [markdown]
# ## Beyond Figure 6: 0.2 < ‖Δ‖ < 1
# Proposition 1 claims convergence for every ‖Δ‖ ≤ σ < 1, not only for 0.2. Shown: the
# parameter draws with 0.2 < ‖Δ‖ < 1, random Δ with ‖Δ‖ = 0.5 and 0.9, and Δ = −0.9 I
# (the true plant is 0.1 H: same direction, a tenth of the gain).

# %%
series = []
for v, s in setups.items():
    mid = [d for d in draws[v] if unc["bound_small"] < d.delta_norm < 1.0]
    for d in mid:
        res = run_case(v, f"draw {d.index}", d.problem, d.delta_norm, n_small, f"{seed}/draw {d.index}")
        series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                       "label": None, "color": plots.VARIANT_COLORS[v], "ls": "-"})
    for sig in (0.5, 0.9):
        rng, key = delta_generator(seed, v, f"random Delta {sig:g}")
        res = run_case(v, f"random Delta {sig:g}", problem_with_true_plant(s.problem, random_delta(s.H.N, sig, rng)),
                       sig, n_small, key)
        series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                       "label": f"{v}: random ||Delta|| = {sig:g}", "color": plots.VARIANT_COLORS[v],
                       "ls": "--" if sig == 0.5 else "-.", "marker": None})
    res = run_case(v, "constructed -0.9 I", problem_with_true_plant(s.problem, -0.9 * np.eye(s.H.N)), 0.9, n_small)
    series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                   "label": f"{v}: Delta = -0.9 I ({len(mid)} draws in (0.2, 1) thin)", "color": plots.VARIANT_COLORS[v], "ls": ":"})
fig = plots.error_norms(series, "Norm of the error for 0.2 < ||Delta|| < 1", ylabel="||e_j|| / ||e_0||")
for line in fig.axes[0].lines:
    if line.get_label().startswith("_"):
        line.set_linewidth(0.6)
save_figure(fig, OUT["figures"] / "case2_uncertainty_mid.png")

# %% [markdown]
# ## Figure 7 — ‖Δ‖ = 1.2, 10 trials
# A random Δ with ‖Δ‖ = 1.2, and the constructed worst case Δ = −1.2 I (the true plant is
# −0.2 H: every model-based step goes the wrong way).

# %%
series = []
for v, s in setups.items():
    sig = unc["bound_large"]
    rng, key = delta_generator(seed, v, "random Delta 1.2")
    r1 = run_case(v, "random Delta 1.2", problem_with_true_plant(s.problem, random_delta(s.H.N, sig, rng)), sig, n_large, key)
    r2 = run_case(v, "worst case -1.2 I", problem_with_true_plant(s.problem, -sig * np.eye(s.H.N)), sig, n_large)
    series.append({"trial": r1.table["trial"], "value": r1.error_norms / r1.error_norms[0],
                   "label": f"{v}: random Delta, ||Delta|| = {sig:g}", "color": plots.VARIANT_COLORS[v], "ls": "-", "marker": "o"})
    series.append({"trial": r2.table["trial"], "value": r2.error_norms / r2.error_norms[0],
                   "label": f"{v}: Delta = -{sig:g} I (worst case)", "color": plots.VARIANT_COLORS[v], "ls": "--", "marker": "s"})
fig = plots.error_norms(series, "Figure 7: norm of the error, ||Delta|| = 1.2", ylabel="||e_j|| / ||e_0||")
save_figure(fig, OUT["figures"] / "fig7_uncertainty_large.png")

# %% [markdown]
# ## Tables: convergence per case and Proposition 1 (eq. (60)) trial by trial

# %%
conv = pd.DataFrame(rows)
write_table(conv, OUT["root"], "case2_convergence", title="Case 2: convergence under uncertainty")
prop = pd.concat(checks, ignore_index=True)
write_table(prop, OUT["root"], "case2_proposition1_trials", markdown=False)
prop_summary = (prop.groupby(["variant", "case"], sort=False)
                .agg(delta_norm=("delta_norm", "first"), trials=("trial", "size"),
                     eq60_holds=("bound_holds", "sum"), monotone=("monotone", "sum")).reset_index())
write_table(prop_summary, OUT["root"], "case2_proposition1_summary",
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
# search therefore uses causal families (`supercav/uncertainty.py`): shifts Δ = c S^k
# (true plant (1 + c z^−k) G, over k and the sign of c), random lower-triangular Toeplitz
# (LTI) and random lower-triangular Δ, the causal part of the one-trial worst case, and the
# parameter perturbations above (whose Δ is lower-triangular Toeplitz). The closed-form
# worst case per trial, Δ = −σ sign(α) v gᵀ / (‖v‖ ‖g‖), is run too, labelled not causal;
# dense Gaussian draws are a labelled extra. Every run uses the exact SVD fast path.

# %%
from supercav.uncertainty import (COUNTEREXAMPLE_COLUMNS, EQ60_COLUMNS, DeltaSpec, counterexample_search,
                                  default_search_specs, nominal_channel, one_trial_terms, run_under_delta,
                                  true_plant_row)

exact_rows = []
for v, s in setups.items():
    N = s.H.N
    for label, delta in ((f"shift -0.9 S^2", -0.9 * np.eye(N, k=-2)), ("parameter draw 0", None)):
        if delta is None:
            prob = draws[v][0].problem
            Ht = prob.plant.dense()
        else:
            prob = problem_with_true_plant(s.problem, delta)
            Ht = prob.plant.dense()
        res = run_trials(adaptive_from_scenario(s, ilc, name="adaptive POILC", implementation=params.implementation),
                         prob, min(n_small, 30), model=s.H)
        H = s.H.dense()
        worst, cross_max = 0.0, 0.0
        for j in range(len(res.e) - 1):
            a = float(res.table["alpha"].iloc[j + 1])
            g = H @ (res.u[j + 1] - res.u[j]) / a
            t = one_trial_terms(res.e[j], g, a, Ht @ ((res.u[j + 1] - res.u[j]) / a) - g, ilc["w"])
            actual = float(res.e[j + 1] @ res.e[j + 1])
            worst = max(worst, abs(t["e_next_sq"] - actual) / actual)
            cross_max = max(cross_max, t["cross"] / float(res.e[j] @ res.e[j]))
        exact_rows.append({"variant": v, "case": label, "trials": len(res.e) - 1,
                           "max_rel_error_of_expression": worst, "max_cross_term_over_e_j_sq": cross_max})
        assert worst < 1e-10, (v, label, worst)
exact = pd.DataFrame(exact_rows)
write_table(exact, OUT["root"], "prop1_exact_expression",
            title="Exact ||e_(j+1)||^2 = ||e_j - alpha g||^2 - 2 alpha <e_j - alpha g, Delta g> + alpha^2 ||Delta g||^2 against the simulation")
exact

# %%
levels = sorted({float(unc["bound_small"]), 0.5, 0.9, 0.99})
channels = {v: nominal_channel(s, ilc) for v, s in setups.items()}
search_rows, search_specs = [], {}
for v, ch in channels.items():
    search_specs[v] = default_search_specs(levels, n_random=params.search_draws, seed=seed)
    search_rows += [{**row, "spec_index": i} for i, row in
                    enumerate(counterexample_search(ch, search_specs[v], n_small))]
    for d in draws[v]:
        if d.delta_norm < 1.0:
            search_rows.append(true_plant_row(ch, d.problem.plant.dense(), d.problem.r - d.problem.d,
                                              "parameter", f"A, B, C entries x (1 + U(-{unc['relative_spread']:g}, "
                                              f"{unc['relative_spread']:g})); draw {d.index}; seed {seed}", n_small))
search = pd.DataFrame(search_rows)
# one row per Delta tried (hundreds): CSV only; the summary below goes into the reports README
write_table(search[list(COUNTEREXAMPLE_COLUMNS)], OUT["root"], "prop1_counterexamples", markdown=False)
write_table(search[list(EQ60_COLUMNS)], OUT["root"], "prop1_eq60_search", markdown=False)
summary = (search.assign(counterexample=search["n_rises"] > 0, below_one=search["delta_norm"] < 1,
                         eq60_violated=search["eq60_violations"] > 0)
           .groupby(["variant", "causal", "family"], sort=False)
           .agg(tried=("n_rises", "size"), below_one=("below_one", "sum"), counterexamples=("counterexample", "sum"),
                worst_ratio=("worst_ratio", "max"), eq60_violated_runs=("eq60_violated", "sum"),
                eq60_max_violation_rel=("eq60_max_violation_rel", "max")).reset_index())
write_table(summary, OUT["root"], "prop1_search_summary",
            title="Proposition 1 search: Delta tried per family, counterexamples (||e|| rose on a trial), eq. (60) violations")
summary

# %% [markdown]
# The worst causal counterexample found for each variant (largest ‖e_{j+1}‖ / ‖e_j‖ among
# causal Δ with ‖Δ‖ < 1), against the nominal run:

# %%
series = []
for v, ch in channels.items():
    causal = search[(search.variant == v) & search.causal & (search.delta_norm < 1) & (search.family != "parameter")]
    if causal.empty:
        continue
    worst = causal.loc[causal["worst_ratio"].idxmax()]
    run = run_under_delta(ch, search_specs[v][int(worst["spec_index"])], n_small)
    nominal = run_under_delta(ch, DeltaSpec("shift", 0.0, (("k", 0), ("sign", 1))), n_small)
    series.append({"trial": np.arange(run["error_norms"].size), "value": run["error_norms"] / run["error_norms"][0],
                   "label": f"{v}: {worst['family']} ({worst['params']}), ||Delta|| = {worst['delta_norm']:g}",
                   "color": plots.VARIANT_COLORS[v], "ls": "-"})
    series.append({"trial": np.arange(nominal["error_norms"].size), "value": nominal["error_norms"] / nominal["error_norms"][0],
                   "label": f"{v}: nominal (Delta = 0)", "color": plots.VARIANT_COLORS[v], "ls": ":"})
fig = plots.error_norms(series, "Proposition 1: worst causal Delta found with ||Delta|| < 1", ylabel="||e_j|| / ||e_0||")
save_figure(fig, OUT["figures"] / "prop1_counterexamples.png")
