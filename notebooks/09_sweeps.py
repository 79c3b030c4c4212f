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
# # 09 · Parameter sweeps: the design map, Case 2 with thousands of draws, the Proposition 1 search
#
# The sweeps are too long for `reproduce`, so this notebook **never runs them**: it reads the
# committed results in `reports/sweeps/NAME/` (written by
# `python -m supercav sweep data/sweeps/NAME.toml`, see the README), says how complete and how
# old they are and whether their inputs are still current, and plots them.
#
# * `design_map`: over the fin LQR weights q_pitch_rate × r_fin and three sample times, both
#   variants — indefiniteness of H + Hᵀ (Section 3), classical POILC's stall (a fixed point,
#   `supercav.ilc.stall`, and the trial it begins), adaptive POILC's final ratio ‖e_n‖/‖e_0‖.
# * `case2_n300`, `case2_n2000`: Case 2 (Section 4.2) with 10 % perturbations of every entry of
#   A, B, C (eq. (57)); a perturbed loop is a causal plant, so Δ = H_true H⁻¹ − I is lower
#   triangular. Per draw ‖Δ‖₂, monotonicity of ‖e_j‖, the final ratio and eq. (60).
# * `prop1_*`: Proposition 1 says ‖e_j‖ decreases for every Δ with ‖Δ‖ < 1. The search tries
#   Δ = c Sᵏ over depth k, sign and level (`prop1_shift`), random causal and LTI Δ, and
#   constructed worst cases (`supercav.studies.uncertainty`). One rise for one causal Δ with ‖Δ‖ < 1 is
#   a counterexample; "no counterexample" is stated with the number tried.
# * `prop1_adversarial`: the causal bracket of the corrected Proposition 1 (claim P1c): the
#   smallest fixed causal Δ found that makes ‖e_j‖ rise, aimed at one trial; read and verified by
#   notebook 05 (only its status is shown here).
# * `verdict_grid`, `verdict_grid_peers`, `verdict_grid_shift`: the claims' verdicts over the choices the
#   paper leaves open (issue 30), below.

# %% tags=["parameters"]
sweeps_dir: str = "reports/sweeps"  # committed sweep results (python -m supercav sweep), read and never run
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "09_sweeps")

# %%
import pandas as pd
from supercav.studies import sweep_report as sr
from supercav.report.figures import save_figure
from supercav.report.tables import to_markdown, write_table
from supercav.studies.notebook import notebook_context

ctx = notebook_context(params)  # style, root, output folders, the sweeps' folder (no scenario)

# %% [markdown]
# ## Which results, how complete, how old
# `current` is true when the sweep file, the scenario and the vehicle file still hash to what
# the sweep ran with (then a rerun would reuse every shard and give the same table). Each
# sweep's finishing time (UTC) says how old it is; no age against the clock is printed, so the
# executed copy stays the same from run to run.

# %%
status = sr.sweep_status(ctx.sweeps, ctx.root)
write_table(status, ctx.out["root"], "sweeps_status", title="Committed sweeps: completeness, last run, inputs current")
for row in status.itertuples():
    # the finishing time, not an age: an age would change the executed copy on every run
    print(f"{row.sweep:13s} {row.done}/{row.tasks} tasks, finished {row.finished_utc}, "
          f"inputs {'current' if row.current else 'CHANGED since'}")
status

# %% [markdown]
# ## Design map

# %%
design = sr.read_results(ctx.sweeps, "design_map")
design_summary = sr.design_map_summary(design)
write_table(design_summary, ctx.out["root"], "sweeps_design_map", title="Design map: indefinite designs, classical stalls, adaptive final ratio")
fig = sr.design_map_figure(design, "classical_final_ratio", "Classical POILC ||e_n|| / ||e_0||")
save_figure(fig, ctx.out["figures"] / "09_design_map_classical.png")
fig = sr.design_map_figure(design, "adaptive_final_ratio", "Adaptive POILC ||e_n|| / ||e_0||")
save_figure(fig, ctx.out["figures"] / "09_design_map_adaptive.png")
design_summary

# %% [markdown]
# ## Case 2 with many causal draws

# %%
case2 = {name: sr.read_results(ctx.sweeps, name) for name in ("case2_n300", "case2_n2000")}
case2_summary = sr.case2_summary(pd.concat([d for d in case2.values() if d is not None]))
write_table(case2_summary, ctx.out["root"], "sweeps_case2", title="Case 2: ||Delta|| under 10 % parameter perturbations, monotonicity, final ratio")
fig = sr.case2_figure(case2)
save_figure(fig, ctx.out["figures"] / "09_case2_draws.png")
case2_summary

