"""The reproduction's notebooks: their parameter schemas and their expected outputs.

Imported on demand by :mod:`supercav.nbparams` (inside a notebook kernel, to validate the
parameters cell) and by :mod:`supercav.reproduce` (to know what to run, in which order, with
which ``--quick`` overrides, and which files each notebook must write).
"""

from __future__ import annotations

from pathlib import Path

from .nbparams import ParamSpec, in_range, one_of, path_exists, positive, register_spec
from .reproduce import NotebookSpec, register_notebook

VARIANT_CHOICES = one_of("paper", "consistent")


def _positive_int(v):
    return None if v >= 1 else "expected an integer >= 1"


def _nonneg_int(v):
    return None if v >= 0 else "expected an integer >= 0"


def _variant_list(v):
    if not v or len(set(v)) != len(v) or any(x not in ("paper", "consistent") for x in v):
        return "expected a non-empty list of distinct variants from 'paper', 'consistent'"
    return None


def _nonneg_int_list(v):
    if not v or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v):
        return "expected a non-empty list of integers >= 0"
    return None


def _size_list(v):
    if not v or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 10 for x in v):
        return "expected a non-empty list of integers >= 10"
    return None


IMPLEMENTATION_CHOICES = one_of("auto", "literal")


def _nonempty_positive_list(v):
    if not v or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in v):
        return "expected a non-empty list of positive numbers"
    return None


SPECS: dict[str, list[ParamSpec]] = {
    "01_model": [
        ParamSpec("vehicle_file", str, "data/vehicles/dzielski_kurdila.toml", path_exists, "vehicle TOML"),
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML (fin LQR)"),
        ParamSpec("variant", str, "paper", VARIANT_CHOICES, "variant highlighted in the text"),
        ParamSpec("trim_alpha", float, 0.0, in_range(-0.2, 0.2), "wanted trim angle of attack (rad)"),
        ParamSpec("trim_q", float, 0.0, in_range(-1.0, 1.0), "wanted trim pitch rate (rad/s)"),
        ParamSpec("dt", float, 0.01, in_range(1e-4, 0.5), "sample time for the discrete zeros (s)"),
        ParamSpec("step_duration", float, 3.0, in_range(0.1, 60.0), "length of the LQR step response (s)"),
    ],
    "02_ilc_channel": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run"),
        ParamSpec("n_trials", int, 200, _positive_int, "ILC trials per method"),
        ParamSpec("q_pitch_rate_grid", list, [0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0],
                  _nonempty_positive_list, "fin LQR weights on q for the definiteness map (s^2/rad^2)"),
        ParamSpec("dt_grid", list, [0.005, 0.01, 0.02], _nonempty_positive_list,
                  "sample times for the definiteness map (s)"),
        ParamSpec("map_horizon", float, 0.0, in_range(0.0, 60.0),
                  "trial length of the definiteness map in s (0: the scenario's)"),
    ],
    "03_gi_solver": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variant", str, "paper", VARIANT_CHOICES, "model variant"),
        ParamSpec("gi_horizon", float, 1.0, in_range(0.05, 10.0), "trial length of the H used by GI (s)"),
        ParamSpec("mu_fractions", list, [0.25, 0.5, 0.9, 0.99, 1.05, 1.5], _nonempty_positive_list,
                  "GI steps as multiples of the bound of eq. (56)"),
        ParamSpec("max_iter", int, 20000, _positive_int, "GI iteration limit per run"),
        ParamSpec("n_trials", int, 200, _positive_int, "ILC trials for the P0 comparison"),
    ],
    "04_case1": [
        ParamSpec("implementation", str, "auto", IMPLEMENTATION_CHOICES,
                  "adaptive POILC: exact fast path ('auto') or the literal dense GI step"),
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run"),
        ParamSpec("n_trials", int, 200, _positive_int, "ILC trials"),
        ParamSpec("horizon", float, 0.0, in_range(0.0, 60.0), "trial length in s (0: the scenario's)"),
        ParamSpec("figure2_trials", list, [0, 1, 2, 5, 20, 200], _nonneg_int_list, "trials drawn in Figure 2"),
        ParamSpec("qd_equivalence_factors", list, [2.0, 3.0], _nonempty_positive_list, "c in Q_d -> c Q_d"),
    ],
    "05_case2": [
        ParamSpec("implementation", str, "auto", IMPLEMENTATION_CHOICES,
                  "adaptive POILC: exact fast path ('auto') or the literal dense GI step"),
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run"),
        ParamSpec("n_draws", int, 0, _nonneg_int, "random parameter draws (0: the scenario's)"),
        ParamSpec("n_trials_small", int, 0, _nonneg_int, "trials for ||Delta|| <= 0.2 (0: the scenario's)"),
        ParamSpec("n_trials_large", int, 0, _nonneg_int, "trials for ||Delta|| = 1.2 (0: the scenario's)"),
        ParamSpec("search_draws", int, 4, _positive_int,
                  "random causal Delta per family and ||Delta|| level in the Proposition 1 search"),
    ],
    "06_scaling": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variant", str, "paper", VARIANT_CHOICES, "model variant"),
        ParamSpec("sizes", list, [200, 400, 800, 1600], _size_list, "N of the timing sweep"),
        ParamSpec("n_trials", int, 20, _positive_int, "ILC trials per timed run"),
        ParamSpec("repeats", int, 3, _positive_int, "repeats of the timing sweep (median)"),
        ParamSpec("dt_values", list, [0.02, 0.01, 0.005, 0.0025], _nonempty_positive_list,
                  "sample times of the dt study (s)"),
        ParamSpec("dt_horizon", float, 3.0, in_range(0.1, 60.0), "horizon of the dt study (s)"),
        ParamSpec("dt_n_trials", int, 200, _positive_int, "ILC trials of the dt study"),
    ],
    "07_claims": [],
    "09_sweeps": [
        ParamSpec("sweeps_dir", str, "reports/sweeps", path_exists,
                  "committed sweep results (python -m supercav sweep), read and never run"),
    ],
}

