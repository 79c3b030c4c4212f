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
# # 08 · The ILC on the nonlinear vehicle (beyond the paper)
#
# Every other notebook runs the trials on the lifted linear model. Here the true plant is the
# **nonlinear** model of Section 2 (`supercav.vehicle.model.state_derivative`) in a sampled-data loop
# (`supercav/vehicle/nonlinear.py`): inputs held over each sample interval (ZOH) and integrated by a
# fixed-step RK4 (checked against `solve_ivp` at rtol 1e-10 in `tests/test_nonlinear.py`); the
# fin LQR acts on the sampled deviation from trim, δ_f(k) = δ_f,trim − K (x(k) − x_trim) + N_r r(k);
# the cavitator gets δ_c,trim + u_j(k). K, N_r and the command are each variant's linear scenario.
#
# The update uses (a) the lifted LTI model at trim (`lti`), (b) an LTV lifted model re-linearised
# along the previous trial every `relinearize_every` trials (`ltv`), or (c) no model: a
# gradient ILC that measures Hᵀe with one extra, time-reversed experiment per trial (`none`;
# its probes, and the experiments that estimate its step, are counted on every x-axis).
# Conditions, each seeded: nominal at two amplitudes, measurement noise with and without a
# zero-phase Q-filter, initial-condition error, and cavitator limits (the Conclusion's list).
#
# The `paper` variant's eqs. (27)–(28) are not the Jacobian of this plant; its runs here are a
# model-mismatch study — and its fin LQR, designed on the printed model, does not stabilise
# the nonlinear vehicle at all (trial 0 leaves the domain, see below).

# %% tags=["parameters"]
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML (its [nonlinear] domain, IC error and limits)
variants: list[str] = ["paper", "consistent"]  # model variants to run; 1 to 2 items; each one of 'paper', 'consistent'
n_trials: int = 60  # ILC trials of the nominal and limits runs (100 for a longer study); in [1, 1000]
n_trials_conditions: int = 50  # ILC trials of the noise and IC runs; in [1, 1000]
large_amplitude: float = 0.075  # the larger command amplitude (rad/s); in [1e-06, 1.0]
noise_sigmas: list[float] = [0.0001, 0.001, 0.01]  # noise levels on the measured q (rad/s); each in [0.0, 1.0], 1 to 10 items
q_cutoff_hz: float = 5.0  # Q-filter cutoff (Hz), below the scenario's Nyquist frequency; in [0.001, 10000.0]
seeds: list[int] = [1, 2]  # seeds of the noise and IC draws; each at least 0, 1 to 20 items
relinearize_every: int = 5  # trials between LTV re-linearisations (model b); in [1, 1000]
norm_optimal_r: float = 0.0001  # norm-optimal input-change weight r; in [1e-12, 1000000.0]
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "08_nonlinear")

# %%
import numpy as np
import pandas as pd
from supercav.report.figures import save_figure
from supercav.vehicle.nonlinear import InputLimits
from supercav.studies.nonlinear_vehicle import (NONLINEAR_ROUNDING, NPZ_DIGITS, RunSpec, check_study_parameters,
                                               fin_lqr_rows, floor_summary, long_rows, nominal_npz_arrays,
                                               run_specs, setups_at, true_floors, validity_row, yaw_check_text)
from supercav.report import plots_nonlinear as plots
from supercav.report.tables import write_npz, write_table
from supercav.studies.notebook import notebook_context

ctx = notebook_context(params)  # style, root, output folders, scenario and its vehicle
NL = ctx.scenario.nonlinear
check_study_parameters(noise_sigmas=params.noise_sigmas, q_cutoff_hz=params.q_cutoff_hz,
                       dt=ctx.scenario.sampling["dt"], relinearize_every=params.relinearize_every, limits=NL)