# %% [markdown]
# ## Proposition 1: counterexample search

# %%
prop1 = {name: sr.read_results(ctx.sweeps, name) for name in ("prop1_shift", "prop1_random", "prop1_lti", "prop1_worst")}
prop1_summary = sr.prop1_summary(prop1)
write_table(prop1_summary, ctx.out["root"], "sweeps_prop1", title="Proposition 1 search: Deltas tried, counterexamples (causal, ||Delta|| < 1, a rise of ||e_j||), worst ratio")
fig = sr.prop1_shift_figure(prop1["prop1_shift"])
save_figure(fig, ctx.out["figures"] / "09_prop1_shift.png")
prop1_summary

# %% [markdown]
# The verdict follows from the search: one causal Δ with ‖Δ‖ < 1 under which ‖e_j‖ rises
# is enough to fail the claim; otherwise it "holds" for the M Deltas tried, and no more.

# %%
prop1_verdict = sr.prop1_verdict(prop1)
write_table(prop1_verdict, ctx.out["root"], "sweeps_prop1_verdict", title="Proposition 1 (||e_j|| decreases for every causal Delta with ||Delta|| < 1), from the search")
prop1_verdict

# %% [markdown]
# ## Every verdict over its space (issue 30)
# The claims are judged at one point of choices the paper leaves open. `verdict_grid` runs Case 1
# (perfect model, 200 trials) over the gain penalty w of eq. (43) (2.5e-12 to 2.5e-5, two points a
# decade), the GI step's fraction of bound (56), P₀ ∈ {0, I}, three horizons and both variants, at full
# precision in the task (`supercav.studies.verdict_grid`); `verdict_grid_peers` the conventional methods
# of claim C11 at several tunings; `verdict_grid_shift` Δ = c Sᵏ over w (claims C9, C9b, P1c). Per
# method, variant and horizon: the w where a run reaches 1e-3 of ‖e_0‖, ends below 1e-2, stalls (a
# fixed point, `supercav.ilc.stall`), rises, has ‖e_2‖ < ‖e_0‖ (C6) and keeps C5's order over Q_d.

# %%
grid = sr.read_results(ctx.sweeps, "verdict_grid")
grid_summary = sr.verdict_grid_summary(grid)
write_table(grid_summary, ctx.out["root"], "sweeps_verdict_grid", title="Case 1 over w, mu/bound, P_0, horizon: where each fact holds over w")
fig = sr.verdict_grid_figure(grid)
save_figure(fig, ctx.out["figures"] / "09_verdict_grid_trials.png")
grid_summary

# %%
peers = sr.verdict_grid_peers_summary(sr.read_results(ctx.sweeps, "verdict_grid_peers"))
write_table(peers, ctx.out["root"], "sweeps_verdict_grid_peers", title="Claim C11's conventional methods: trials to 1e-3 of ||e_0|| per horizon (empty: never in 200 trials)")
peers

# %%
shift = sr.verdict_grid_shift_summary(sr.read_results(ctx.sweeps, "verdict_grid_shift"))
write_table(shift, ctx.out["root"], "sweeps_verdict_grid_shift", title="Delta = c S^k over w: rises (C9), eq. (60) violated (C9b), rises with ||Delta|| <= r_cert(t) (P1c)")
shift

# %%
lines = ["Sweeps (`reports/sweeps/`, run with `python -m supercav sweep`; read, not run, here):", "",
         to_markdown(status, digits=4), "", "**Proposition 1 from the search**", "", to_markdown(prop1_verdict, digits=4), "",
         "**Proposition 1 search by family**", "", to_markdown(prop1_summary, digits=4), "",
         "**Case 2 draws**", "", to_markdown(case2_summary, digits=4), "",
         "**Case 1 over w, mu/bound, P_0, horizon (verdict_grid)**", "", to_markdown(grid_summary, digits=4), "",
         "**Claim C11's peers (verdict_grid_peers)**", "", to_markdown(peers, digits=4), "",
         "**Delta = c S^k over w (verdict_grid_shift)**", "", to_markdown(shift, digits=4)]
(ctx.out["summary_sections"] / "09_sweeps.md").write_text("\n".join(lines), encoding="utf-8")
