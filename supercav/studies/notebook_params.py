"""The notebooks of the reproduction and their parameters, declared once: a pydantic model per notebook.

A model holds types, defaults, bounds, help and ``--quick`` values; the parameters cell is generated from it. The
runner (:func:`check_parameters`) and the notebook (:func:`validate_parameters`) refuse unknown names, wrong types,
NaN, values out of bounds and bad scenario or vehicle files in one line. Bounds on trials, draws, horizons, list
lengths and the samples N of a trial keep runs finite; papermill's timeout (:attr:`Notebook.timeout_s`) bounds them."""

from __future__ import annotations

import ast
import builtins
import functools
import json
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from supercav.paths import repo_root
from supercav.validation import STRICT, Check, OneLineError, checked, distinct, errors, one_line
from supercav.vehicle.params import MAX_DRAWS, MAX_TRIALS, load_scenario, load_vehicle, override_scenario

__all__ = ["MAX_NOTEBOOK_SAMPLES", "NOTEBOOKS", "SCRATCH_DIR", "Notebook", "NotebookParameterError", "NotebookParams",
           "check_parameters", "notebook", "parameter_names_in_cell", "parameters_cell", "validate_parameters"]

#: Default output root of a notebook run by hand (git-ignored), relative to the repository root.
SCRATCH_DIR = "scratch"
MAX_NOTEBOOK_SAMPLES = 5000  #: largest N of a trial: the lifted models are dense N x N matrices (200 MB at 5000)


class NotebookParameterError(OneLineError):
    """A notebook parameter is unknown, of the wrong type, out of bounds or names a bad file."""


def _path(value: str) -> Path:
    path = Path(value).expanduser()
    return path if path.is_absolute() else repo_root() / path


@functools.lru_cache(maxsize=32)
def _load(kind: str, path: Path, stamp: tuple) -> Any:
    if kind == "vehicle":
        return load_vehicle(path)
    scenario = load_scenario(path)
    load_vehicle(scenario.vehicle_path(repo_root()))  # its [meta].vehicle_file
    return scenario


def _loaded(kind: str, value: str) -> Any:
    """A scenario (and its vehicle) or vehicle file loaded strictly (ParameterError names file and key); cached."""
    stat = _path(value).stat() if _path(value).is_file() else None
    return _load(kind, _path(value), stat and (stat.st_mtime_ns, stat.st_size))


ScenarioFile = Annotated[str, AfterValidator(lambda v: _loaded("scenario", v) and v)]
VehicleFile = Annotated[str, AfterValidator(lambda v: _loaded("vehicle", v) and v)]
ExistingPath = Annotated[str, checked(Check(lambda v: _path(v).exists(), "an existing path"))]
Variant = Literal["paper", "consistent"]
Variants = Annotated[list[Variant], checked(distinct("distinct items"))]
Positive = Annotated[float, Field(gt=0)]  # a bound pydantic knows: the parameters' help prints it
SampleTime = Annotated[float, Field(ge=1e-4)]  # s


def param(default: Any, help: str, quick: Any = None, **bounds: Any) -> Any:
    """A parameter: ``default``, one line of ``help``, the ``--quick`` value, ``Field`` bounds (lists: 1 to 10 items).

    ``horizon="start"``/``"ignore"``: a trial length (s; 0: the scenario's) checked by ``override_scenario``; ``per``:
    a trial length sampled at each step of that field; ``nyquist``: below the Nyquist frequency of the scenario's dt."""
    extra = {k: bounds.pop(k) for k in ("horizon", "per", "nyquist") if k in bounds}
    extra |= {} if quick is None else {"quick": quick}
    bounds = {"min_length": 1, "max_length": 10, **bounds} if isinstance(default, list) else bounds
    return Field(default, description=help, json_schema_extra=extra or None, **bounds)


