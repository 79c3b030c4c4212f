"""The mathematics behind notebook 05's corrected Proposition 1 (claim P1c), on the vehicle's channels.

These were the asserts of the notebook's last cell; ``supercav.studies.case2.corrected_proposition1``
computes the tables, and these tests check what the tables rest on: the bracket of radii is ordered,
the certified radius at trial 1 is sigma_min / sigma_max and is the minimum where the proof says so,
the rank-one radius is exact, the committed counterexamples re-run to what the sweeps recorded, and
a plant that changes between trials stays inside the bounds of the input term.
"""

import numpy as np
import pandas as pd
import pytest

from supercav.studies import case2
from supercav.studies import prop1_radius as p1
from supercav.studies import sweep_report as sr
from supercav.studies.sweep_tasks import prop1_delta_spec
from supercav.studies.uncertainty import (DeltaSpec, nominal_channel, run_under_delta, search_rows_from_sweeps,
                                          spectral_norm)
from supercav.vehicle.params import load_scenario
from supercav.vehicle.scenario import build_vehicle_ilc

from conftest import ROOT

VARIANTS = ("paper", "consistent")
SWEEPS = ROOT / "reports" / "sweeps"
SEARCH_SWEEPS = ("prop1_shift", "prop1_random", "prop1_lti", "prop1_worst", "case2_n300", "case2_n2000")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "data/scenarios/default.toml")


@pytest.fixture(scope="module")
def n_small(scenario):
    return int(dict(scenario.uncertainty)["n_trials_small"])


@pytest.fixture(scope="module")
def channels(vehicle, scenario):
    return {v: nominal_channel(build_vehicle_ilc(vehicle, v, scenario), dict(scenario.ilc)) for v in VARIANTS}


@pytest.fixture(scope="module")
def radius(channels, n_small):
    return {v: p1.radius_table(ch, n_small) for v, ch in channels.items()}


@pytest.fixture(scope="module")
def search():
    return search_rows_from_sweeps({name: sr.read_results(SWEEPS, name) for name in SEARCH_SWEEPS})


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_bracket_of_radii_is_ordered_on_every_trial(radius, variant):
    """(ii) r_cert(t) <= exact unstructured one-step radius <= exact causal one-step radius, every trial."""
    R = radius[variant]
    ordered = case2.bracket_ordered(R)
    assert ordered.all(), np.nonzero(~ordered)[0] + 1
    broken = {**R, "r_cert": R["r_unstructured_exact"] * 1.01}  # a certificate above the exact radius
    assert not case2.bracket_ordered(broken).any()


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_certified_radius_of_trial_one_is_the_singular_value_ratio(channels, radius, variant):
    """kappa_1 = (sigma_max / sigma_min)^2, so r_cert(1) = 1 / sqrt(kappa_1) = sigma_min / sigma_max."""
    s = channels[variant].gi.s
    assert radius[variant]["r_cert"][0] == pytest.approx(s[-1] / s[0], rel=1e-12)


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_smallest_certified_radius_is_at_trial_one_where_it_is_proved(channels, radius, variant):
    """Where ``rcert_minimum_case`` names a proof (both variants here), min_t r_cert is at trial 1."""
    ch = channels[variant]
    case = p1.rcert_minimum_case(ch.gi.s, ch.mu)
    assert case, "the proof's condition should hold on the vehicle's channels"
    assert int(np.argmin(radius[variant]["r_cert"])) == 0


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("factor, rises", [(1.001, True), (0.999, False)])
def test_the_rank_one_radius_of_trial_one_is_exact(channels, radius, variant, factor, rises):
    """The rank-one worst case just above the unstructured radius of trial 1 rises there; just below, not."""
    level = factor * float(radius[variant]["r_unstructured_exact"][0])
    run = run_under_delta(channels[variant], DeltaSpec("worst_rank_one", level, (("per_trial", True),)), 1)
    assert (run["error_norms"][1] > run["error_norms"][0]) == rises


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_smallest_fixed_causal_counterexample_rebuilds_and_rises_where_the_sweep_says(channels, variant):
    """(iii) The ``prop1_adversarial`` sweep's smallest counterexample: rebuilt, it is lower-triangular,
    has the recorded norm and its run from trial 1 first rises at the recorded trial."""
    adv = sr.read_results(SWEEPS, "prop1_adversarial")
    adv = adv[(adv.variant == variant) & adv.found.astype(bool)]
    fixed = case2.fixed_causal_counterexample(channels[variant], adv)
    best = fixed["best"]
    assert best is not None and fixed["top"] == float(adv["delta_norm"].min())
    if best["condition"] == "lti_fir":
        pytest.skip("an FIR counterexample is not rebuilt as a matrix")
    D = fixed["delta"]
    assert not np.any(np.triu(D, 1))
    assert spectral_norm(D) == pytest.approx(float(best["delta_norm"]), abs=1e-9)
    assert p1.first_rise(fixed["norms"]) == int(best["first_rise_trial"]) > 0
    assert fixed["top"] < 1 and fixed["top"] >= float(p1.radius_table(channels[variant], 1)["r_cert"][0])


def test_first_rise_finds_the_first_rise_beyond_rounding():
    assert p1.first_rise(np.array([1.0, 0.5, 0.6, 0.7])) == 2
    assert p1.first_rise(np.array([1.0, 0.5, 0.5 * (1 + 1e-14)])) == -1
    assert p1.first_rise(np.array([1.0, 0.9, 0.8])) == -1


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_gain_step_between_trials_stays_inside_the_bounds_of_the_input_term(channels, radius, n_small, variant):
    """i - 1 <= ||e_t0|| / ||e_(t0-1)|| <= 1 + i at the switch, and the incremental recursion does not rise."""
    rows = pd.DataFrame(p1.gain_step_rows(channels[variant], radius[variant]["r_cert"],
                                          [t for t in case2.SWITCH_TRIALS if t < n_small], n_small))
    assert len(rows) == 2 * len(case2.SWITCH_TRIALS)
    assert (rows["lower_bound"] <= rows["ratio_at_switch"]).all() and (rows["ratio_at_switch"] <= rows["upper_bound"]).all()
    assert (rows["incremental_ratio_at_switch"] <= 1).all()


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_slowest_causal_run_reruns_to_the_sweeps_final_ratio_and_keeps_converging(channels, search, variant):
    """C9: the slowest causal run below ||Delta|| = 1, re-run 4x as long, passes the sweep's final ratio at
    the sweep's last trial (to 1e-9) and is lower at the end."""
    slow = case2.slowest_causal_run(channels[variant], search[search.variant == variant], prop1_delta_spec)
    n, norms = slow["sweep_trials"], slow["long_norms"]
    assert slow["row"] is not None and norms.size == 4 * n + 1
    assert norms[n] / norms[0] == pytest.approx(float(slow["row"]["final_ratio"]), rel=1e-9)
    assert norms[-1] < norms[n]


def test_the_committed_summary_row_records_the_checks():
    """The row claim P1c reads: every bracket row ordered, no certified rise, none after a switch."""
    t = pd.read_csv(ROOT / "reports" / "tables" / "prop1_radius_summary.csv")
    assert set(t.variant) == set(VARIANTS)
    assert (t.bracket_rows == t.bracket_rows_ordered).all() and (t.bracket_rows == t.n_trials).all()
    assert (t.verification_rises_certified == 0).all() and (t.sweep_rises_below_rcert == 0).all()
    assert (t.after_switch_rises_certified == 0).all() and (t.r_cert_min_trial == 1).all()
    assert (t.causal_counterexample > t.r_cert_min).all()