A0, DT = ctx.scenario.command["amplitude"], ctx.scenario.sampling["dt"]
amplitudes = [A0, params.large_amplitude]
setups = {a: setups_at(ctx.vehicle, ctx.scenario, params.variants, a) for a in amplitudes}
N = setups[A0][params.variants[0]].problem.N
common = dict(r_weight=params.norm_optimal_r, q_cutoff_hz=params.q_cutoff_hz,
              relinearize_every=params.relinearize_every, alpha_bound=NL["alpha_bound"])
MODELS_OF = [("proposed", "lti"), ("proposed", "ltv"), ("norm-optimal", "lti"),
             ("norm-optimal", "ltv"), ("model-free gradient", "none")]

# %% [markdown]
# ## Nominal: two command amplitudes, three models
# The default amplitude is the scenario's; the larger one (`large_amplitude`) is chosen so that
# the learnt manoeuvre stays inside the scenario's small-angle bound (`[validity]`) while the
# nonlinearity is no longer negligible; the table below gives the peaks, the change of the
# cavitator normal-force slope 3 k₂ α_c² / |k₃ − k₁|, and the gap between the nonlinear error
# and the lifted prediction for the same input. The proposed method's gain penalty w is
# scaled with the amplitude squared (POILC's gain is invariant under e → c e, w → c² w).

# %%
runs_nominal = []
for key, a in enumerate(amplitudes):
    specs = [RunSpec(v, m, mod, "nominal", a, params.seeds[0]) for v in params.variants for m, mod in MODELS_OF]
    runs_nominal += run_specs(specs, setups[a], ctx.scenario.ilc, params.n_trials, w_scale=(a / A0) ** 2,
                              key_base=key, **common)
validity = pd.DataFrame([validity_row(setups[s.level][s.variant], r, ctx.scenario.validity["small_angle_bound"])
                         for s, r, _ in runs_nominal
                         if s.method == "proposed" and s.model == "lti" and r.diverged_at is None])
write_table(validity, ctx.out["root"], "nonlinear_validity",
            title="Nonlinear vehicle: how far the learnt manoeuvre goes into the nonlinearity")
for v in params.variants:
    save_figure(plots.nominal_figure(runs_nominal, amplitudes, v, DT, NL["alpha_bound"], rounding=NONLINEAR_ROUNDING),
                ctx.out["figures"] / f"08_nominal_{v}.png")
validity

# %%
for s, r, _ in runs_nominal:
    if r.diverged_at is not None and s.method == "proposed" and s.model == "lti":
        print(f"{s.variant} at {s.level:g} rad/s: trial {r.diverged_at} left the domain")

# %% [markdown]
# ### Does the fin LQR stabilise the nonlinear vehicle? (row B0)
# The fin gain K of each variant is designed on that variant's linearisation; the nonlinear
# vehicle's own linearisation at trim is the Jacobian (the `consistent` variant). Closing K on
# the ZOH Jacobian gives the pole moduli below; a modulus above 1 is a growing mode
# (rate ln|z| / dt), and trial 0 (the LQR alone) leaves the domain at the time shown.

# %%
fin_lqr = fin_lqr_rows(setups[A0], NL["alpha_bound"])
write_table(fin_lqr, ctx.out["root"], "nonlinear_fin_lqr",
            title="Fin LQR of each variant on the true Jacobian (the nonlinear vehicle at trim)")
fin_lqr

# %% [markdown]
# ## Measurement noise on q, with and without a zero-phase Q-filter
# Gaussian noise, a fresh draw every experiment, at each `noise_sigmas` level and seed. The
# Q-filter is a Butterworth low-pass applied forward and backward (`scipy.signal.sosfiltfilt`)
# to the updated input, cutoff `q_cutoff_hz`. The measured floor (mean ||e_j|| over the last 10
# trials) is at least about σ√N by construction (it contains the noise of that experiment), so
# the claims use the **true** floor: each of the last 10 trials' learnt input replayed on the
# noise-free loop (`nonlinear_study.true_floors`), against σ√N and the noise-free run.