class NotebookParams(BaseModel):
    """Base of the notebooks' parameters: strict, frozen, unknown names refused; trials of N <= 5000 samples."""
    model_config = ConfigDict(**STRICT, frozen=True, validate_default=True)
    out_dir: str = param(SCRATCH_DIR, "output root for tables/, figures/, data/ (relative to the repository root; "
                                      "reproduce sets reports)")

    @model_validator(mode="after")
    def _against_the_scenario(self) -> NotebookParams:
        if "scenario_file" not in type(self).model_fields:
            return self
        scenario = _loaded("scenario", self.scenario_file)
        horizon, dt = scenario.sampling["horizon"], scenario.sampling["dt"]
        sizes = {"the scenario's horizon / dt": horizon / dt}
        for name, p in _schema(type(self)).items():
            value = getattr(self, name)
            if p.get("nyquist") and not value < 0.5 / dt:
                raise ValueError(f"parameter {name!r}: expected a frequency in (0, {0.5 / dt:g}) Hz, below the Nyquist "
                                 f"frequency 1/(2 dt) of dt = {dt:g} s of {self.scenario_file}, got {value!r}")
            if "horizon" in p and value:
                override_scenario(scenario, {"sampling.horizon": value}, f"{name} = {value!r}", command=p["horizon"])
                sizes[f"{name} / dt"] = value / dt
            if "per" in p:  # a trial length sampled at each time step of another field
                steps = getattr(self, p["per"])
                sizes |= {f"{name} / {p['per']} {step:g}": (value or horizon) / step
                          for step in (steps if isinstance(steps, list) else [steps])}
        if large := [f"{what} = {n:.0f}" for what, n in sizes.items() if n > MAX_NOTEBOOK_SAMPLES * (1 + 1e-9)]:
            raise ValueError(f"expected trials of at most {MAX_NOTEBOOK_SAMPLES} samples (dense N x N lifted models), "
                             f"got {', '.join(large)} (scenario {self.scenario_file})")
        return self


_SCENARIO, _VARIANTS, _SWEEPS = "data/scenarios/default.toml", ["paper", "consistent"], "reports/sweeps"
_IMPLEMENTATION = "adaptive POILC: exact fast path (auto) or the literal dense GI step (literal)"


class ModelParams(NotebookParams):
    vehicle_file: VehicleFile = param("data/vehicles/dzielski_kurdila.toml", "vehicle TOML")
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML (fin LQR)")
    variant: Variant = param("paper", "variant highlighted in the text")
    trim_alpha: float = param(0.0, "wanted trim angle of attack (rad)", ge=-0.2, le=0.2)
    trim_q: float = param(0.0, "wanted trim pitch rate (rad/s)", ge=-1.0, le=1.0)
    dt: float = param(0.01, "sample time for the discrete zeros (s)", ge=1e-4, le=0.5)
    step_duration: float = param(3.0, "length of the LQR step response (s)", 1.0, ge=0.1, le=20.0, per="dt")


class IlcChannelParams(NotebookParams):
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML")
    variants: Variants = param(_VARIANTS, "model variants to run", max_length=2)
    n_trials: int = param(200, "ILC trials per method", 20, ge=1, le=MAX_TRIALS)
    q_pitch_rate_grid: list[Positive] = param([0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0], "fin LQR weights "
                                              "on q of the definiteness map (s^2/rad^2)", [0.01, 10.0], max_length=50)
    dt_grid: list[SampleTime] = param([0.005, 0.01, 0.02], "sample times of the definiteness map (s)", [0.01, 0.02])
    map_horizon: float = param(0.0, "trial length of the definiteness map in s (0: the scenario's)", 1.0, ge=0.0,
                               le=20.0, horizon="ignore", per="dt_grid")  # the map uses H, not the command


