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
# # 06 · Cost as the work grows
#
# The adaptive POILC of Section 3 (eqs. (48)–(54)) does, literally, one GI step
# `P ← P + μ Hᵀ(Q_d − HP − PᵀHᵀ)` per trial: two dense N × N products, O(N³) per trial.
# `supercav.ilc.fast` computes the same iterates in other coordinates:
#
# * **spectral** — with `Q_d = qI`, `P₀ = 0` every iterate is a polynomial in the Gram matrix,
#   `H P_j = (q/2)(I − (I − 2μHHᵀ)ʲ)`: one eigendecomposition of `HHᵀ`, then an O(N) GI step
#   and two O(N²) mat-vecs per trial, and the exact residual of eq. (52) for free;
# * **toeplitz** — for an LTI plant, `P_j = μq Σ_{k<j} (I − 2μHᵀH)ᵏ Hᵀ`, applied by FFT
#   Toeplitz products without forming P or H (O(j N log N) per trial, O(N) memory);
# * classical POILC: `H e` by the FFT Toeplitz product instead of the dense mat-vec.
#
# This notebook times them against N (one quick sweep, N up to 800 by default so that the batch
# run stays short: pass `-y 'sizes: [200, 400, 800, 1600]'` to papermill for more; the full
# benchmark, N up to 4000, is `python -m supercav bench`) and shows how convergence changes when the same 3 s manoeuvre is
# sampled more finely. Timings are not deterministic: `scaling_cost.csv` and the cost figure
# differ from run to run; the dt table is deterministic.

# %% tags=["parameters"]
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML
variant: str = "paper"  # model variant; one of 'paper', 'consistent'
sizes: list[int] = [100, 200, 400, 800]  # N of the timing sweep (python -m supercav bench for larger N); each in [10, 4000], 1 to 10 items
n_trials: int = 10  # ILC trials per timed run; in [1, 200]
repeats: int = 3  # repeats of the timing sweep (median); in [1, 10]
dt_values: list[float] = [0.02, 0.01, 0.005, 0.0025]  # sample times of the dt study (s); each at least 0.0001, 1 to 10 items
dt_horizon: float = 3.0  # horizon of the dt study (s); in [0.1, 20.0]
dt_n_trials: int = 200  # ILC trials of the dt study; in [1, 5000]
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "06_scaling")

# %%
from supercav.report import plots
from supercav.studies import benchmarks
from supercav.report.figures import save_figure
from supercav.report.tables import write_table
from supercav.studies.notebook import notebook_context

ctx = notebook_context(params)  # style, root, output folders, scenario and its vehicle

# %% [markdown]
# ## Cost against N
# The vehicle's ILC channel over the scenario's horizon with `dt = horizon / N`. Each
# implementation runs `n_trials` trials; its set-up (`reset`: the SVD, the eigenvalues, or
# for the literal path the σ_max that sets μ₀) and its trials are timed separately, all
# implementations side by side trial by trial, median of `repeats`. `max_rel_diff` is the
# largest relative difference of any ‖e_j‖ from the literal (dense) run.

# %%
cost = benchmarks.cost_sweep(params.sizes, params.n_trials, params.repeats, ilc=dict(ctx.scenario.ilc))
# CSV only: a Markdown copy would put run-to-run timings into the reports summary
write_table(cost, ctx.out["root"], "scaling_cost", markdown=False)
exponents = (benchmarks.fit_exponents(cost, y="per_trial_seconds")
             .merge(benchmarks.fit_exponents(cost, y="setup_seconds"), on=["method", "implementation"],
                    suffixes=("_per_trial", "_setup"))
             [["method", "implementation", "exponent_per_trial", "exponent_setup"]])
exponents

# %%
fig = plots.cost_figure(cost, exponents, params.n_trials)
save_figure(fig, ctx.out["figures"] / "06_cost_vs_N.png")

# %% [markdown]
# Per trial the literal step grows like N³ (two N × N products); the spectral path does O(N²)
# mat-vecs; the Toeplitz path O(j N log N) (its j Gram products per trial grow with the
# trial index j, so its per-trial mean depends on `n_trials`); classical POILC goes from the
# dense O(N²) mat-vec to O(N log N). The set-ups are all O(N³) (σ_max for μ₀, the
# eigendecomposition of HHᵀ, the eigenvalues of HᵀH) but with very different constants, and
# are paid once: the spectral path wins for many trials or small N, the Toeplitz path for few
# trials at large N, and `implementation="auto"` picks between them by a cost model of N and
# the trial count (`supercav.ilc.fast.path_seconds`). At small N fixed overheads flatten the
# slopes, and the machine's load adds noise; `python -m supercav bench` covers N up to 4000
# (10⁴ and 2000 trials at N = 4000 with `--large`).

# %% [markdown]
# ## Convergence against dt for the same manoeuvre
# Same horizon, finer sampling: N = horizon/dt. The scenario's w, Q_d, P₀ and μ fraction;
# adaptive POILC on its fast path, classical POILC (FFT) for comparison.

# %%
conv = benchmarks.dt_convergence(params.dt_values, params.dt_horizon, params.dt_n_trials,
                                 variant=params.variant, vehicle=ctx.vehicle, scenario=ctx.scenario)
write_table(conv, ctx.out["root"], "scaling_dt_convergence",
            title=f"Convergence against dt over {params.dt_horizon:g} s ({params.dt_n_trials} trials)")
conv

# %%
fig = plots.dt_convergence_figure(conv, params.dt_horizon, params.dt_n_trials)
save_figure(fig, ctx.out["figures"] / "06_convergence_vs_dt.png")

# %% [markdown]
# A finer dt makes the lifted plant larger (N = horizon/dt) and changes its spectrum: the
# Markov parameters scale with dt (see `h_l`), σ_max and with it the GI step bound
# μ₀ = 1/σ_max² change, and the fixed w weighs differently against ‖HPe‖². In the default
# scenario the adaptive method needs a few more trials to reach 1e-2 as dt shrinks but ends
# lower after the same number of trials, while classical POILC stalls (H + Hᵀ is indefinite)
# at every dt. "Trials to 1e-2" is blank when a run never got there.
