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
from supercav.ilc.algorithms import (
    AdaptivePOILC,
    ArimotoPType,
    ClassicalPOILC,
    ModelInverseILC,
    TrialDivergenceError,
    run_trials,
)
from supercav.ilc.lifted import (
    ILCProblem,
    LiftedPlant,
    free_response,
    lifted_matrix,
    lifted_matrix_ltv,
    markov_parameters,
)
from supercav.runner.nbparams import (
    NotebookParameterError,
    ParamSpec,
    check_overrides,
    notebook_parameter_names,
    register_spec,
    validate_parameters,
)
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILE = ROOT / "data" / "scenarios" / "default.toml"
VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"


from conftest import Capture  # noqa: E402  (shared log collector)


def nmp_plant(N=12):
    """(z - 1.1) / ((z - 0.6)(z - 0.3)): relative degree 1, H + H^T indefinite."""
    import control

    return LiftedPlant.from_system(
        control.tf([1.0, -1.1], np.polymul([1.0, -0.6], [1.0, -0.3]), 1.0), N)


def problem(plant):
    return ILCProblem(plant, r=np.sin(np.linspace(0, 3, plant.N)), d=np.zeros(plant.N),
                      l=plant.l or 0)


# =========================================================================== papermill


def _papermill(notebook, parameters, tmp_path):
    from papermill.exceptions import PapermillExecutionError

    with pytest.raises(PapermillExecutionError) as info:
        rp._execute_notebook(ROOT / "notebooks" / notebook, tmp_path / "executed.ipynb",
                             {"out_dir": str(tmp_path / "out"), **parameters}, ROOT)
    return info.value


@pytest.mark.notebook
def test_papermill_unknown_parameter_is_an_error_not_a_warning(tmp_path, caplog):
    exc = _papermill("07_claims.ipynb", {"out_dri": "/tmp/x"}, tmp_path)
    assert "Passed unknown parameter: out_dri" in caplog.text  # papermill alone only warns
    assert exc.ename == "NotebookParameterError"
    assert exc.evalue.startswith("unknown parameter 'out_dri' for notebook 07_claims; allowed: out_dir")
    assert not (tmp_path / "out").exists()  # stopped before anything was written


@pytest.mark.notebook
def test_papermill_wrong_type_and_out_of_range(tmp_path):
    exc = _papermill("07_claims.ipynb", {"out_dir": 5}, tmp_path)
    assert exc.ename == "NotebookParameterError"
    assert exc.evalue == "parameter 'out_dir' for notebook 07_claims: expected str, got int 5"
    exc = _papermill("01_model.ipynb", {"dt": -1}, tmp_path)
    assert exc.ename == "NotebookParameterError"
    assert "parameter 'dt' for notebook 01_model: expected a value in [0.0001, 0.5], got -1" \
        in exc.evalue


@pytest.fixture
def no_execution(monkeypatch):
    def fail(*args):
        raise AssertionError("a notebook was executed")

    monkeypatch.setattr(rp, "_execute_notebook", fail)


def _reproduce(tmp_path, **kwargs):
    err = Capture()
    code = rp.reproduce(tmp_path / "reports", log=Capture(), error_log=err, **kwargs)
    assert not (tmp_path / "reports").exists()
    assert not list(tmp_path.glob(rp.STAGING_PREFIX + "*"))
    return code, err.text


def _corrupt(path, tmp_path, old, new, name=None):
    text = path.read_text()
    assert old in text, old
    target = tmp_path / (name or path.name)
    target.write_text(text.replace(old, new))
    return target


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ({"dt": -1}, "parameter 'dt' for notebook 01_model: expected a value in [0.0001, 0.5], got -1"),
        ({"dt": "0.01"}, "parameter 'dt' for notebook 01_model: expected float (or int), got str"),
        ({"dt": float("nan")}, "parameter 'dt' for notebook 01_model: expected finite numbers"),
        ({"dtt": 0.01}, "unknown parameter 'dtt' for notebook 01_model"),
        ({"variant": "printed"}, "parameter 'variant' for notebook 01_model: expected one of 'paper'"),
        ({"vehicle_file": "data/vehicles/nope.toml"}, "parameter 'vehicle_file' for notebook 01_model: "
                                                      "expected an existing path"),
    ],
)
def test_reproduce_only_01_bad_override_exits_2_before_running(tmp_path, no_execution, overrides,
                                                              expected):
    code, err = _reproduce(tmp_path, only="01", parameters={"01_model": overrides})
    assert code == 2
    assert err.startswith("error: notebook 01_model: ") and expected in err


def test_reproduce_bad_vehicle_file_exits_2_naming_file_and_key(tmp_path, no_execution):
    bad = _corrupt(VEHICLE_FILE, tmp_path, "mass              = { value = 22.7004950635679",
                   "mass              = { value = -22.7")
    code, err = _reproduce(tmp_path, only="01", parameters={"01_model": {"vehicle_file": str(bad)}})
    assert code == 2
    assert "notebook 01_model: parameter 'vehicle_file':" in err
    assert f"{bad} [vehicle].mass: expected a value > 0, got -22.7" in err