class GiSolverParams(NotebookParams):
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML")
    variant: Variant = param("paper", "model variant (the mu sweep runs on every variant)")
    gi_horizon: float = param(1.0, "trial length of the H used by GI (s)", 0.5, ge=0.05, le=10.0, horizon="ignore")
    mu_fractions: list[Positive] = param([0.25, 0.5, 0.9, 0.99, 1.05, 1.5], "GI step / eq. (56) bound", max_length=20)
    max_iter: int = param(20000, "GI iteration limit per run", 3000, ge=1, le=200_000)
    n_trials: int = param(200, "ILC trials for the P0 comparison", 20, ge=1, le=MAX_TRIALS)


class Case1Params(NotebookParams):
    implementation: Literal["auto", "literal"] = param("auto", _IMPLEMENTATION)
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML")
    variants: Variants = param(_VARIANTS, "model variants to run", max_length=2)
    n_trials: int = param(0, "ILC trials (0: the scenario's [ilc] n_trials)", 20, ge=0, le=MAX_TRIALS)
    horizon: float = param(0.0, "trial length in s (0: the scenario's)", 1.5, ge=0.0, le=20.0, horizon="start")
    figure2_trials: list[Annotated[int, Field(ge=0, le=MAX_TRIALS)]] = param(
        [0, 1, 2, 5, 20, 200], "trials drawn in Figure 2 (one beyond n_trials is named, not drawn)",
        [0, 1, 2, 20, 200], max_length=20)
    qd_equivalence_factors: list[Positive] = param([2.0, 3.0], "factors c in Q_d -> c Q_d")

    @model_validator(mode="after")
    def _trials_of_the_scenario(self) -> Case1Params:
        """``n_trials = 0`` is the scenario's ``[ilc] n_trials``: the trial count is declared once, in the scenario."""
        if self.n_trials == 0:
            object.__setattr__(self, "n_trials", int(_loaded("scenario", self.scenario_file).ilc["n_trials"]))
        return self


class Case2Params(NotebookParams):
    implementation: Literal["auto", "literal"] = param("auto", _IMPLEMENTATION)
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML")
    variants: Variants = param(_VARIANTS, "model variants to run", max_length=2)
    n_draws: int = param(0, "random parameter draws (0: the scenario's)", 6, ge=0, le=MAX_DRAWS)
    n_trials_small: int = param(0, "trials for ||Delta|| up to 0.2 (0: the scenario's)", 15, ge=0, le=MAX_TRIALS)
    n_trials_large: int = param(0, "trials for ||Delta|| of 1.2 (0: the scenario's)", 5, ge=0, le=MAX_TRIALS)
    figure_draws: int = param(8, "draws of Figures 6 and 0.2-1, smallest ||Delta|| first (0: all)", ge=0, le=MAX_DRAWS)
    n_reading_draws: int = param(10, "draws per reading of '10 % uncertainty' (||Delta|| readings)", ge=2, le=MAX_DRAWS)
    sweeps_dir: ExistingPath = param(_SWEEPS, "committed sweeps of the Proposition 1 search, read and never run")


class ScalingParams(NotebookParams):
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML")
    variant: Variant = param("paper", "model variant")
    sizes: list[Annotated[int, Field(ge=10, le=4000)]] = param(  # the literal path is O(N^3) per trial
        [100, 200, 400, 800], "N of the timing sweep (python -m supercav bench for larger N)", [50, 100, 200])
    n_trials: int = param(10, "ILC trials per timed run", 5, ge=1, le=200)
    repeats: int = param(3, "repeats of the timing sweep (median)", 1, ge=1, le=10)
    dt_values: list[SampleTime] = param([0.02, 0.01, 0.005, 0.0025], "sample times of the dt study (s)", [0.02, 0.01])
    dt_horizon: float = param(3.0, "horizon of the dt study (s)", ge=0.1, le=20.0, per="dt_values")
    dt_n_trials: int = param(200, "ILC trials of the dt study", 30, ge=1, le=MAX_TRIALS)