# %%
noise_specs = [RunSpec(v, m, mod, cond, s, seed, noise_sigma=s, q_filter=(cond == "noise_qfilter"))
               for v in params.variants for cond in ("noise", "noise_qfilter") for s in params.noise_sigmas
               for seed in params.seeds
               for m, mod in (("proposed", "lti"), ("norm-optimal", "lti"), ("model-free gradient", "none"))]
ic_specs = [RunSpec(v, m, mod, "initial_condition", 1.0, seed, x0_sigma=(NL["sigma_alpha"], NL["sigma_q"]))
            for v in params.variants for seed in params.seeds
            for m, mod in (("proposed", "lti"), ("norm-optimal", "lti"), ("model-free gradient", "none"))]
runs_cond = run_specs(noise_specs + ic_specs, setups[A0], ctx.scenario.ilc, params.n_trials_conditions,
                      key_base=10, **common)
true_cond = true_floors(runs_cond, setups[A0])  # the learnt inputs on the noise-free loop
summary_cond = floor_summary(runs_cond, N, true=true_cond)
cols = ["variant", "method", "condition", "level", "floor", "noise_floor", "trial_reaching_floor", "experiments"]
noise_table = (summary_cond[summary_cond["condition"].isin(["noise", "noise_qfilter"])]
               .groupby(["variant", "method", "condition", "level"], as_index=False)
               .agg(floor=("floor", "mean"), floor_max=("floor", "max"), true_floor=("true_floor", "mean"),
                    noise_floor=("noise_floor", "first"),
                    trial_reaching_floor=("trial_reaching_floor", "max"), diverged=("diverged_at", "max"),
                    experiments=("experiments", "max")))
write_table(noise_table, ctx.out["root"], "nonlinear_noise_floor",
            title="Error floor under measurement noise (mean and max over seeds), with sigma sqrt(N)")
for v in params.variants:
    save_figure(plots.noise_floor_figure(summary_cond, v, N), ctx.out["figures"] / f"08_noise_floor_{v}.png")
noise_table

# %% [markdown]
# ## Initial-condition error
# x₀ = x_trim + (σ_α n₁, σ_q n₂) drawn every trial (σ from the scenario's `[nonlinear]`). The
# ILC cannot learn a random initial state; the question is the floor and whether the error
# stays bounded.

# %%
ic_table = summary_cond[summary_cond["condition"] == "initial_condition"][
    ["variant", "method", "seed", "e_0", "floor", "e_final", "trial_reaching_floor", "diverged_at", "experiments"]]
write_table(ic_table, ctx.out["root"], "nonlinear_initial_condition",
            title=f"Initial-condition error (sigma_alpha = {NL['sigma_alpha']:g} rad, sigma_q = {NL['sigma_q']:g} rad/s)")
for v in params.variants:
    save_figure(plots.initial_condition_figure(runs_cond, v, DT, NL["alpha_bound"]),
                ctx.out["figures"] / f"08_initial_condition_{v}.png")
ic_table

# %% [markdown]
# ## Cavitator limits
# Deflection and rate limits from the scenario's `[nonlinear]` section, applied in the plant as
# saturation (rate first, then magnitude), at the larger amplitude, where the unconstrained
# learnt input exceeds them. The constrained norm-optimal ILC solves its update as a QP with
# both limits as constraints (OSQP: the box on δ_c and |δ_c(k) − δ_c(k−1)| ≤ rate·dt), so the
# input it asks for is one the plant applies. The unconstrained methods run on the saturating
# plant twice: as they are (the requested input winds up beyond the box) and with their input
# clipped to the box each trial (`ilc.ClippedILC`; the rate still saturates in the plant).

# %%
limits = InputLimits(delta_c_max=NL["delta_c_max"], rate_max=NL["delta_c_rate_max"])
lim_specs = [RunSpec(v, m, "lti", "input_limits", NL["delta_c_max"], params.seeds[0])
             for v in params.variants for m in ("proposed", "norm-optimal", "proposed (clipped)",
                                                "norm-optimal (clipped)", "constrained norm-optimal (box + rate, QP)")]
