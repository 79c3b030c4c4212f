"""Bad input fails loudly and clearly (the hardening issue).

Only cases not already covered elsewhere (tests/test_ilc.py, test_gi.py, test_lifted.py,
test_params.py, test_nbparams.py, test_reproduce.py). Each test checks the exception type
*and* that the message names what is wrong (the parameter, file and key, trial and quantity).

Tests marked ``notebook`` start a kernel (about a second each).
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import Capture
from supercav.runner import reproduce as rp
from supercav.studies.experiments import multiplicative_uncertainty, problem_with_true_plant
from supercav.ilc.gi import (
    GIDivergenceError,
    exact_lyapunov_solution,
    gi_lyapunov_bound,
    gi_lyapunov_solve,
    gi_lyapunov_step,
    gi_solve,
    gi_step,
    lyapunov_residual,
)
from supercav.ilc.peers import ArimotoPType, ModelInverseILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import TrialDivergenceError, run_trials
from supercav.ilc.lifted import ILCProblem, LiftedPlant, free_response, lifted_matrix, lifted_matrix_ltv
from supercav.ilc.markov import markov_parameters
from supercav.studies.notebook_params import NOTEBOOKS
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILE = ROOT / "data" / "scenarios" / "default.toml"
VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"


def nmp_plant(N=12):
    """(z - 1.1) / ((z - 0.6)(z - 0.3)): relative degree 1, H + H^T indefinite."""
    import control

    return LiftedPlant.from_system(
        control.tf([1.0, -1.1], np.polymul([1.0, -0.6], [1.0, -0.3]), 1.0), N)


def problem(plant):
    return ILCProblem(plant, r=np.sin(np.linspace(0, 3, plant.N)), d=np.zeros(plant.N),
                      l=plant.l or 0)


# =========================================================================== papermill, reproduce


@pytest.mark.notebook
def test_papermill_unknown_parameter_and_wrong_type_fail_in_the_validate_cell(tmp_path):
    import papermill
    from papermill.exceptions import PapermillExecutionError

    for parameters, name in (({"out_dri": "/tmp/x"}, "out_dri"), ({"out_dir": 5}, "out_dir")):
        with pytest.raises(PapermillExecutionError) as info:  # papermill alone only warns
            papermill.execute_notebook(str(ROOT / "notebooks" / "07_claims.ipynb"),
                                       str(tmp_path / "executed.ipynb"), progress_bar=False,
                                       parameters={"out_dir": str(tmp_path / "out"), **parameters},
                                       cwd=str(ROOT), kernel_name="python3")
        assert info.value.ename == "NotebookParameterError" and name in info.value.evalue
    assert not (tmp_path / "out").exists()  # stopped before anything was written


@pytest.fixture
def no_execution(monkeypatch):
    import papermill

    def fail(*args, **kwargs):
        raise AssertionError("a notebook was executed")

    monkeypatch.setattr(papermill, "execute_notebook", fail)


def _with_defaults(name, **defaults):
    """Notebook ``name`` whose parameters default to ``defaults`` (their bounds and checks kept)."""
    import dataclasses

    from pydantic import create_model
    from pydantic.fields import FieldInfo

    nb = next(nb for nb in NOTEBOOKS if nb.name == name)
    fields = {key: (nb.params.model_fields[key].annotation,
                    FieldInfo.merge_field_infos(nb.params.model_fields[key], default=value))
              for key, value in defaults.items()}
    return dataclasses.replace(nb, params=create_model(f"{nb.params.__name__}Test",
                                                       __base__=nb.params, **fields))


def _reproduce(tmp_path, notebook):
    err = Capture()
    code = rp.reproduce(tmp_path / "reports", notebooks=[notebook], repo=ROOT, log=Capture(),
                        error_log=err)
    assert code == 2 and len(err.lines) == 1, err.text
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "inputs") == []  # nothing written
    assert err.text.startswith(f"error: notebook {notebook.name}: ")
    return err.text


def _corrupt(path, tmp_path, old, new, name=None):
    text = path.read_text()
    assert old in text, old
    (tmp_path / "inputs").mkdir(exist_ok=True)
    target = tmp_path / "inputs" / (name or path.name)
    target.write_text(text.replace(old, new))
    return target


def test_reproduce_bad_vehicle_file_exits_2_naming_file_and_key(tmp_path, no_execution):
    bad = _corrupt(VEHICLE_FILE, tmp_path, "mass              = { value = 22.7004950635679",
                   "mass              = { value = -22.7")
    err = _reproduce(tmp_path, _with_defaults("01_model", vehicle_file=str(bad)))
    assert "vehicle_file" in err and f"{bad} [vehicle].mass" in err


def test_reproduce_bad_scenario_and_bad_vehicle_named_by_scenario_exit_2(tmp_path, no_execution):
    bad = _corrupt(SCENARIO_FILE, tmp_path, "n_trials    = 200", "n_trials    = 2.5")
    err = _reproduce(tmp_path, _with_defaults("04_case1", scenario_file=str(bad)))
    assert "scenario_file" in err and f"{bad} [ilc].n_trials" in err
    vehicle = _corrupt(VEHICLE_FILE, tmp_path, 'unit = "m/s"', 'unit = "km/h"')
    scenario = _corrupt(SCENARIO_FILE, tmp_path, 'vehicle_file = "data/vehicles/dzielski_kurdila.toml"',
                        f'vehicle_file = "{vehicle}"', name="s2.toml")
    err = _reproduce(tmp_path, _with_defaults("05_case2", scenario_file=str(scenario)))
    assert "scenario_file" in err and f"{vehicle} [vehicle].speed" in err


@pytest.mark.parametrize("name, defaults", [
    ("04_case1", {"n_trials": 10 ** 9}), ("05_case2", {"n_draws": 10 ** 9}),
    ("03_gi_solver", {"max_iter": 10 ** 9}), ("04_case1", {"horizon": 60.0}),
    ("06_scaling", {"sizes": [10 ** 6]}), ("01_model", {"dt": -1.0}),
])
def test_reproduce_parameters_that_would_run_for_hours_exit_2(tmp_path, no_execution, name, defaults):
    err = _reproduce(tmp_path, _with_defaults(name, **defaults))
    assert next(iter(defaults)) in err


def test_reproduce_corrupt_notebook_file_exits_2(tmp_path, no_execution):
    import dataclasses

    broken = tmp_path / "inputs" / "broken.ipynb"
    broken.parent.mkdir()
    broken.write_text('{"cells": [')
    nb = dataclasses.replace(next(nb for nb in NOTEBOOKS if nb.name == "07_claims"), path=broken)
    assert str(broken) in _reproduce(tmp_path, nb)


def _with_value(path, key, value, tmp_path, source=None):
    """Copy of a parameter file with ``key``'s value (and optionally its source) replaced."""
    import re

    lines = []
    for line in path.read_text().splitlines():
        if re.match(rf"^{key}\s*=", line):
            line = re.sub(r"value = [^,]+,", f"value = {value},", line, count=1)
            if source is not None:
                line = re.sub(r'source = "[^"]*"', f'source = "{source}"', line, count=1)
        lines.append(line)
    target = tmp_path / path.name
    target.write_text("\n".join(lines) + "\n")
    return target