class NonlinearParams(NotebookParams):
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML (its [nonlinear] domain, IC error and limits)")
    variants: Variants = param(_VARIANTS, "model variants to run", max_length=2)
    n_trials: int = param(60, "ILC trials of the nominal and limits runs (100 for a longer study)", 15, ge=1, le=1000)
    n_trials_conditions: int = param(50, "ILC trials of the noise and IC runs", 10, ge=1, le=1000)
    large_amplitude: float = param(0.075, "the larger command amplitude (rad/s)", ge=1e-6, le=1.0)
    noise_sigmas: list[Annotated[float, Field(ge=0.0, le=1.0)]] = param(
        [0.0001, 0.001, 0.01], "noise levels on the measured q (rad/s)", [0.001, 0.01])
    q_cutoff_hz: float = param(5.0, "Q-filter cutoff (Hz), below the scenario's Nyquist frequency", ge=1e-3, le=1e4,
                               nyquist=True)
    seeds: list[Annotated[int, Field(ge=0)]] = param([1, 2], "seeds of the noise and IC draws", [1], max_length=20)
    relinearize_every: int = param(5, "trials between LTV re-linearisations (model b)", ge=1, le=1000)
    norm_optimal_r: float = param(0.0001, "norm-optimal input-change weight r", ge=1e-12, le=1e6)


def _plant(value: str) -> str:
    from supercav.ilc.plants import load_plant  # on use: the ilc wing imports scipy and pandas
    return load_plant(_path(value)) and value  # PlantError names the file and the key


PlantFile = Annotated[str, AfterValidator(_plant)]
_PLANTS = ["data/plants/freeman2005_nmp_facility.toml", "data/plants/longman2000_robot_joint.toml",
           "data/plants/owens_chu2010_discrete_nmp.toml", "data/plants/moore2006_tutorial.toml"]
#: Notebook 10's plants: also the Freeman facility in its second reading (zero at s = 1, the public copy).
_PLANTS_10 = [*_PLANTS[:1], "data/plants/freeman2005_nmp_facility_s1.toml", *_PLANTS[1:]]


class OtherPlantsParams(NotebookParams):
    plant_files: list[PlantFile] = param(_PLANTS_10, "plant TOML files (the double-mass reference always runs)")
    n_trials: int = param(200, "ILC trials per method and plant", 20, ge=1, le=1000)
    horizon_scales: list[Annotated[float, Field(gt=0.0, le=2.0)]] = param(
        [0.25, 0.5, 1.0, 2.0], "trial lengths of the stall search, as multiples of each plant's horizon", [0.5, 1.0])
    stall_trials: int = param(1000, "classical POILC trials of the stall search (a fixed point needs trials after it)",
                              200, ge=20, le=5000)
    certificate_scales: list[Annotated[float, Field(gt=0.0, le=2.0)]] = param(
        [0.125, 0.25, 0.5, 1.0], "trial lengths of claims O5 and O6 (r_cert(1), the model inverse), as multiples "
        "of each plant's horizon", [0.125, 1.0])


class FairComparisonParams(NotebookParams):
    scenario_file: ScenarioFile = param(_SCENARIO, "scenario TOML (the vehicle's ILC channel, both variants)")
    plant_files: list[PlantFile] = param(_PLANTS, "plant TOML files (the double-mass reference always runs)")
    sweeps_dir: ExistingPath = param(_SWEEPS, "committed sweeps nmp_family and speed_robustness (read, never run)")


class ClaimsParams(NotebookParams):
    sweeps_dir: ExistingPath = param(_SWEEPS, "committed sweep results read by the claims C3c and C8")


class SweepsParams(NotebookParams):
    sweeps_dir: ExistingPath = param(_SWEEPS, "committed sweep results (python -m supercav sweep), read and never run")


