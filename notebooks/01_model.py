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
# # 01 · The supercavitating vehicle model (paper Section 2 and 2.1)
#
# This notebook follows the paper's Section 2: the two-state (angle of attack α, pitch rate q)
# longitudinal model with two inputs, the cavitator deflection δ_c and the fin deflection δ_f,
# eqs. (5)–(8) and (19)–(22); its trim (α̇ = q̇ = 0); and its linearisation, eqs. (24)–(28).
#
# Two linear models are built side by side:
#
# * **paper** — eqs. (27)–(28) exactly as printed (X_fin read as the positive distance the text
#   defines);
# * **consistent** — the Jacobian of the nonlinear model itself (analytic, checked against
#   complex-step and central differences in `tests/test_model.py`).
#
# Conventions (see `supercav/vehicle/model.py`): body axes x forward, z down, q positive nose-up;
# `fin_position` is a *signed* body coordinate, negative aft of the centre of gravity.
# All logic is in `supercav/`; this notebook only calls it, shows, and saves.

# %% tags=["parameters"]
vehicle_file: str = "data/vehicles/dzielski_kurdila.toml"  # vehicle TOML
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML (fin LQR)
variant: str = "paper"  # variant highlighted in the text; one of 'paper', 'consistent'
trim_alpha: float = 0.0  # wanted trim angle of attack (rad); in [-0.2, 0.2]
trim_q: float = 0.0  # wanted trim pitch rate (rad/s); in [-1.0, 1.0]
dt: float = 0.01  # sample time for the discrete zeros (s); in [0.0001, 0.5]
step_duration: float = 3.0  # length of the LQR step response (s); in [0.1, 20.0]
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "01_model")

# %%
import numpy as np
import pandas as pd
from supercav.vehicle import model as M
from supercav.report import plots
from supercav.report.figures import save_figure
from supercav.report.tables import write_table
from supercav.studies.notebook import notebook_context
from supercav.vehicle.scenario import build_vehicle_ilc, reference_step_response

ctx = notebook_context(params)  # style, root, output folders, the vehicle file and the scenario

# %% [markdown]
# ## Vehicle parameters and their sources
# Every value in the parameter file carries a unit and a source; derived values are recomputed
# by `supercav.vehicle.geometry` in the tests.

# %%
from supercav.vehicle.params import VEHICLE_FIELDS
pd.DataFrame([{"key": f.name, "value": getattr(ctx.vehicle, f.name), "unit": f.unit,
               "meaning": f.doc, "source": ctx.vehicle.sources[f.name]} for f in VEHICLE_FIELDS])

# %% [markdown]
# ## Forces and moments (eqs. (7), (8), (17), (19))
# Each contribution can be inspected on its own. At a small state and deflection:

# %%
x_probe, u_probe = (0.01, 0.05), (0.005, 0.005)
pd.Series(M.forces_and_moments(ctx.vehicle, x_probe, u_probe), name="N or N m at alpha=0.01, q=0.05, dc=df=0.005")

# %% [markdown]
# ## Trim (α̇ = q̇ = 0)
# The trim solver fixes the wanted state (α, q) and solves for the deflections (δ_c, δ_f);
# its residual (infinity norm of the state derivative) is reported.

# %%
tp = M.trim(ctx.vehicle, alpha=params.trim_alpha, q=params.trim_q)
pd.Series(tp.as_dict(), name="trim")

# %% [markdown]
# ## The two linearisations
# Matrices in SI units: rows (α̇, q̇), columns (α, q) for A and (δ_c, δ_f) for B.

# %%
lins = {v: M.linearize(ctx.vehicle, v, tp) for v in M.VARIANTS}
for v, lin in lins.items():
    print(f"--- {v}")
    print("A =\n", np.array2string(lin.A, precision=6))
    print("B =\n", np.array2string(lin.B, precision=6))

# %% [markdown]
# ## Errata of the printed linearisation
# Each row is one place where the printed equations disagree with the derivation from the
# printed nonlinear model, with its numerical effect on A and B (one fix at a time) and the
# resulting poles and fin→q zero. The row ALL applies every fix and must equal the Jacobian.

# %%
errata = M.errata_table(ctx.vehicle, tp)
write_table(errata, ctx.out["root"], "linearization_errata", title="Errata of the printed linearisation (eqs. (27)-(28))")
errata[["id", "where", "status", "effect_on_A_B", "poles_with_fix", "fin_to_q_zero_with_fix"]]

# %% [markdown]
# ## Poles, zeros and the non-minimum-phase verdict
# Continuous poles and zeros of each input channel to q, and their ZOH-discrete counterparts
# at the chosen sample time. For a two-state model with C = [0 1] the zero is
# s = a11 − a21 b1 / b2 (tested against python-control in the test suite).

# %%
pz_table = M.poles_zeros_table(ctx.vehicle, tp, dt=params.dt)
write_table(pz_table, ctx.out["root"], "model_poles_zeros", title="Poles and zeros per variant and channel")
pz_table

# %%
pz = {}
for v, lin in lins.items():
    for ch in M.CHANNELS:
        pz[(v, ch)] = M.channel_poles_zeros(lin.system(), ch)
fig = plots.pole_zero_map(pz)
save_figure(fig, ctx.out["figures"] / "01_pole_zero_map.png")

# %% [markdown]
# ## Step responses
# Open loop, the printed model is unstable (a real pole near +10.6 1/s), so its step responses
# diverge; the first fraction of a second is shown. The fin LQR loop of the scenario
# (δ_f = −K x + N_r r, trial 0 of the ILC) is stable for both variants; an initial move of q
# against a step of the command is the inverse response of a non-minimum-phase zero.

# %%
t_short = np.linspace(0.0, 0.4, 401)
curves = []
for v, lin in lins.items():
    for ch, ls in (("fin", "-"), ("cavitator", "--")):
        curves.append({"t": t_short, "y": M.channel_step_response(lin, ch, t_short), "variant": v,
                       "ls": ls, "label": f"{v}: unit step on {ch}"})
fig = plots.step_responses(curves, "Open-loop pitch-rate response to a 1 rad step")
save_figure(fig, ctx.out["figures"] / "01_open_loop_steps.png")

# %%
steps, rows = [], []
for v in M.VARIANTS:
    setup = build_vehicle_ilc(ctx.vehicle, v, ctx.scenario, dt=params.dt, horizon=params.step_duration)
    sr = reference_step_response(setup)
    steps.append({"t": sr["t"], "y": sr["q"], "variant": v, "label": f"{v}: fin LQR loop, unit command step"})
    rows.append({"variant": v, "undershoot_rad_s": sr["undershoot"], "final_value": sr["final"],
                 "inverse_response": sr["undershoot"] > 1e-6})
fig = plots.step_responses(steps, "Fin LQR loop: pitch rate for a unit step of the command")
save_figure(fig, ctx.out["figures"] / "01_lqr_reference_steps.png")
step_table = pd.DataFrame(rows)
write_table(step_table, ctx.out["root"], "model_lqr_step", title="Fin LQR loop: inverse response to a command step")
step_table

# %% [markdown]
# ## What this shows
# * The printed model (paper variant) is open-loop unstable and its fin→q channel has a
#   right-half-plane zero: non-minimum phase, as the paper says.
# * The consistent Jacobian is open-loop stable (a lightly damped pitch mode) and both of its
#   channels are minimum phase: the paper's non-minimum-phase claim rests on the errata
#   E5 (missing fin moment in A21) and E7 (the sign of X_fin in B22).
# * With the signed reading of X_fin the printed model's fin zero also moves to the left
#   half-plane (errata row E7).