ABSURD_VEHICLES = [
    ("speed", "1e-9", r"\[vehicle\]\.speed: expected a plausible value in \[20, 300\] m/s \(supercavitation"),
    ("speed", "1e9", r"\[vehicle\]\.speed: expected a plausible value in \[20, 300\] m/s"),
    ("pitch_inertia", "1e30", r"\[vehicle\]\.pitch_inertia: expected pitch_inertia / \(mass "
                              r"vehicle_length\^2\) in \[0\.01, 0\.25\]"),
    ("k3", "1e-300", r"\[vehicle\]\.k3: expected a plausible value in \[0\.1, 2\] 1/rad"),
    ("mass", "1e6", r"\[vehicle\]\.mass: expected a mean body density .* in \[1000, 8000\] "
                    r"\(heavier than water, not denser than steel\), got 8\.8"),
    ("vehicle_length", "1e9", r"\[vehicle\]\.vehicle_length: expected a plausible value in "
                              r"\[0\.3, 15\] m \(a torpedo-sized body"),
    ("cavity_number", "1e300", r"\[vehicle\]\.cavity_number: expected a plausible value in "
                               r"\[0\.01, 0\.2\]"),
    ("water_density", "13600.0", r"\[vehicle\]\.water_density: expected a plausible value"),
    ("cavitator_radius", "0.001", r"\[vehicle\]\.cavitator_radius: expected cavitator_radius / "
                                  r"vehicle_radius in \[0\.1, 0\.9\]"),
]