@dataclass(frozen=True)
class Notebook:
    """One notebook: parameters, outputs (relative to the output root), wall-clock budget (s), path in the repo."""
    name: str
    params: type[NotebookParams]
    outputs: tuple[str, ...]
    timing_outputs: tuple[str, ...] = ()
    timeout_s: float = 600.0
    description: str = ""
    path: Path = None
    data_files: tuple[str, ...] = ()  # fixed TOML inputs (repository-relative), checked before a run
    reads: tuple[str, ...] = ()  # notebooks whose outputs it reads: run after them (when they run too)

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path or f"notebooks/{self.name}.ipynb"))

    @property
    def executed_path(self) -> str:
        """The executed copy, relative to the output root."""
        return f"notebooks/{self.name}.ipynb"

    @property
    def quick(self) -> dict[str, Any]:
        """The ``--quick`` values declared in the parameters' fields."""
        return json.loads(json.dumps({name: p["quick"] for name, p in _schema(self.params).items() if "quick" in p}))


def _outputs(files: str) -> tuple[str, ...]:
    """``"tables/ a.csv b.md figures/ c.png"`` -> ``("tables/a.csv", "tables/b.md", "figures/c.png")``."""
    folder, out = "", []
    for word in files.split():
        folder, out = (word, out) if word.endswith("/") else (folder, [*out, folder + word])
    return tuple(out)