runs_lim = run_specs(lim_specs, setups[params.large_amplitude], ctx.scenario.ilc, params.n_trials,
                     w_scale=(params.large_amplitude / A0) ** 2, limits=limits, key_base=20, **common)
summary_lim = floor_summary(runs_lim, N)
write_table(summary_lim[["variant", "method", "e_0", "e_final", "u_peak_rad", "saturated_fraction",
                         "diverged_at", "experiments"]],
            ctx.out["root"], "nonlinear_input_limits",
            title=f"Cavitator limits |delta_c| <= {limits.delta_c_max:g} rad, rate <= {limits.rate_max:g} rad/s")
for v in params.variants:
    save_figure(plots.limits_figure(runs_lim, setups[params.large_amplitude][v], limits, v),
                ctx.out["figures"] / f"08_input_limits_{v}.png")
summary_lim

# %% [markdown]
# ## Yaw channel
# With gravity neglected and an axisymmetric body, a roll of 90° about the body x axis maps the
# yaw plane onto the pitch plane: a motion (v, r) is the pitch motion (w, q) = (v, −r), so
# β = α, r = −q, and a deflection about z is minus one about y. The yaw model is therefore
# f_yaw(x, u) = S f_pitch(S x, −u) with S = diag(1, −1). On the ILC channel both the input
# (cavitator yaw deflection) and the output (yaw rate) change sign, so the yaw lifted H equals
# the pitch one, and the rudder LQR gain is −K S: everything learnt in the pitch channel carries
# over with the sign map, and no separate study is needed. The check below builds the yaw H
# independently (complex-step Jacobian of the mapped model, its own `dlqr`); the test
# `tests/test_nonlinear.py::test_yaw_lifted_plant_is_pitch_up_to_sign_map` asserts it.

# %%
if "consistent" in params.variants:
    print(yaw_check_text(setups[A0]["consistent"]))  # the difference as the bound it is checked against

# %% [markdown]
# ## Tables and data
# `nonlinear_trials.csv`: one row per (variant, method, model, condition, level, seed, trial).
# `data/nonlinear_<variant>.npz`: the last trial of the nominal run of the proposed method
# (model `lti`, default amplitude), each array to the significant digits of its largest entry that
# its key `significant_digits` states; ||r − q|| over the learnable samples equals that trial's
# `error_norm` to the digits the table keeps (those above the rounding level `NONLINEAR_ROUNDING`
# ||e_0||; checked here and in the tests).

# %%
all_runs = runs_nominal + runs_cond + runs_lim
trials = long_rows(all_runs)
write_table(trials, ctx.out["root"], "nonlinear_trials", markdown=False)
n_before = len(runs_nominal)
summary = floor_summary(all_runs, N, true={n_before + i: v for i, v in true_cond.items()})
write_table(summary, ctx.out["root"], "nonlinear_summary", markdown=False)
for s, r, _ in runs_nominal:
    if s.method == "proposed" and s.model == "lti" and s.level == A0:
        setup = setups[A0][s.variant]
        arrays = nominal_npz_arrays(setup, r, ctx.scenario.meta["vehicle_file"])
        write_npz(ctx.out["data"] / f"nonlinear_{s.variant}.npz", significant_digits=NPZ_DIGITS, **arrays)
        l = int(arrays["l"])
        e = arrays["r_full"][l:l + N] - arrays["q"][l:l + N]
        row = trials[(trials.variant == s.variant) & (trials.method == "proposed") & (trials.model == "lti")
                     & (trials.condition == "nominal") & (trials.level == A0)].iloc[-1]
        # the table keeps the digits above the rounding level: within 5 x that level of the npz's norm
        assert abs(np.linalg.norm(e[np.isfinite(e)]) - row["error_norm"]) <= 5 * NONLINEAR_ROUNDING * r.error_norms[0]
# no wall-clock print: the executed copy must be the same on every run (reproduce reports the time)
print(f"notebook 08: {len(all_runs)} runs, {len(trials)} table rows")
