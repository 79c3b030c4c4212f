"""The reproduction's notebooks: their parameter schemas and their expected outputs.

Imported on demand by :mod:`supercav.runner.nbparams` (inside a notebook kernel, to validate the
parameters cell) and by :mod:`supercav.runner.reproduce` (to know what to run, in which order, with
which ``--quick`` overrides, and which files each notebook must write).
"""

from __future__ import annotations

from pathlib import Path

from supercav.runner.nbparams import ParamSpec, one_of, path_exists, register_spec
from supercav.vehicle.params import MAX_DRAWS, MAX_TRIALS
from supercav.runner.reproduce import NotebookSpec, register_notebook

VARIANT_CHOICES = one_of("paper", "consistent")
IMPLEMENTATION_CHOICES = one_of("auto", "literal")


def _variant_list(v):
    if len(set(v)) != len(v) or any(x not in ("paper", "consistent") for x in v):
        return "expected a list of distinct variants from 'paper', 'consistent'"
    return None


def _all_positive(v):
    return None if all(x > 0 for x in v) else "expected positive numbers"


# The defaults, types and help texts are repeated in each notebook's parameters cell (as
# `name: type = default  # help`, for `papermill --help-notebook`);
# tests/test_notebook_parameters.py checks that the cells and these specs agree, and
# `python tools/sync_parameters_cells.py` rewrites the cells from these specs.
# Every size-like parameter has an upper bound (no value may make a run take hours): trial
# and draw counts those of the scenario file (supercav.vehicle.params.MAX_TRIALS, MAX_DRAWS),
# horizons 20 s (N = 2000 at dt = 0.01 s), list lengths a few dozen; on top, supercav.runner.limits
# estimates each run's cost from N and the trial counts and refuses runs of more than 30 min.
SPECS: dict[str, list[ParamSpec]] = {
    "01_model": [
        ParamSpec("vehicle_file", str, "data/vehicles/dzielski_kurdila.toml", path_exists, "vehicle TOML"),
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML (fin LQR)"),
        ParamSpec("variant", str, "paper", VARIANT_CHOICES, "variant highlighted in the text"),
        ParamSpec("trim_alpha", float, 0.0, doc="wanted trim angle of attack (rad)", low=-0.2, high=0.2),
        ParamSpec("trim_q", float, 0.0, doc="wanted trim pitch rate (rad/s)", low=-1.0, high=1.0),
        ParamSpec("dt", float, 0.01, doc="sample time for the discrete zeros (s)", low=1e-4, high=0.5),
        ParamSpec("step_duration", float, 3.0, doc="length of the LQR step response (s)", low=0.1, high=20.0),
    ],
    "02_ilc_channel": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run",
                  items=str, min_len=1),
        ParamSpec("n_trials", int, 200, doc="ILC trials per method", low=1, high=MAX_TRIALS),
        ParamSpec("q_pitch_rate_grid", list, [0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0],
                  _all_positive, "positive fin LQR weights on q for the definiteness map (s^2/rad^2)",
                  items=float, min_len=1, max_len=50),
        ParamSpec("dt_grid", list, [0.005, 0.01, 0.02], _all_positive,
                  "positive sample times for the definiteness map (s)", items=float, low=1e-4,
                  min_len=1, max_len=10),
        ParamSpec("map_horizon", float, 0.0,
                  doc="trial length of the definiteness map in s (0: the scenario's)", low=0.0, high=20.0),
    ],
    "03_gi_solver": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variant", str, "paper", VARIANT_CHOICES, "model variant"),
        ParamSpec("gi_horizon", float, 1.0, doc="trial length of the H used by GI (s)", low=0.05, high=10.0),
        ParamSpec("mu_fractions", list, [0.25, 0.5, 0.9, 0.99, 1.05, 1.5], _all_positive,
                  "GI steps as positive multiples of the bound of eq. (56)", items=float, min_len=1,
                  max_len=20),
        ParamSpec("max_iter", int, 20000, doc="GI iteration limit per run", low=1, high=200_000),
        ParamSpec("n_trials", int, 200, doc="ILC trials for the P0 comparison", low=1, high=MAX_TRIALS),
    ],
    "04_case1": [
        ParamSpec("implementation", str, "auto", IMPLEMENTATION_CHOICES,
                  "adaptive POILC: exact fast path (auto) or the literal dense GI step (literal)"),
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run",
                  items=str, min_len=1),
        ParamSpec("n_trials", int, 200, doc="ILC trials", low=1, high=MAX_TRIALS),
        ParamSpec("horizon", float, 0.0, doc="trial length in s (0: the scenario's)", low=0.0, high=20.0),
        ParamSpec("figure2_trials", list, [0, 1, 2, 5, 20, 200], doc="trials drawn in Figure 2",
                  items=int, low=0, high=MAX_TRIALS, min_len=1, max_len=20),
        ParamSpec("qd_equivalence_factors", list, [2.0, 3.0], _all_positive,
                  "positive factors c in Q_d -> c Q_d", items=float, min_len=1, max_len=10),
    ],
    "05_case2": [
        ParamSpec("implementation", str, "auto", IMPLEMENTATION_CHOICES,
                  "adaptive POILC: exact fast path (auto) or the literal dense GI step (literal)"),
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run",
                  items=str, min_len=1),
        ParamSpec("n_draws", int, 0, doc="random parameter draws (0: the scenario's)", low=0,
                  high=MAX_DRAWS),
        ParamSpec("n_trials_small", int, 0, doc="trials for ||Delta|| up to 0.2 (0: the scenario's)", low=0,
                  high=MAX_TRIALS),
        ParamSpec("n_trials_large", int, 0, doc="trials for ||Delta|| of 1.2 (0: the scenario's)", low=0,
                  high=MAX_TRIALS),
        ParamSpec("figure_draws", int, 8, doc="parameter draws run for Figure 6 and the 0.2-1 figure, per variant "
                  "(the smallest ||Delta|| first; 0: all)", low=0, high=MAX_DRAWS),
        ParamSpec("n_reading_draws", int, 10, doc="draws per reading of '10 % uncertainty' (and per horizon) "
                  "in the ||Delta|| readings table (more for a finer table)", low=2, high=MAX_DRAWS),
        ParamSpec("sweeps_dir", str, "reports/sweeps", path_exists,
                  "committed sweep results of the Proposition 1 search (python -m supercav sweep), read and never run"),
    ],
    "06_scaling": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variant", str, "paper", VARIANT_CHOICES, "model variant"),
        # the batch run's sizes keep 06 to seconds (the literal path is O(N^3) per trial);
        # enlarge them by parameter, or run `python -m supercav bench` for N up to 4000
        ParamSpec("sizes", list, [100, 200, 400, 800], doc="N of the timing sweep",
                  items=int, low=10, high=4000, min_len=1, max_len=10),
        ParamSpec("n_trials", int, 10, doc="ILC trials per timed run", low=1, high=200),
        ParamSpec("repeats", int, 3, doc="repeats of the timing sweep (median)", low=1, high=10),
        ParamSpec("dt_values", list, [0.02, 0.01, 0.005, 0.0025], _all_positive,
                  "positive sample times of the dt study (s)", items=float, low=1e-4, min_len=1,
                  max_len=10),
        ParamSpec("dt_horizon", float, 3.0, doc="horizon of the dt study (s)", low=0.1, high=20.0),
        ParamSpec("dt_n_trials", int, 200, doc="ILC trials of the dt study", low=1, high=MAX_TRIALS),
    ],
    "08_nonlinear": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists,
                  "scenario TOML (its [nonlinear] section: domain, IC error, cavitator limits)"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run",
                  items=str, min_len=1),
        ParamSpec("n_trials", int, 60, doc="ILC trials of the nominal and limits runs (60 keeps the batch run "
                  "within its time budget; 100 or more for a longer study)", low=1, high=1000),
        ParamSpec("n_trials_conditions", int, 50, doc="ILC trials of the noise and IC runs (the floor is the mean "
                  "of the last 10; more for a longer study)", low=1, high=1000),
        ParamSpec("large_amplitude", float, 0.075, doc="the larger command amplitude (rad/s)",
                  low=1e-6, high=1.0),
        ParamSpec("noise_sigmas", list, [0.0001, 0.001, 0.01], doc="noise levels on the measured q (rad/s)",
                  items=float, low=0.0, high=1.0, min_len=1, max_len=10),
        ParamSpec("q_cutoff_hz", float, 5.0, doc="Q-filter cutoff (Hz), below the Nyquist frequency of the "
                  "scenario's dt (checked against the scenario file)", low=1e-3, high=1e4),
        ParamSpec("seeds", list, [1, 2], doc="seeds of the noise and IC draws (add seeds for a larger study)",
                  items=int, low=0,
                  min_len=1, max_len=20),
        ParamSpec("relinearize_every", int, 5, doc="trials between LTV re-linearisations (model b)",
                  low=1, high=1000),
        ParamSpec("norm_optimal_r", float, 0.0001, doc="norm-optimal input-change weight r",
                  low=1e-12, high=1e6),
    ],
    "07_claims": [
        ParamSpec("sweeps_dir", str, "reports/sweeps", path_exists,
                  "committed sweep results read by the claims that report them (C3c, C8)"),
    ],
    "09_sweeps": [
        ParamSpec("sweeps_dir", str, "reports/sweeps", path_exists,
                  "committed sweep results (python -m supercav sweep), read and never run"),
    ],
}