#: In run order; timeout_s: about 5 times the wall time of a full run on a loaded 2-core machine, at least 2 min.
NOTEBOOKS: tuple[Notebook, ...] = (
    Notebook("01_model", ModelParams, _outputs(
        "tables/ model_poles_zeros.csv linearization_errata.csv model_lqr_step.csv figures/ 01_pole_zero_map.png "
        "01_open_loop_steps.png 01_lqr_reference_steps.png"), timeout_s=120,
        description="Section 2: model, trim, both linearisations, errata, poles and zeros"),
    Notebook("02_ilc_channel", IlcChannelParams, _outputs(
        "tables/ ilc_definiteness.csv ilc_definiteness.md ilc_definiteness_map.csv ilc_definiteness_map.md "
        "ilc_definiteness_horizon.csv ilc_definiteness_horizon.md ilc_method_comparison.csv ilc_method_comparison.md "
        "ilc_gradient_conditioning.csv ilc_gradient_conditioning.md design_sensitivity.csv figures/ "
        "02_eigenvalues_HHt.png 02_definiteness_map.png 02_methods_paper.png 02_methods_consistent.png "
        "02_rayleigh.png"), timeout_s=240,
        description="Sections 3, 3.1: definiteness of H + H^T, design map, POILC vs peer ILC methods"),
    Notebook("03_gi_solver", GiSolverParams, _outputs(
        "tables/ gi_mu_sweep.csv gi_mu_sweep.md gi_exact_comparison.csv gi_exact_comparison.md gi_p0_effect.csv "
        "gi_p0_effect.md figures/ 03_gi_residual_vs_mu.png 03_gi_p0_effect.png"), timeout_s=120,
        description="Section 3.2: GI solver of A X + X^T B = F, step bound, exact/min-norm solutions, P0"),
    Notebook("04_case1", Case1Params, _outputs(
        "figures/ fig1_block_diagram.png fig2_tracking_paper.png fig2_tracking_consistent.png fig3_error_norm.png "
        "fig4_qd_scaling.png fig5_lqr_vs_ilc_paper.png fig5_lqr_vs_ilc_consistent.png tables/ case1_convergence.csv "
        "case1_error_norms.csv case1_qd_w_equivalence.csv case1_setup.csv case1_baselines.csv case1_p_structure.csv "
        "case1_p_definiteness.csv case1_strict_decrease.csv w_sensitivity.csv w_sensitivity.md penalty_error_scaled.csv "
        "penalty_error_scaled.md figures/ fig5_baselines.png case1_p_structure.png 04_w_sensitivity.png data/ "
        "case1_paper.npz case1_consistent.npz"), timeout_s=180,
        description="Section 4.1: Figures 1-5, convergence tables, Q_d / w equivalence, the gain penalty w"),
    Notebook("05_case2", Case2Params, _outputs(
        "figures/ case2_delta_histogram.png fig6_uncertainty_small.png fig7_uncertainty_large.png "
        "case2_uncertainty_mid.png tables/ case2_delta_distribution.csv case2_convergence.csv "
        "case2_proposition1_trials.csv case2_proposition1_summary.csv prop1_exact_expression.csv "
        "prop1_counterexamples.csv prop1_eq60_search.csv figures/ prop1_counterexamples.png tables/ "
        "prop1_search_summary.csv case2_delta_readings.csv case2_delta_worst_corner.csv case2_delta_horizon.csv "
        "figures/ case2_delta_vs_horizon.png tables/ prop1_radius.csv prop1_radius_summary.csv prop1_step_cost.csv "
        "prop1_trial_varying.csv "
        "figures/ prop1_radius.png"), timeout_s=1000,
        description="Sections 3.3 and 4.2: uncertainty, Figures 6-7, Proposition 1 check"),
    Notebook("06_scaling", ScalingParams, _outputs(
        "tables/ scaling_cost.csv scaling_dt_convergence.csv figures/ 06_cost_vs_N.png 06_convergence_vs_dt.png"),
        timing_outputs=("tables/scaling_cost.csv", "figures/06_cost_vs_N.png", "notebooks/06_scaling.ipynb"),
        timeout_s=1500, description="Cost against N of the literal and fast ILC paths; convergence against dt"),
    Notebook("08_nonlinear", NonlinearParams, _outputs(
        "tables/ nonlinear_trials.csv nonlinear_summary.csv nonlinear_validity.csv nonlinear_noise_floor.csv "
        "nonlinear_initial_condition.csv nonlinear_input_limits.csv nonlinear_fin_lqr.csv data/ nonlinear_paper.npz "
        "nonlinear_consistent.npz figures/ 08_nominal_consistent.png 08_noise_floor_consistent.png "
        "08_initial_condition_consistent.png 08_input_limits_consistent.png 08_nominal_paper.png "
        "08_noise_floor_paper.png 08_initial_condition_paper.png 08_input_limits_paper.png"),
        description="Beyond the paper: the ILC on the nonlinear vehicle, noise, IC error, limits, yaw"),
    Notebook("10_other_plants", OtherPlantsParams, _outputs(
        "tables/ other_plants.csv other_plants.md other_plants_methods.csv other_plants_methods.md "
        "other_plants_stalls.csv other_plants_stalls.md other_plants_penalty.csv other_plants_penalty.md "
        "other_plants_horizons.csv other_plants_horizons.md figures/ 10_methods_double_mass.png "
        "10_methods_freeman2005_nmp_facility.png 10_methods_freeman2005_nmp_facility_s1.png "
        "10_methods_longman2000_robot_joint.png "
        "10_methods_owens_chu2010_discrete_nmp.png 10_methods_moore2006_tutorial.png 10_singular_values.png "
        "summary_sections/ 10_other_plants.md"),
        timeout_s=150, description="Beyond the vehicle: the method and its peers on non-minimum-phase plants"),
    Notebook("11_fair_comparison", FairComparisonParams, _outputs(
        "tables/ learnable_part.csv learnable_part.md tuned_peers.csv tuned_peers.md nmp_family.csv nmp_family.md "
        "nmp_family_summary.csv nmp_family_summary.md speed_robustness.csv speed_robustness.md "
        "speed_robustness_front.csv speed_robustness_front.md figures/ 11_family_sigma.png 11_family_learnable.png "
        "11_family_trials.png 11_front_double_mass.png 11_front_freeman2005_nmp_facility.png "
        "11_front_longman2000_robot_joint.png 11_front_owens_chu2010_discrete_nmp.png 11_front_moore2006_tutorial.png "
        "11_front_vehicle_paper.png 11_front_vehicle_consistent.png data/ plants/double_mass.npz "
        "plants/freeman2005_nmp_facility.npz plants/longman2000_robot_joint.npz plants/owens_chu2010_discrete_nmp.npz "
        "plants/moore2006_tutorial.npz plants/vehicle_paper.npz plants/vehicle_consistent.npz "
        "summary_sections/ 11_fair_comparison.md"),
        timeout_s=120, description="Other plants judged fairly: learnable part, tuned peers, NMP family, speed vs robustness"),
    Notebook("07_claims", ClaimsParams, _outputs(
        "tables/ claims.csv claims.md paper_errata.csv summary_sections/ 07_claims.md"), timeout_s=120,
        data_files=("data/glossary.toml",), reads=("01_model", "02_ilc_channel", "03_gi_solver", "04_case1",
                                                   "05_case2", "06_scaling", "08_nonlinear", "10_other_plants",
                                                   "11_fair_comparison"),
        description="Claims table: each claim of the paper, verdict per variant, with numbers"),
    Notebook("09_sweeps", SweepsParams, _outputs(
        "tables/ sweeps_status.csv sweeps_design_map.csv sweeps_case2.csv sweeps_prop1.csv sweeps_prop1_verdict.csv "
        "sweeps_verdict_grid.csv sweeps_verdict_grid_peers.csv sweeps_verdict_grid_shift.csv "
        "figures/ 09_design_map_classical.png 09_design_map_adaptive.png 09_case2_draws.png 09_prop1_shift.png "
        "09_verdict_grid_trials.png summary_sections/ 09_sweeps.md"), timeout_s=300,
        description="Committed sweeps (read, not run): design map, Case 2, Proposition 1, the verdict grids"),
)


