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
implementation: str = "auto"  # adaptive POILC: exact fast path ('auto') or the literal dense GI step ('literal'); one of 'auto', 'literal'
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML
variants: list[str] = ["paper", "consistent"]  # model variants to run; non-empty
n_draws: int = 0  # random parameter draws (0: the scenario's); in [0, 1000]
n_trials_small: int = 0  # trials for ||Delta|| up to 0.2 (0: the scenario's); in [0, 5000]
n_trials_large: int = 0  # trials for ||Delta|| of 1.2 (0: the scenario's); in [0, 5000]
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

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
from supercav.scenario import build_vehicle_ilc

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
    rows.append(convergence_summary(res, s.dt, {"variant": v, "case": label, "delta_norm": sigma, "seed_key": seed_key,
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
