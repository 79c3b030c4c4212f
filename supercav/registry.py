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
    "04_case1": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run"),
        ParamSpec("n_trials", int, 200, _positive_int, "ILC trials"),
        ParamSpec("horizon", float, 0.0, in_range(0.0, 60.0), "trial length in s (0: the scenario's)"),
        ParamSpec("figure2_trials", list, [0, 1, 2, 5, 20, 200], _nonneg_int_list, "trials drawn in Figure 2"),
        ParamSpec("qd_equivalence_factors", list, [2.0, 3.0], _nonempty_positive_list, "c in Q_d -> c Q_d"),
    ],
    "05_case2": [
        ParamSpec("scenario_file", str, "data/scenarios/default.toml", path_exists, "scenario TOML"),
        ParamSpec("variants", list, ["paper", "consistent"], _variant_list, "model variants to run"),
        ParamSpec("n_draws", int, 0, _nonneg_int, "random parameter draws (0: the scenario's)"),
        ParamSpec("n_trials_small", int, 0, _nonneg_int, "trials for ||Delta|| <= 0.2 (0: the scenario's)"),
        ParamSpec("n_trials_large", int, 0, _nonneg_int, "trials for ||Delta|| = 1.2 (0: the scenario's)"),
    ],
    "07_claims": [],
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
        name="04_case1", path=Path("notebooks/04_case1.ipynb"), spec_name="04_case1",
        quick_parameters={"n_trials": 20, "horizon": 1.5, "figure2_trials": [0, 1, 2, 20]},
        expected_outputs=("figures/fig1_block_diagram.png", "figures/fig2_tracking_paper.png",
                          "figures/fig2_tracking_consistent.png", "figures/fig3_error_norm.png",
                          "figures/fig4_qd_scaling.png", "figures/fig5_lqr_vs_ilc_paper.png",
                          "figures/fig5_lqr_vs_ilc_consistent.png", "tables/case1_convergence.csv",
                          "tables/case1_error_norms.csv", "tables/case1_qd_w_equivalence.csv",
                          "tables/case1_setup.csv",
                          "data/case1_paper.npz", "data/case1_consistent.npz"),
        description="Section 4.1: Figures 1-5, convergence tables, Q_d / w equivalence"),
    NotebookSpec(
        name="05_case2", path=Path("notebooks/05_case2.ipynb"), spec_name="05_case2",
        quick_parameters={"n_draws": 6, "n_trials_small": 15, "n_trials_large": 5},
        expected_outputs=("figures/case2_delta_histogram.png", "figures/fig6_uncertainty_small.png",
                          "figures/fig7_uncertainty_large.png", "tables/case2_delta_distribution.csv",
                          "tables/case2_convergence.csv", "tables/case2_proposition1_trials.csv",
                          "tables/case2_proposition1_summary.csv"),
        description="Sections 3.3 and 4.2: uncertainty, Figures 6-7, Proposition 1 check"),
    NotebookSpec(
        name="07_claims", path=Path("notebooks/07_claims.ipynb"), spec_name="07_claims",
        quick_parameters={},
        expected_outputs=("tables/claims.csv", "summary_sections/07_claims.md"),
        description="Claims table: each claim of the paper, verdict per variant, with numbers"),
]

for _name, _specs in SPECS.items():
    register_spec(_name, _specs)
for _nb in NOTEBOOKS:
    register_notebook(_nb)