#: timeout_s: about five times each notebook's wall time in a full run on a loaded 2-core
#: machine (five concurrent jobs: 01 12 s, 02 45 s, 03 18 s, 04 29 s, 05 200 s, 06 297 s,
#: 07 2 s; a quiet machine is several times faster), at least two minutes.
NOTEBOOKS = [
    NotebookSpec(
        name="01_model", path=Path("notebooks/01_model.ipynb"), spec_name="01_model",
        quick_parameters={"step_duration": 1.0},
        expected_outputs=("tables/model_poles_zeros.csv", "tables/linearization_errata.csv",
                          "tables/model_lqr_step.csv", "figures/01_pole_zero_map.png",
                          "figures/01_open_loop_steps.png", "figures/01_lqr_reference_steps.png"),
        description="Section 2: model, trim, both linearisations, errata, poles and zeros", timeout_s=120),
    NotebookSpec(
        name="02_ilc_channel", path=Path("notebooks/02_ilc_channel.ipynb"), spec_name="02_ilc_channel",
        quick_parameters={"n_trials": 20, "q_pitch_rate_grid": [0.01, 10.0], "dt_grid": [0.01, 0.02],
                          "map_horizon": 1.0},
        expected_outputs=("tables/ilc_definiteness.csv", "tables/ilc_definiteness.md",
                          "tables/ilc_definiteness_map.csv", "tables/ilc_definiteness_map.md",
                          "tables/ilc_definiteness_horizon.csv", "tables/ilc_definiteness_horizon.md",
                          "tables/ilc_method_comparison.csv", "tables/ilc_method_comparison.md",
                          "tables/ilc_gradient_conditioning.csv", "tables/ilc_gradient_conditioning.md",
                          "tables/design_sensitivity.csv",
                          "figures/02_eigenvalues_HHt.png", "figures/02_definiteness_map.png",
                          "figures/02_methods_paper.png", "figures/02_methods_consistent.png",
                          "figures/02_rayleigh.png"),
        description="Sections 3, 3.1: definiteness of H + H^T, design map, POILC vs peer ILC methods", timeout_s=240),
    NotebookSpec(
        name="03_gi_solver", path=Path("notebooks/03_gi_solver.ipynb"), spec_name="03_gi_solver",
        quick_parameters={"gi_horizon": 0.5, "max_iter": 3000, "n_trials": 20},
        expected_outputs=("tables/gi_mu_sweep.csv", "tables/gi_mu_sweep.md",
                          "tables/gi_exact_comparison.csv", "tables/gi_exact_comparison.md",
                          "tables/gi_p0_effect.csv", "tables/gi_p0_effect.md",
                          "figures/03_gi_residual_vs_mu.png", "figures/03_gi_p0_effect.png"),
        description="Section 3.2: GI solver of A X + X^T B = F, step bound, exact/min-norm solutions, P0", timeout_s=120),
    NotebookSpec(
        name="04_case1", path=Path("notebooks/04_case1.ipynb"), spec_name="04_case1",
        quick_parameters={"n_trials": 20, "horizon": 1.5, "figure2_trials": [0, 1, 2, 20]},
        expected_outputs=("figures/fig1_block_diagram.png", "figures/fig2_tracking_paper.png",
                          "figures/fig2_tracking_consistent.png", "figures/fig3_error_norm.png",
                          "figures/fig4_qd_scaling.png", "figures/fig5_lqr_vs_ilc_paper.png",
                          "figures/fig5_lqr_vs_ilc_consistent.png", "tables/case1_convergence.csv",
                          "tables/case1_error_norms.csv", "tables/case1_qd_w_equivalence.csv",
                          "tables/case1_setup.csv", "tables/case1_baselines.csv",
                          "tables/case1_p_structure.csv", "tables/case1_p_definiteness.csv",
                          "figures/fig5_baselines.png",
                          "figures/case1_p_structure.png",
                          "data/case1_paper.npz", "data/case1_consistent.npz"),
        description="Section 4.1: Figures 1-5, convergence tables, Q_d / w equivalence", timeout_s=180),
    NotebookSpec(
        name="05_case2", path=Path("notebooks/05_case2.ipynb"), spec_name="05_case2",
        quick_parameters={"n_draws": 6, "n_trials_small": 15, "n_trials_large": 5},
        expected_outputs=("figures/case2_delta_histogram.png", "figures/fig6_uncertainty_small.png",
                          "figures/fig7_uncertainty_large.png", "figures/case2_uncertainty_mid.png",
                          "tables/case2_delta_distribution.csv",
                          "tables/case2_convergence.csv", "tables/case2_proposition1_trials.csv",
                          "tables/case2_proposition1_summary.csv",
                          "tables/prop1_exact_expression.csv", "tables/prop1_counterexamples.csv",
                          "tables/prop1_eq60_search.csv", "figures/prop1_counterexamples.png",
                          "tables/prop1_search_summary.csv",
                          "tables/case2_delta_readings.csv", "tables/case2_delta_worst_corner.csv",
                          "tables/case2_delta_horizon.csv", "figures/case2_delta_vs_horizon.png",
                          "tables/prop1_radius.csv", "tables/prop1_radius_summary.csv",
                          "tables/prop1_step_cost.csv", "figures/prop1_radius.png"),
        description="Sections 3.3 and 4.2: uncertainty, Figures 6-7, Proposition 1 check", timeout_s=1000),
    NotebookSpec(
        name="06_scaling", path=Path("notebooks/06_scaling.ipynb"), spec_name="06_scaling",
        quick_parameters={"sizes": [50, 100, 200], "n_trials": 5, "repeats": 1,
                          "dt_values": [0.02, 0.01], "dt_n_trials": 30},
        expected_outputs=("tables/scaling_cost.csv", "tables/scaling_dt_convergence.csv",
                          "figures/06_cost_vs_N.png", "figures/06_convergence_vs_dt.png"),
        timing_outputs=("tables/scaling_cost.csv", "figures/06_cost_vs_N.png", "notebooks/06_scaling.ipynb"),
        description="Cost against N of the literal and fast ILC paths; convergence against dt",
        timeout_s=1500),
    NotebookSpec(
        name="08_nonlinear", path=Path("notebooks/08_nonlinear.ipynb"), spec_name="08_nonlinear",
        quick_parameters={"n_trials": 15, "n_trials_conditions": 10, "seeds": [1],
                          "noise_sigmas": [0.001, 0.01]},
        expected_outputs=("tables/nonlinear_trials.csv", "tables/nonlinear_summary.csv",
                          "tables/nonlinear_validity.csv", "tables/nonlinear_noise_floor.csv",
                          "tables/nonlinear_initial_condition.csv", "tables/nonlinear_input_limits.csv",
                          "tables/nonlinear_fin_lqr.csv",
                          "data/nonlinear_paper.npz", "data/nonlinear_consistent.npz",
                          "figures/08_nominal_consistent.png", "figures/08_noise_floor_consistent.png",
                          "figures/08_initial_condition_consistent.png",
                          "figures/08_input_limits_consistent.png", "figures/08_nominal_paper.png",
                          "figures/08_noise_floor_paper.png", "figures/08_initial_condition_paper.png",
                          "figures/08_input_limits_paper.png"),
        description="Beyond the paper: the ILC on the nonlinear vehicle, noise, IC error, limits, yaw"),
    NotebookSpec(
        name="07_claims", path=Path("notebooks/07_claims.ipynb"), spec_name="07_claims",
        quick_parameters={},
        expected_outputs=("tables/claims.csv", "tables/claims.md", "tables/paper_errata.csv",
                          "summary_sections/07_claims.md"),
        description="Claims table: each claim of the paper, verdict per variant, with numbers", timeout_s=120),
    NotebookSpec(
        name="09_sweeps", path=Path("notebooks/09_sweeps.ipynb"), spec_name="09_sweeps",
        quick_parameters={},
        expected_outputs=("tables/sweeps_status.csv", "tables/sweeps_design_map.csv",
                          "tables/sweeps_case2.csv", "tables/sweeps_prop1.csv", "tables/sweeps_prop1_verdict.csv",
                          "figures/09_design_map_classical.png", "figures/09_design_map_adaptive.png",
                          "figures/09_case2_draws.png", "figures/09_prop1_shift.png",
                          "summary_sections/09_sweeps.md"),
        description="Committed sweeps (read, not run): design map, Case 2 draws, Proposition 1 search",
        timeout_s=300),
]

for _name, _specs in SPECS.items():
    register_spec(_name, _specs)
for _nb in NOTEBOOKS:
    register_notebook(_nb)