NOTEBOOKS = [
    NotebookSpec(
        name="01_model", path=Path("notebooks/01_model.ipynb"), spec_name="01_model",
        quick_parameters={"step_duration": 1.0},
        expected_outputs=("tables/model_poles_zeros.csv", "tables/linearization_errata.csv",
                          "tables/model_lqr_step.csv", "figures/01_pole_zero_map.png",
                          "figures/01_open_loop_steps.png", "figures/01_lqr_reference_steps.png"),
        description="Section 2: model, trim, both linearisations, errata, poles and zeros"),
    NotebookSpec(
        name="02_ilc_channel", path=Path("notebooks/02_ilc_channel.ipynb"), spec_name="02_ilc_channel",
        quick_parameters={"n_trials": 20, "q_pitch_rate_grid": [0.01, 10.0], "dt_grid": [0.01, 0.02],
                          "map_horizon": 1.0},
        expected_outputs=("tables/ilc_definiteness.csv", "tables/ilc_definiteness.md",
                          "tables/ilc_definiteness_map.csv", "tables/ilc_definiteness_map.md",
                          "tables/ilc_definiteness_horizon.csv", "tables/ilc_definiteness_horizon.md",
                          "tables/ilc_method_comparison.csv", "tables/ilc_method_comparison.md",
                          "tables/design_sensitivity.csv",
                          "figures/02_eigenvalues_HHt.png", "figures/02_definiteness_map.png",
                          "figures/02_methods_paper.png", "figures/02_methods_consistent.png",
                          "figures/02_rayleigh.png"),
        description="Sections 3, 3.1: definiteness of H + H^T, design map, POILC vs peer ILC methods"),
    NotebookSpec(
        name="03_gi_solver", path=Path("notebooks/03_gi_solver.ipynb"), spec_name="03_gi_solver",
        quick_parameters={"gi_horizon": 0.5, "max_iter": 3000, "n_trials": 20},
        expected_outputs=("tables/gi_mu_sweep.csv", "tables/gi_mu_sweep.md",
                          "tables/gi_exact_comparison.csv", "tables/gi_exact_comparison.md",
                          "tables/gi_p0_effect.csv", "tables/gi_p0_effect.md",
                          "figures/03_gi_residual_vs_mu.png", "figures/03_gi_p0_effect.png"),
        description="Section 3.2: GI solver of A X + X^T B = F, step bound, exact/min-norm solutions, P0"),
    NotebookSpec(
        name="04_case1", path=Path("notebooks/04_case1.ipynb"), spec_name="04_case1",
        quick_parameters={"n_trials": 20, "horizon": 1.5, "figure2_trials": [0, 1, 2, 20]},
        expected_outputs=("figures/fig1_block_diagram.png", "figures/fig2_tracking_paper.png",
                          "figures/fig2_tracking_consistent.png", "figures/fig3_error_norm.png",
                          "figures/fig4_qd_scaling.png", "figures/fig5_lqr_vs_ilc_paper.png",
                          "figures/fig5_lqr_vs_ilc_consistent.png", "tables/case1_convergence.csv",
                          "tables/case1_error_norms.csv", "tables/case1_qd_w_equivalence.csv",
                          "tables/case1_setup.csv", "tables/case1_baselines.csv",
                          "tables/case1_p_structure.csv", "figures/fig5_baselines.png",
                          "figures/case1_p_structure.png",
                          "data/case1_paper.npz", "data/case1_consistent.npz"),
        description="Section 4.1: Figures 1-5, convergence tables, Q_d / w equivalence"),
    NotebookSpec(
        name="05_case2", path=Path("notebooks/05_case2.ipynb"), spec_name="05_case2",
        quick_parameters={"n_draws": 6, "n_trials_small": 15, "n_trials_large": 5, "search_draws": 1},
        expected_outputs=("figures/case2_delta_histogram.png", "figures/fig6_uncertainty_small.png",
                          "figures/fig7_uncertainty_large.png", "figures/case2_uncertainty_mid.png",
                          "tables/case2_delta_distribution.csv",
                          "tables/case2_convergence.csv", "tables/case2_proposition1_trials.csv",
                          "tables/case2_proposition1_summary.csv",
                          "tables/prop1_exact_expression.csv", "tables/prop1_counterexamples.csv",
                          "tables/prop1_eq60_search.csv", "figures/prop1_counterexamples.png",
                          "tables/prop1_search_summary.csv",
                          "tables/case2_delta_readings.csv", "tables/case2_delta_worst_corner.csv",
                          "tables/case2_delta_horizon.csv", "figures/case2_delta_vs_horizon.png"),
        description="Sections 3.3 and 4.2: uncertainty, Figures 6-7, Proposition 1 check"),
    NotebookSpec(
        name="06_scaling", path=Path("notebooks/06_scaling.ipynb"), spec_name="06_scaling",
        quick_parameters={"sizes": [50, 100, 200], "n_trials": 5, "repeats": 1,
                          "dt_values": [0.02, 0.01], "dt_n_trials": 30},
        expected_outputs=("tables/scaling_cost.csv", "tables/scaling_dt_convergence.csv",
                          "figures/06_cost_vs_N.png", "figures/06_convergence_vs_dt.png"),
        description="Cost against N of the literal and fast ILC paths; convergence against dt"),
    NotebookSpec(
        name="07_claims", path=Path("notebooks/07_claims.ipynb"), spec_name="07_claims",
        quick_parameters={},
        expected_outputs=("tables/claims.csv", "tables/paper_errata.csv", "summary_sections/07_claims.md"),
        description="Claims table: each claim of the paper, verdict per variant, with numbers"),
    NotebookSpec(
        name="09_sweeps", path=Path("notebooks/09_sweeps.ipynb"), spec_name="09_sweeps",
        quick_parameters={},
        expected_outputs=("tables/sweeps_status.csv", "tables/sweeps_design_map.csv",
                          "tables/sweeps_case2.csv", "tables/sweeps_prop1.csv", "tables/sweeps_prop1_verdict.csv",
                          "figures/09_design_map_classical.png", "figures/09_design_map_adaptive.png",
                          "figures/09_case2_draws.png", "figures/09_prop1_shift.png",
                          "summary_sections/09_sweeps.md"),
        description="Committed sweeps (read, not run): design map, Case 2 draws, Proposition 1 search"),
]

for _name, _specs in SPECS.items():
    register_spec(_name, _specs)
for _nb in NOTEBOOKS:
    register_notebook(_nb)