def test_reproduce_bad_scenario_and_bad_vehicle_named_by_scenario_exit_2(tmp_path, no_execution):
    bad = _corrupt(SCENARIO_FILE, tmp_path, "n_trials    = 200", "n_trials    = 2.5")
    code, err = _reproduce(tmp_path, only="04", parameters={"04_case1": {"scenario_file": str(bad)}})
    assert code == 2
    assert f"parameter 'scenario_file': {bad} [ilc].n_trials: expected an integer, got float 2.5" in err
    vehicle = _corrupt(VEHICLE_FILE, tmp_path, 'unit = "m/s"', 'unit = "km/h"')
    scenario = _corrupt(SCENARIO_FILE, tmp_path, 'vehicle_file = "data/vehicles/dzielski_kurdila.toml"',
                        f'vehicle_file = "{vehicle}"', name="s2.toml")
    code, err = _reproduce(tmp_path, only="05", parameters={"05_case2": {"scenario_file": str(scenario)}})
    assert code == 2
    assert f"{scenario} [meta].vehicle_file names an invalid vehicle file: {vehicle} [vehicle].speed: " \
           'unit must be "m/s", got "km/h"' in err


def test_reproduce_parameters_for_unknown_notebook_and_corrupt_notebook_file(tmp_path, no_execution):
    code, err = _reproduce(tmp_path, parameters={"04_case": {"n_trials": 3}})
    assert code == 2 and "parameters given for unknown notebook(s) ['04_case']" in err
    broken = tmp_path / "broken.ipynb"
    broken.write_text('{"cells": [')
    code, err = _reproduce(tmp_path, notebooks=[rp.NotebookSpec("x", broken, "07_claims")])
    assert code == 2 and f"{broken}: not a readable notebook" in err


def test_nbparams_non_finite_floats_and_raising_checks_are_parameter_errors():
    def fragile(v):  # a check that raises on values it does not expect
        return None if len(set(v)) == len(v) else "distinct items"

    register_spec("t_hardening", [ParamSpec("gain", float, 1.0), ParamSpec("items", list, [1], fragile)])
    for value in (float("inf"), float("-inf"), float("nan")):
        with pytest.raises(NotebookParameterError, match="parameter 'gain' .*expected finite numbers"):
            check_overrides("t_hardening", {"gain": value})
    with pytest.raises(NotebookParameterError, match="parameter 'items' .*expected finite numbers"):
        validate_parameters({"items": [1.0, float("nan")]}, "t_hardening")
    with pytest.raises(NotebookParameterError,
                       match=r"parameter 'items' .*the check raised TypeError: unhashable type"):
        validate_parameters({"items": [{"a": 1}]}, "t_hardening")


def test_notebook_parameter_names_of_non_notebooks(tmp_path):
    for text in ("not json", "[1, 2]", '{"cells": {}}'):
        path = tmp_path / "x.ipynb"
        path.write_text(text)
        with pytest.raises(NotebookParameterError, match=re.escape(str(path))):
            notebook_parameter_names(path)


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
     r"not valid TOML \(nested too deeply"),
    ("missing section", _sub(r"^\[fin_lqr\]$", "[fin_lq]"), r"unknown section \[fin_lq\]"),
    ("missing key", _sub(r"^r_fin .*$", ""), r"\[fin_lqr\]\.r_fin: missing key"),
    ("unknown key", _sub(r"^p0 ", "p_0 = 1\np0 "), r"\[ilc\]: unknown key 'p_0'"),
    ("wrong type (float for int)", _sub(r"^n_draws .*$", "n_draws = 50.0"),
     r"\[uncertainty\]\.n_draws: expected an integer, got float 50\.0"),
    ("wrong type (str for number)", _sub(r"w           = \{ value = 2\.5e-7", 'w = { value = "1e-4"'),
     r"\[ilc\]\.w: expected a number, got str"),
    ("bool for int", _sub(r"^seed .*$", "seed = true"), r"\[uncertainty\]\.seed: expected an integer, got bool"),
    ("nan", _sub(r"dt      = \{ value = 0\.01", "dt = { value = nan"),
     r"\[sampling\]\.dt: expected a finite number, got nan"),
    ("inf", _sub(r"amplitude  = \{ value = 0\.005", "amplitude = { value = inf"),
     r"\[command\]\.amplitude: expected a finite number"),
    ("nan in a list", _sub(r"\[0\.5, 1\.0, 2\.0, 4\.0\]", "[0.5, nan]"),
     r"\[ilc\]\.qd_scales: expected finite numbers"),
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
     r'\[sampling\]\.horizon: unit must be "s", got "ms"'),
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
     r"\[fin_lqr\]\.r_fin: 'note' must be a string, got int 3"),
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
    with pytest.raises(ParameterError, match=re.escape(f"{path}: not valid TOML")):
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