def notebook(name: str) -> Notebook:
    """The notebook of :data:`NOTEBOOKS` called ``name`` (for example ``"04_case1"``)."""
    if found := [nb for nb in NOTEBOOKS if nb.name == name]:
        return found[0]
    raise NotebookParameterError(f"unknown notebook {name!r}; known: {', '.join(nb.name for nb in NOTEBOOKS)}")


@functools.cache
def _schema(params: type[NotebookParams]) -> dict[str, dict]:
    """Each field's JSON schema: type, default, description, bounds, choices, quick value."""
    return params.model_json_schema()["properties"]


_TYPES = {"integer": "int", "number": "float", "string": "str", "boolean": "bool"}
_WORDS = {"minimum": ("at least", "["), "exclusiveMinimum": ("above", "("), "maximum": ("at most", "]"),
          "exclusiveMaximum": ("below", ")")}


def _help(p: Mapping[str, Any]) -> str:
    """The description, then the bounds (in words: papermill's parser skips a second ``=``) and the choices."""
    each, item = ("each ", p["items"]) if p["type"] == "array" else ("", p)
    found = [(key, item[key]) for key in _WORDS if key in item]  # the lower bound first
    bounds = f"in {_WORDS[found[0][0]][1]}{found[0][1]}, {found[1][1]}{_WORDS[found[1][0]][1]}" if len(found) == 2 \
        else f"{_WORDS[found[0][0]][0]} {found[0][1]}" if found else ""
    size = f"{p.get('minItems', 0)} to {p['maxItems']} items" if "maxItems" in p else "non-empty" * ("minItems" in p)
    sizes = ", ".join(x for x in (bounds and each + bounds, size) if x)
    choices = f"{each}one of {', '.join(map(repr, item['enum']))}" if "enum" in item else ""
    return "; ".join(x for x in (p.get("description"), sizes, choices) if x)


def _message(name: str, params: type[NotebookParams], exc: ValidationError) -> str:
    """One line naming the notebook, the parameter, what was expected and the value given."""
    issues = exc.errors(include_url=False)
    if unknown := [repr(i["loc"][0]) for i in issues if i["type"] == "extra_forbidden"]:
        return (f"unknown parameter{'s' * (len(unknown) > 1)} {', '.join(unknown)} for notebook {name}; "
                f"allowed: {', '.join(params.model_fields)}")
    issue = errors(exc)[0]
    if not issue.loc:  # a model validator, whose message names the parameter
        return f"notebook {name}: {issue.msg.removeprefix('Value error, ')}"
    hint = (f" (pass a list with papermill's -y, e.g. -y '{issue.loc[0]}: [...]', not -p)"
            if issue.type == "list_type" and isinstance(issue.input, str) else "")
    where = f"notebook {name}: parameter {issue.loc[0]!r}{''.join(f' item {i}' for i in issue.loc[1:])}"
    return one_line(issue, where) + hint


