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
# # 11 · Other plants judged fairly
#
# Notebook 10 measured every method against ||e_0||. On a plant with a discrete zero outside the
# unit circle part of the reference cannot be learnt by any input, so this notebook measures
# against what can be learnt (`supercav/ilc/learnable.py`): e* = (I − U U^T)(r − d), U the left
# singular vectors of H with σ > N·eps·σ_max (the stated rank tolerance), and reports
# ||e_j − e*|| / ||e_0 − e*||. σ_min below the double-precision floor is computed in extended
# precision (mpmath, block inverse iteration on H^{-T} H^{-1}). Then: peers tuned by a stated rule
# (`supercav/studies/tuning.py`), a family of non-minimum-phase plants each built by a formula
# (`supercav/studies/nmp_family.py`), and every method's speed against its robustness to a
# multiplicative model error I + Δ (`supercav/studies/speed_robustness.py`). The family and the
# speed-robustness grid are committed sweeps (`data/sweeps/nmp_family.toml`,
# `data/sweeps/speed_robustness.toml`, run with `python -m supercav sweep FILE --workers 2`), read here.

# %% tags=["parameters"]
scenario_file: str = "data/scenarios/default.toml"  # scenario TOML (the vehicle's ILC channel, both variants)
plant_files: list[str] = ["data/plants/freeman2005_nmp_facility.toml", "data/plants/longman2000_robot_joint.toml", "data/plants/owens_chu2010_discrete_nmp.toml", "data/plants/moore2006_tutorial.toml"]  # plant TOML files (the double-mass reference always runs); 1 to 10 items
sweeps_dir: str = "reports/sweeps"  # committed sweeps nmp_family and speed_robustness (read, never run)
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "11_fair_comparison")

# %%
from supercav.ilc.plants import load_plant
from supercav.report import plots
from supercav.report.figures import save_figure
from supercav.report.tables import to_markdown, write_table
from supercav.studies import fair_comparison as fc
from supercav.studies import other_plants as op
from supercav.studies.notebook import notebook_context
from supercav.studies.sweep_report import read_results

ctx = notebook_context(params)  # style, root, output folders, scenario, vehicle, sweeps
setups = ([op.reference_setup()] + [op.plant_setup(load_plant(ctx.root / f)) for f in params.plant_files]
          + [fc.vehicle_setup(ctx.vehicle, v, ctx.scenario) for v in ("paper", "consistent")])
[s.key for s in setups]

# %% [markdown]
# ## The learnable part of each reference
# Per plant and reference (its own, and the reachable r = d + H u* for a smooth u*): σ_min/σ_max
# (the true value: extended precision where double precision is at its floor), ||e*|| and the
# learnable fraction ||e_0 − e*|| / ||e_0||, at the stated tolerance N·eps and at 1e−3. H, r, d are
# exported to `data/plants/<plant>.npz` so that the split can be rechecked.

# %%
learnable = fc.learnable_rows(setups)
write_table(learnable, ctx.out["root"], "learnable_part", csv_digits=8,
            title="The learnable part of each reference: sigma_min / sigma_max (true value) and e* = (I - U U^T)(r - d)")
for s in setups:
    fc.export_plant(s, ctx.out["data"] / "plants")
learnable

# %% [markdown]
# ## Speed against robustness, every method over its tuning family
# From the committed sweep `speed_robustness`: trials to 1e−3 of the learnable part; the one-step
# radius (||e_j|| − ||v_j||)/||g_j|| of a multiplicative error I + Δ at the first update
# (`radius_trial_1`) and its minimum before the run reaches the target (`radius_min`); the certified
# radius of the corrected Proposition 1 at trial 1 where a method has one (adaptive POILC, P_0 = 0).
# Pareto-optimal: no other (method, tuning) of the plant is both faster and more robust.

# %%
front = fc.front_table(read_results(ctx.sweeps, "speed_robustness"), learnable)
write_table(front, ctx.out["root"], "speed_robustness", csv_digits=8,
            title="Speed against robustness: every method over its tuning family (200 trials, perfect model)")
for plant in dict.fromkeys(front["plant"]):
    fig = plots.speed_robustness_front(front[(front["plant"] == plant) & front["applicable"]],
                                       f"{plant}: trials to 1e-3 of the learnable part against radius_min",
                                       speed="trials_to_1e-3")
    save_figure(fig, ctx.out["figures"] / f"11_front_{plant}.png")
headline = front[front["pareto"] | front["pareto_without_inverse"]][
    ["plant", "method", "tuning", "trials_to_1e-3", "radius_trial_1", "radius_min", "pareto", "pareto_without_inverse"]]
write_table(headline, ctx.out["root"], "speed_robustness_front", csv_digits=8,
            title="The Pareto-optimal (method, tuning) per plant")
headline

# %% [markdown]
# ## Peers tuned by a stated rule
# P-type and Q-filtered P-type: γ = k/G(1) and the Q cutoff by the band rule
# |Q(e^{jω})(1 − γ G(e^{jω}) e^{jωl})| ≤ 0.98 (and the finite trial's iteration spectral radius
# below 1); gradient β = 1/||H||², norm-optimal r = 0.01 ||H||², POILC w = 1e−6 ||H e_0||².
# "Diverges" only when no member of the stated family converges.

# %%
tuned = fc.tuned_table(front)
write_table(tuned, ctx.out["root"], "tuned_peers", csv_digits=8,
            title="Peers tuned by a stated rule (the rule's member of each family; trials to 1e-3 of the learnable part)")
tuned

# %% [markdown]
# ## A family of non-minimum-phase plants
# Continuous (1 − s/z)/(s/ω_b + 1)^{n+1}, n = 1 and 3, z/ω_b from 0.1 to 10, ZOH at 0.01 s; discrete
# (z − ρ)/(z − 0.8)² with ρ from 1.01 to 4; N = 40, 80, 160 (the committed sweep `nmp_family`).

# %%
family = read_results(ctx.sweeps, "nmp_family")
family = fc.rounding_bounds(family.drop(columns=[c for c in ("key", "task", "variant", "condition", "replicate",
                                                              "seed") if c in family.columns]))
write_table(family, ctx.out["root"], "nmp_family", csv_digits=8,
            title="The non-minimum-phase family: sigma ratio, learnable fraction, trials to 1e-3 of the learnable part")
summary = fc.family_summary(family, tuned, front)
write_table(summary, ctx.out["root"], "nmp_family_summary", title="The family's statements, counted over its members")
own = family[family["reference"] == "sin^2"]
for name, value, label, logy in (("sigma", "log10_sigma_ratio", "log10 sigma_min / sigma_max (true value)", False),
                                 ("learnable", "unlearnable_norm", "||e*|| (sin^2 reference)", True),
                                 ("trials", "trials_to_0.001_learnable", "trials to 1e-3 of the learnable part", True)):
    fig = plots.family_figure(own, value, label, f"Non-minimum-phase family: {label} against the zero's position",
                              logy=logy, by_method=name == "trials")
    save_figure(fig, ctx.out["figures"] / f"11_family_{name}.png")
summary

# %%
section = ctx.out["summary_sections"] / "11_fair_comparison.md"
section.write_text("**Other plants judged fairly (notebook 11)**\n\n" + to_markdown(headline) + "\n\n"
                   + to_markdown(summary), encoding="utf-8")
