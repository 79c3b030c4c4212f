"""Notebook 08's study layer: long table, npz against the table, claims B, bad input (exit 2)."""

import numpy as np
import pandas as pd
import pytest

from supercav.studies.claims import BEYOND_CLAIMS, evaluate_beyond_claims
from supercav.paths import repo_root
from supercav.studies.nonlinear_vehicle import (LONG_COLUMNS, NONLINEAR_ROUNDING, RunSpec, check_study_parameters, floor_summary,
                                      long_rows, nominal_npz_arrays, run_specs, setups_at)
from supercav.vehicle.params import load_scenario, load_vehicle
from supercav.studies.notebook_params import NotebookParameterError, check_parameters, notebook
from supercav.report.tables import trimmed_above, write_npz

ROOT = repo_root()
SCENARIO = ROOT / "data/scenarios/default.toml"


@pytest.fixture(scope="module")
def small_study():
    scenario = load_scenario(SCENARIO)
    vehicle = load_vehicle(scenario.vehicle_path(ROOT))
    a = scenario.command["amplitude"]
    setups = setups_at(vehicle, scenario, ["paper", "consistent"], a)
    specs = [RunSpec(v, m, mod, "nominal", a, 1) for v in ("paper", "consistent")
             for m, mod in (("proposed", "lti"), ("norm-optimal", "ltv"), ("model-free gradient", "none"))]
    specs += [RunSpec("consistent", "proposed", "lti", "noise", 1e-3, 1, noise_sigma=1e-3),
              RunSpec("consistent", "proposed", "lti", "noise_qfilter", 1e-3, 1, noise_sigma=1e-3,
                      q_filter=True)]
    runs = run_specs(specs, setups, scenario.ilc, 4, r_weight=1e-4, q_cutoff_hz=5.0,
                     relinearize_every=2, alpha_bound=scenario.nonlinear["alpha_bound"])
    return scenario, setups, runs


def test_long_table_form_and_no_nan(small_study):
    _, setups, runs = small_study
    t = long_rows(runs)
    assert tuple(t.columns) == LONG_COLUMNS
    assert not t[["u_peak_rad", "saturated_fraction"]].isna().any().any()
    # an error norm is a value or, at rounding level, its bound (error_norm_below), never missing
    assert (t["error_norm"].isna() == t["error_norm_below"].notna()).all()
    paper = t[t.variant == "paper"]
    assert paper["diverged"].all() and (paper["trial"] == 0).all()  # the paper loop diverges at once
    cons = t[(t.variant == "consistent") & (t.condition == "nominal")]
    assert not cons["diverged"].any() and cons["trial"].max() == 4
    s = floor_summary(runs, setups["consistent"].problem.N)
    mf = s[(s.variant == "consistent") & (s.method == "model-free gradient")].iloc[0]
    assert mf["experiments"] > 2 * 4 + 1  # trials + one probe per update + the gain estimate


def test_npz_matches_table_error_norm(small_study, tmp_path):
    scenario, setups, runs = small_study
    t = long_rows(runs)
    for spec, res, _ in runs:
        if spec.method != "proposed" or spec.condition != "nominal":
            continue
        path = write_npz(tmp_path / f"nonlinear_{spec.variant}.npz",
                         **nominal_npz_arrays(setups[spec.variant], res, scenario.meta["vehicle_file"]))
        z = np.load(path)
        assert set(z.files) == {"t", "r_full", "x0", "delta_c", "delta_f", "q", "dt", "l", "vehicle_file"}
        l, N = int(z["l"]), setups[spec.variant].problem.N
        e = z["r_full"][l:l + N] - z["q"][l:l + N]
        row = t[(t.variant == spec.variant) & (t.method == "proposed") & (t.condition == "nominal")].iloc[-1]
        # the table keeps the digits above the rounding level (NONLINEAR_ROUNDING ||e_0||): the same digits
        limit = NONLINEAR_ROUNDING * res.error_norms[0]
        assert np.isclose(trimmed_above(np.linalg.norm(e[np.isfinite(e)]), limit), row["error_norm"],
                          rtol=1e-12, atol=0)
        assert z["delta_c"].shape == (z["t"].size - 1,) and z["x0"].shape == (2,)