def check_parameters(nb: Notebook, values: Mapping[str, Any]) -> NotebookParams:
    """Validate a run's parameters (quick values, the caller's, ``out_dir``) before it starts."""
    try:
        return nb.params.model_validate(dict(values))
    except ValidationError as exc:
        raise NotebookParameterError(_message(nb.name, nb.params, exc)) from None


def _assigned(source: Any) -> list[str]:
    """Names assigned by a cell of ``name = value`` lines only, else ``[]``."""
    try:
        body = ast.parse(source).body
    except (SyntaxError, TypeError, ValueError):
        return []
    names = [t.id for n in body for t in getattr(n, "targets", [getattr(n, "target", None)]) if isinstance(t, ast.Name)]
    return names if all(isinstance(node, (ast.Assign, ast.AnnAssign)) for node in body) else []


def _defined(namespace: Mapping[str, Any], fields: Any) -> list[str]:
    """The names to check: in a kernel, those the parameters and injected cells assign (IPython's history ``In``:
    Run All twice works, later cells' names are not checked); elsewhere every parameter-like name."""
    history = namespace.get("In")
    if not (isinstance(history, list) and "get_ipython" in namespace):
        ipython = ("In", "Out", "get_ipython", "exit", "quit", "open")
        return [k for k, v in namespace.items() if not (k.startswith("_") or k in ipython or callable(v) or isinstance(
            v, types.ModuleType) or getattr(builtins, k, None) is v)]
    cells = [c for c in history[-3:-1] if isinstance(c, str)]
    if cells and not cells[-1].lstrip().startswith("# Parameters"):  # no injected cell
        cells = cells[-1:]
    names = [n for c in cells for n in _assigned(c)]
    return names if set(names) & set(fields) else list(fields)  # cells run out of order: the fields


def validate_parameters(namespace: Mapping[str, Any], params: str | type[NotebookParams]) -> NotebookParams:
    """Validate a notebook's ``globals()`` after its parameters cell and papermill's injected cell.

    ``params`` is a notebook name of :data:`NOTEBOOKS` or the model itself. Every non-module,
    non-callable, non-IPython, non-underscore name must be a field; returns the validated model.
    """
    nb = notebook(params) if isinstance(params, str) else \
        next((nb for nb in NOTEBOOKS if nb.params is params), Notebook(params.__name__, params, ()))
    names = _defined(namespace, nb.params.model_fields)
    return check_parameters(nb, {k: namespace[k] for k in names if k in namespace})


def parameters_cell(params: type[NotebookParams]) -> str:
    """The parameters cell: ``name: type = default  # help; bounds in words`` lines, as papermill reads them."""
    lines = []
    for name, p in sorted(_schema(params).items(), key=lambda item: item[0] == "out_dir"):
        kind = f"list[{_TYPES[p['items']['type']]}]" if p["type"] == "array" else _TYPES[p["type"]]
        lines.append(f"{name}: {kind} = {json.dumps(params.model_fields[name].default)}  # {_help(p)}")
    return "\n".join(lines)


def parameter_names_in_cell(notebook_file: Path) -> list[str]:
    """The names a notebook's parameters cell assigns, read by papermill's ``inspect_notebook``."""
    from papermill import inspect_notebook
    try:
        return list(inspect_notebook(str(notebook_file)))
    except (OSError, ValueError) as exc:  # no file, not JSON, no kernel language
        raise NotebookParameterError(f"{notebook_file}: cannot read its parameters cell ({exc})") from None