@pytest.mark.parametrize("key, value, pattern", ABSURD_VEHICLES,
                         ids=[f"{k}={v}" for k, v, _ in ABSURD_VEHICLES])
def test_physically_absurd_vehicle_values_name_file_key_and_range(tmp_path, key, value, pattern):
    path = _with_value(VEHICLE_FILE, key, value, tmp_path)
    with pytest.raises(ParameterError, match=pattern) as info:
        load_vehicle(path)
    assert str(info.value).startswith(f"{path} [vehicle].")


def test_derived_entries_must_match_the_geometry_or_be_marked_overrides(tmp_path):
    path = _with_value(VEHICLE_FILE, "pitch_inertia", "4.5", tmp_path)
    with pytest.raises(ParameterError, match=r"\[vehicle\]\.pitch_inertia: the source says "
                                             r"'derived:', so expected 3\.956050665 .*within a "
                                             r"relative 1e-06\), got 4\.5"):
        load_vehicle(path)
    path = _with_value(VEHICLE_FILE, "pitch_inertia", "4.5", tmp_path,
                       source="override: measured on the test body")
    assert load_vehicle(path).pitch_inertia == 4.5
    path = _with_value(VEHICLE_FILE, "cavitator_arm", "1.0", tmp_path, source="a citation")
    with pytest.raises(ParameterError, match=r"cavitator_arm: its source must start with "
                                             r"'derived:' .* or 'override:'"):
        load_vehicle(path)


ABSURD_SCENARIOS = [
    ("amplitude", "1e300", r"\[command\]\.amplitude: expected a plausible \|value\| in \[0, 1\] "
                           r"rad/s \(the model is linearised"),
    ("qd", "-1e300", r"\[ilc\]\.qd: expected a plausible \|value\| in \[0\.001, 1000\]"),
    ("w", "1e300", r"\[ilc\]\.w: expected a plausible value in \[1e-12, 1e\+06\]"),
    ("r_fin", "1e-300", r"\[fin_lqr\]\.r_fin: expected a plausible value in \[1e-06, 1e\+06\]"),
]


@pytest.mark.parametrize("key, value, pattern", ABSURD_SCENARIOS,
                         ids=[f"{k}={v}" for k, v, _ in ABSURD_SCENARIOS])
def test_physically_absurd_scenario_values_name_file_key_and_range(tmp_path, key, value, pattern):
    path = _with_value(SCENARIO_FILE, key, value, tmp_path)
    with pytest.raises(ParameterError, match=pattern):
        load_scenario(path)


def test_build_vehicle_ilc_overrides_use_the_file_ranges(vehicle):
    from supercav.vehicle.params import ParameterError, load_scenario
    from supercav.vehicle.scenario import build_vehicle_ilc

    scenario = load_scenario(SCENARIO_FILE)
    with pytest.raises(ParameterError, match=r"\[fin_lqr\]\.r_fin: expected a plausible value"):
        build_vehicle_ilc(vehicle, "paper", scenario, r_fin=1e-300)
    with pytest.raises(ParameterError, match=r"\[sampling\]\.horizon: expected at most 20000 samples"):
        build_vehicle_ilc(vehicle, "paper", scenario, dt=1e-4, horizon=3.0)