def test_beyond_claims_from_summary(small_study, tmp_path):
    _, setups, runs = small_study
    floor_summary(runs, setups["consistent"].problem.N).to_csv(tmp_path / "nonlinear_summary.csv", index=False)
    d = evaluate_beyond_claims(tmp_path)
    assert list(d["claim_id"]) == [c.claim_id for c in BEYOND_CLAIMS]
    b1 = d[d.claim_id == "B1"].iloc[0]
    assert b1["verdict_paper"] == "not testable" and "domain" in b1["evidence_paper"]  # trial 0 left it
    assert b1["verdict_consistent"] in ("holds", "fails")
    assert (evaluate_beyond_claims(tmp_path / "none")["verdict_consistent"] == "not evaluated").all()


@pytest.mark.parametrize("kw, name", [
    ({"noise_sigmas": [-1e-3], "q_cutoff_hz": 5.0, "relinearize_every": 1}, "noise_sigmas"),
    ({"noise_sigmas": [float("nan")], "q_cutoff_hz": 5.0, "relinearize_every": 1}, "noise_sigmas"),
    ({"noise_sigmas": [1e-3], "q_cutoff_hz": 50.0, "relinearize_every": 1}, "q_cutoff_hz"),
    ({"noise_sigmas": [1e-3], "q_cutoff_hz": 5.0, "relinearize_every": 0}, "relinearize_every"),
])
def test_check_study_parameters(kw, name):
    with pytest.raises(ValueError, match=name):
        check_study_parameters(dt=0.01, **kw)


def _refused(values):
    """The message of notebook 08's pre-run check (what reproduce and the notebook run) for ``values``."""
    with pytest.raises(NotebookParameterError) as info:
        check_parameters(notebook("08_nonlinear"), values)
    assert "\n" not in str(info.value)
    return str(info.value)


@pytest.mark.parametrize("override, name", [
    ({"noise_sigmas": [0.001, -0.01]}, "noise_sigmas"),
    ({"q_cutoff_hz": 50.0}, "q_cutoff_hz"),
    ({"q_cutoff_hz": 80.0}, "q_cutoff_hz"),
    ({"relinearize_every": 0}, "relinearize_every"),
])
def test_bad_parameters_are_refused_naming_them(override, name):
    assert f"notebook 08_nonlinear: parameter '{name}'" in _refused(override)


@pytest.mark.parametrize("key", ["delta_c_max", "delta_c_rate_max", "sigma_q"])
def test_bad_scenario_limits_are_refused(tmp_path, key):
    text = SCENARIO.read_text()
    lines = [ln if not ln.startswith(key + " ") else ln.replace("value = ", "value = -", 1)
             for ln in text.splitlines()]
    bad = tmp_path / "bad.toml"
    bad.write_text("\n".join(lines).replace('vehicle_file = "data/', f'vehicle_file = "{ROOT}/data/'))
    message = _refused({"scenario_file": str(bad)})
    assert "parameter 'scenario_file'" in message and str(bad) in message and key in message


def test_cutoff_is_checked_against_the_given_scenario_dt(tmp_path):
    """dt = 0.05 s (Nyquist 10 Hz): a 12 Hz cutoff, valid for the default dt, is refused naming
    the parameter and the scenario; 5 Hz passes the check."""
    text = SCENARIO.read_text().replace('vehicle_file = "data/', f'vehicle_file = "{ROOT}/data/')
    coarse = tmp_path / "coarse.toml"
    coarse.write_text(text.replace("dt      = { value = 0.01,", "dt      = { value = 0.05,", 1))
    assert load_scenario(coarse).sampling["dt"] == 0.05
    message = _refused({"scenario_file": str(coarse), "q_cutoff_hz": 12.0})
    assert "q_cutoff_hz" in message and "coarse.toml" in message and "(0, 10)" in message
    values = {"scenario_file": str(coarse), "noise_sigmas": [1e-3], "q_cutoff_hz": 5.0,
              "relinearize_every": 5, "n_trials": 10, "n_trials_conditions": 10, "seeds": [1],
              "variants": ["consistent"], "large_amplitude": 0.075, "norm_optimal_r": 1e-4}
    check_parameters(notebook("08_nonlinear"), values)  # below Nyquist: no error