# =========================================================================== ILC settings


@pytest.mark.parametrize("w", [np.inf, "1.0", True, None, [1.0]])
def test_w_must_be_a_finite_positive_number(w):
    for make in (ClassicalPOILC, AdaptivePOILC):
        with pytest.raises(ValueError, match="w must be a finite number > 0"):
            make(w)


def test_qd_non_finite_and_qd_scale_zero():
    with pytest.raises(ValueError, match="Qd must be finite"):
        AdaptivePOILC(1.0, Qd=np.array([[np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="Qd must be a finite number"):
        AdaptivePOILC(1.0, Qd=np.inf)
    with pytest.raises(ValueError, match="Qd_scale must be non-zero"):
        AdaptivePOILC(1.0, Qd_scale=0.0)
    with pytest.raises(ValueError, match="Qd must be symmetric"):  # GI solver alone, too
        gi_lyapunov_solve(np.eye(2), np.array([[-1.0, 0.1], [0.0, -1.0]]))


def test_mu_exactly_at_the_bound_and_non_finite_mu():
    plant = nmp_plant()
    bound = gi_lyapunov_bound(plant.dense())
    with pytest.raises(ValueError, match="mu must be in"):
        AdaptivePOILC(1.0, mu=bound).reset(plant)  # the bound (56) itself is excluded
    for mu in (np.nan, np.inf):
        with pytest.raises(ValueError, match="mu must be a finite number > 0"):
            AdaptivePOILC(1.0, mu=mu)
    for mu in ("0.1", True, np.nan, None):
        with pytest.raises(ValueError, match="mu must be a finite"):
            gi_solve(np.eye(2), np.eye(2), np.eye(2), mu=mu) if mu is not None else \
                gi_lyapunov_step(np.eye(2), np.eye(2), -1.0, mu)
    with pytest.raises(ValueError, match="mu must be a finite number > 0"):
        gi_step(np.eye(2), np.eye(2), np.eye(2), np.eye(2), -0.1)


def test_gi_non_finite_iterates_and_bad_divergence_factor():
    with pytest.raises(ValueError, match="X0 must be finite"):
        gi_solve(np.eye(2), np.eye(2), np.eye(2), X0=np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="P must be finite"):
        gi_lyapunov_step(np.full((2, 2), np.inf), np.eye(2), -1.0, 0.1)
    with pytest.raises(ValueError, match=r"P must have the shape of H \(2, 2\)"):
        lyapunov_residual(np.eye(3), np.eye(2), -1.0)
    for factor in (0.5, np.nan, -1.0):
        with pytest.raises(ValueError, match="divergence_factor must be a finite number >= 1"):
            gi_solve(np.eye(2), np.eye(2), np.eye(2), divergence_factor=factor)


def test_horizon_shorter_than_relative_degree():
    A = np.array([[0.0, 1.0], [0.0, 0.5]])  # y(k) = x1(k): relative degree 2
    B, C = [0.0, 1.0], [1.0, 0.0]
    h = markov_parameters(A, B, C, 0.0, n_terms=4)
    assert h[0] == h[1] == 0 and h[2] != 0
    with pytest.raises(ValueError, match="h must have at least l \\+ N = 4 Markov parameters, got 3"):
        lifted_matrix(h[:3], N=2)
    with pytest.raises(ValueError, match="N must be an integer >= 1, got 0"):
        LiftedPlant.from_state_space(A, B, C, 0.0, N=0)
    import control

    G = control.ss(A, np.reshape(B, (2, 1)), np.reshape(C, (1, 2)), 0.0, 1.0)
    with pytest.raises(ValueError, match="r_full must have more than l = 2 samples"):
        ILCProblem.from_systems(None, G, np.ones(2))
    with pytest.raises(ValueError, match="all 3 Markov parameters are zero"):
        LiftedPlant.from_state_space(A, [0.0, 0.0], C, 0.0, N=1)


def test_explicit_l_above_the_relative_degree_is_refused():
    h = [0.0, 1.0, 0.5, 0.25]
    for make in (lambda: lifted_matrix(h, 2, l=2), lambda: LiftedPlant.from_markov(h, 2, l=2)):
        with pytest.raises(ValueError, match=r"l = 2 exceeds the relative degree: h\[1\] = 1"):
            make()
    # below the relative degree stays allowed (it gives a singular H: see the next test)
    assert LiftedPlant.from_markov([0.0, 0.0, 1.0, 0.5], 2, l=1).h_column[0] == 0.0


def test_ilc_problem_l_must_match_the_plant():
    plant = LiftedPlant.from_markov([0.0, 1.0, 0.5], 2)
    with pytest.raises(ValueError, match="l = 0 does not match the plant's relative degree l = 1"):
        ILCProblem(plant, np.ones(2), np.zeros(2), l=0)
    with pytest.raises(ValueError, match="dt must be a finite number > 0 or None, got '0.1'"):
        ILCProblem(plant, np.ones(2), np.zeros(2), l=1, dt="0.1")
    with pytest.raises(ValueError, match="t must be finite"):
        ILCProblem(plant, np.ones(2), np.zeros(2), l=1, t=[0.0, np.nan])


def test_non_finite_system_data_is_refused_where_it_would_propagate_silently():
    with pytest.raises(ValueError, match="A must be finite"):
        markov_parameters([[np.nan]], [1.0], [1.0], 0.0, n_terms=3)
    with pytest.raises(ValueError, match="h must be finite"):
        lifted_matrix([0.0, np.nan, 1.0], 2, l=1)
    with pytest.raises(ValueError, match="x0 must be finite"):
        free_response([[0.5]], None, [1.0], [np.nan], None, 3, 1)
    with pytest.raises(ValueError, match="w_other must be finite"):
        free_response([[0.5]], [1.0], [1.0], None, [0.0, np.inf, 0.0, 0.0], 3, 1)
    with pytest.raises(ValueError, match="B_seq must be finite"):
        lifted_matrix_ltv([[[0.5]]] * 3, [[np.nan]] * 3, [[1.0]] * 4, l=1)


def test_singular_h_where_an_inverse_is_needed():
    singular = LiftedPlant.from_markov([0.0, 0.0, 1.0, 0.5], 3, l=1)  # h_l = 0
    with pytest.raises(ValueError, match="H must be invertible and well conditioned.*condition number"):
        exact_lyapunov_solution(singular.dense(), -1.0)
    with pytest.raises(ValueError, match="H must be invertible for the exact solution"):
        exact_lyapunov_solution(singular.dense(), -1.0, max_condition=None)
    with pytest.raises(ValueError, match="H must be invertible"):
        AdaptivePOILC(1.0, lyapunov="exact").reset(singular)
    with pytest.raises(ValueError, match="H is singular or ill-conditioned"):
        ModelInverseILC().reset(LiftedPlant.from_dense(np.diag([1.0, 1e-17])))
    with pytest.raises(ValueError, match="H_model is singular"):
        multiplicative_uncertainty(np.eye(3), singular)
    with pytest.raises(ValueError, match=r"H_true has shape \(2, 2\) but H_model has shape \(3, 3\)"):
        multiplicative_uncertainty(np.eye(2), np.eye(3))


def test_multiplicative_uncertainty_of_dense_or_near_singular_models():
    Hm = np.array([[1.0, 1.0], [0.0, 1.0]])  # not lower triangular: the solve ignores the 1.0
    np.testing.assert_allclose(multiplicative_uncertainty(np.eye(2), Hm),  # today: returns 0
                               np.linalg.inv(Hm) - np.eye(2), atol=1e-14)
    with pytest.raises(ValueError, match="H_model is singular or ill-conditioned"):
        multiplicative_uncertainty(np.eye(2), np.diag([1.0, 1e-300]))  # today: Delta ~ 1e300


def test_run_trials_model_with_another_relative_degree():
    true = ILCProblem(LiftedPlant.from_markov([0.0, 1.0, 0.5, 0.2], 2), np.ones(2), np.zeros(2), 1)
    model = LiftedPlant.from_markov([1.0, 0.5, 0.2], 2, l=0)
    with pytest.raises(ValueError, match="relative degree"):
        run_trials(ClassicalPOILC(1.0), true, 2, model=model)


@pytest.mark.parametrize("value", [2.5, None, -1])
def test_gi_max_iter_is_validated(value):
    with pytest.raises(ValueError, match="gi_max_iter must be an integer >= 0"):
        AdaptivePOILC(1.0, lyapunov="gi_solve", gi_max_iter=value)


# =========================================================================== trials


def test_trial_divergence_names_trial_and_quantity_and_is_recorded():
    prob = problem(nmp_plant())
    with pytest.raises(TrialDivergenceError,
                       match=r"^Arimoto P-type: trial \d+ diverged, error norm \|\|e_\d+\|\| is "
                             r"[0-9.e+]+ > divergence_factor \* \|\|e_0\|\| = "):
        run_trials(ArimotoPType(-3.0), prob, 100)
    res = run_trials(ArimotoPType(-3.0), prob, 100, stop_on_divergence=False)
    j = res.diverged_at
    assert j is not None and res.table["trial"].iloc[-1] == j and len(res.table) == j + 1
    assert res.error_norms[-1] > 1e6 * res.error_norms[0]
    # non-finite: the offending row is kept
    res = run_trials(ArimotoPType(-1e300), prob, 5, stop_on_divergence=False, divergence_factor=1e308)
    assert not np.isfinite(res.error_norms[-1]) and res.diverged_at == len(res.table) - 1


def test_large_uncertainty_divergence_is_data_not_an_error():
    """Figure 7's point: with Delta = -1.2 I the true plant is -0.2 H and POILC on H diverges."""
    nominal = problem(nmp_plant(15))
    true = problem_with_true_plant(nominal, -1.2 * np.eye(15))
    alg = lambda: AdaptivePOILC(1e-4, lyapunov="exact")  # noqa: E731
    with pytest.raises(TrialDivergenceError, match="trial"):
        run_trials(alg(), true, 400, model=nominal.plant, divergence_factor=1e3)
    res = run_trials(alg(), true, 400, model=nominal.plant, divergence_factor=1e3,
                     stop_on_divergence=False)
    assert res.diverged_at is not None and res.error_norms[-1] > 1e3 * res.error_norms[0]


def test_gi_non_finite_residual_raises_or_is_recorded():
    F = np.full((3, 3), 1e308)  # finite entries, residual norm overflows
    with pytest.raises(GIDivergenceError, match=r"GI residual is inf at iteration 0 .*rescale F"):
        gi_solve(np.eye(3), np.eye(3), F)
    res = gi_solve(np.eye(3), np.eye(3), F, allow_unstable_mu=True)
    assert res.diverged and not res.converged and not np.isfinite(res.residual_history[-1])
    H = np.eye(3) + 0.3 * np.tril(np.ones((3, 3)), -1)
    res = gi_lyapunov_solve(H, -1.0, mu=1.5 * gi_lyapunov_bound(H), allow_unstable_mu=True,
                            max_iter=10_000, divergence_factor=1e6)
    assert res.diverged and res.residual_history[-1] > 1e6 * res.residual_history[0]
    assert np.all(np.diff(res.residual_history[5:]) > 0)  # recorded history: growing


def _unstable_adaptive(plant):
    return AdaptivePOILC(1e-3, mu=1.5 * gi_lyapunov_bound(plant.dense()), allow_unstable_mu=True)


def test_unstable_gi_step_inside_trials_raises_trial_divergence():
    plant = nmp_plant(20)
    with pytest.raises(TrialDivergenceError, match=r"trial \d+ diverged.*(lyapunov|alpha|non-finite)"):
        run_trials(_unstable_adaptive(plant), problem(plant), 3000)


def test_unstable_gi_step_inside_trials_is_recorded():
    plant = nmp_plant(20)
    res = run_trials(_unstable_adaptive(plant), problem(plant), 3000, stop_on_divergence=False)
    assert res.diverged_at is not None and res.diverged_at < 3000
    residual = res.table["lyapunov_residual"].to_numpy()
    assert residual[res.diverged_at - 1] > 1e3 * residual[1]  # the GI blow-up is in the data


# =========================================================================== scenario files


def _scenario_text():
    return SCENARIO_FILE.read_text()


def _sub(pattern, repl):
    def mutate(text):
        new, n = re.subn(pattern, repl, text, count=1, flags=re.M)
        assert n == 1, pattern
        return new
    return mutate


BAD_SCENARIOS = [
    ("file missing", None, "parameter file not found"),
    ("not TOML", lambda t: t + "= broken\n", "not valid TOML"),
    ("nested too deeply", lambda t: t + "deep = " + "[" * 5000 + "]" * 5000 + "\n",
     r": expected arrays and tables nested at most 32 deep, got 5000$"),  # bounded before the parser
    ("missing section", _sub(r"^\[fin_lqr\]$", "[fin_lq]"), r"\[fin_lq\]: unknown section; expected the sections: meta, sampling, command, "),
    ("missing key", _sub(r"^r_fin .*$", ""), r"\[fin_lqr\]\.r_fin: missing key"),
    ("unknown key", _sub(r"^p0 ", "p_0 = 1\np0 "), r"\[ilc\]\.p_0: unknown key; expected the keys: w, qd, qd_scales, mu_fraction, p0, n_trials$"),
    ("wrong type (float for int)", _sub(r"^n_draws .*$", "n_draws = 50.0"),
     r"\[uncertainty\]\.n_draws: expected a valid integer, got float 50\.0$"),
    ("wrong type (str for number)", _sub(r"w           = \{ value = 2\.5e-7", 'w = { value = "1e-4"'),
     r"\[ilc\]\.w: expected a valid number, got str '1e-4'$"),
    ("bool for int", _sub(r"^seed .*$", "seed = true"), r"\[uncertainty\]\.seed: expected a valid integer, got bool True$"),
    ("nan", _sub(r"dt      = \{ value = 0\.01", "dt = { value = nan"),
     r"\[sampling\]\.dt: expected a finite number, got nan"),
    ("inf", _sub(r"amplitude  = \{ value = 0\.005", "amplitude = { value = inf"),
     r"\[command\]\.amplitude: expected a finite number"),
    ("nan in a list", _sub(r"\[0\.5, 1\.0, 2\.0, 4\.0\]", "[0.5, nan]"),
     r"\[ilc\]\.qd_scales\[1\]: expected a finite number, got nan$"),
    ("negative w", _sub(r"w           = \{ value = 2\.5e-7", "w = { value = -1e-4"),
     r"\[ilc\]\.w: expected a value > 0, got -0\.0001"),
    ("mu_fraction at the bound", _sub(r"mu_fraction = \{ value = 0\.9", "mu_fraction = { value = 1.0"),
     r"\[ilc\]\.mu_fraction: expected a value in \(0, 1\), got 1\.0"),
    ("qd zero", _sub(r"qd          = \{ value = -1\.0", "qd = { value = 0.0"),
     r"\[ilc\]\.qd: expected a non-zero number"),
    ("bad choice", _sub(r'^p0          = "zero"', 'p0 = "ones"'), r"\[ilc\]\.p0: expected one of 'zero', 'identity'"),
    ("zero n_trials", _sub(r"^n_trials    = 200", "n_trials = 0"), r"\[ilc\]\.n_trials: expected an integer >= 1"),
    ("negative seed", _sub(r"^seed .*$", "seed = -1"), r"\[uncertainty\]\.seed: expected a value >= 0"),
    ("wrong unit", _sub(r'horizon = \{ value = 3\.0, unit = "s"', 'horizon = { value = 3.0, unit = "ms"'),
     r"\[sampling\]\.horizon\.unit: expected 's', got 'ms'$"),
    ("horizon below 5 dt", _sub(r"horizon = \{ value = 3\.0", "horizon = { value = 0.04"),
     r"\[sampling\]\.horizon: expected at least 5 samples"),
    ("too many samples", _sub(r"dt      = \{ value = 0\.01", "dt = { value = 1e-4"),
     r"\[sampling\]\.horizon: expected at most 20000 samples .*got horizon / dt = 30000"),
    ("dt below its range", _sub(r"dt      = \{ value = 0\.01", "dt = { value = 1e-6"),
     r"\[sampling\]\.dt: expected a plausible value in \[0\.0001, 0\.5\] s \(.*\), got 1e-06"),
    ("horizon not a multiple of dt", _sub(r"horizon = \{ value = 3\.0", "horizon = { value = 3.004"),
     r"\[sampling\]\.horizon: expected a whole number of samples dt \(horizon / dt = 300\.4"),
    ("command longer than horizon", _sub(r"hold_time  = \{ value = 1\.0", "hold_time = { value = 10.0"),
     r"\[command\]: start_time \+ 2 rise_time \+ hold_time must fit in the horizon"),
    ("zero amplitude", _sub(r"amplitude  = \{ value = 0\.005", "amplitude = { value = 0.0"),
     r"\[command\]\.amplitude: expected a non-zero value"),
    ("spread of 100 %", _sub(r"relative_spread = \{ value = 0\.1", "relative_spread = { value = 1.0"),
     r"\[uncertainty\]\.relative_spread: expected a value in \(0, 1\)"),
    ("empty vehicle_file", _sub(r"^vehicle_file = .*$", 'vehicle_file = ""'),
     r"\[meta\]\.vehicle_file: expected a non-empty string"),
    ("note not a string", _sub(r'r_fin        = \{ value = 1\.0, unit = "1/rad\^2",',
                               'r_fin = { value = 1.0, unit = "1/rad^2", note = 3,'),
     r"\[fin_lqr\]\.r_fin\.note: expected a valid string, got int 3$"),
]


@pytest.mark.parametrize("label, mutate, pattern", BAD_SCENARIOS, ids=[c[0] for c in BAD_SCENARIOS])
def test_bad_scenario_file_names_file_and_key(tmp_path, label, mutate, pattern):
    path = tmp_path / "scenario.toml"
    if mutate is not None:
        path.write_text(mutate(_scenario_text()))
    with pytest.raises(ParameterError, match=pattern) as info:
        load_scenario(path)
    assert str(info.value).startswith(str(path))


def test_deeply_nested_vehicle_file_is_a_parameter_error(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text(VEHICLE_FILE.read_text() + "x = " + "{a=" * 3000 + "1" + "}" * 3000 + "\n")
    with pytest.raises(ParameterError, match=re.escape(f"{path}: expected arrays and tables nested at most 32 deep, "
                                                       "got 3000")):  # counted in the text, before tomllib
        load_vehicle(path)


def test_shipped_files_still_load():
    scenario = load_scenario(SCENARIO_FILE)
    load_vehicle(scenario.vehicle_path(ROOT))
    assert json.dumps(scenario.uncertainty)  # plain data


def test_horizon_must_be_whole_number_of_samples():
    from supercav.vehicle.params import load_scenario, load_vehicle
    from supercav.vehicle.scenario import build_vehicle_ilc
    root = Path(__file__).resolve().parents[1]
    scenario = load_scenario(root / "data/scenarios/default.toml")
    vehicle = load_vehicle(scenario.vehicle_path(root))
    with pytest.raises(ValueError, match="not a whole number of samples"):
        build_vehicle_ilc(vehicle, "paper", scenario, horizon=1.234)
