"""The one-step radius of a multiplicative model error (supercav.studies.speed_robustness)."""

import numpy as np
import pandas as pd
import pytest

from supercav.ilc.peers import GradientILC, NormOptimalILC
from supercav.ilc.trials import run_trials
from supercav.studies import nmp_family as nf
from supercav.studies.prop1_radius import unstructured_radius
from supercav.studies.speed_robustness import one_step_radii, pareto_front, rank_one_delta


@pytest.mark.parametrize("alg", [GradientILC(), NormOptimalILC(r_weight=1e-2)], ids=["gradient", "norm-optimal"])
def test_rank_one_radius_at_one_plus_minus_1e_6(alg):
    s = nf.member_setup("discrete", 1.5, 40)
    H = s.H.dense()
    res = run_trials(alg, s.problem, 3)
    radii = one_step_radii(H, res.u, res.e)
    for j in range(3):
        e, g = res.e[j], H @ (res.u[j + 1] - res.u[j])
        assert radii[j] > 0
        assert radii[j] == pytest.approx(unstructured_radius(e, g, 1.0), rel=1e-12)  # P1c's, with alpha = 1
        for factor, rises in ((1 + 1e-6, True), (1 - 1e-6, False)):
            D = rank_one_delta(e, g, factor * radii[j])
            assert np.linalg.norm(D, 2) == pytest.approx(factor * radii[j], rel=1e-12)
            e_next = e - (np.eye(H.shape[0]) + D) @ g  # the plant (I + Delta) H
            assert (np.linalg.norm(e_next) > np.linalg.norm(e)) == rises


def test_a_random_delta_of_the_radius_never_makes_the_trial_rise():
    s = nf.member_setup("discrete", 1.5, 40)
    H = s.H.dense()
    res = run_trials(GradientILC(), s.problem, 1)
    e, g = res.e[0], H @ (res.u[1] - res.u[0])
    r = one_step_radii(H, res.u, res.e)[0]
    rng = np.random.default_rng(0)
    for _ in range(50):
        D = rng.standard_normal(H.shape)
        D *= r / np.linalg.norm(D, 2)
        assert np.linalg.norm(e - (np.eye(H.shape[0]) + D) @ g) <= np.linalg.norm(e) * (1 + 1e-12)


def test_pareto_front():
    df = pd.DataFrame({"trials_to_0.001": [5, 10, 3, np.nan, 5], "radius_min": [0.5, 0.9, 0.1, 2.0, 0.4]})
    assert pareto_front(df).tolist() == [True, True, True, False, False]


@pytest.mark.parametrize("plant", ["double_mass", "owens_chu2010_discrete_nmp"])
def test_named_setups_are_notebook_10s(plant):
    from supercav.ilc.plants import load_plant
    from supercav.paths import repo_root
    from supercav.studies import other_plants as op
    from supercav.studies.fair_comparison import named_setup

    ours = named_setup(plant)
    theirs = op.reference_setup() if plant == "double_mass" else op.plant_setup(
        load_plant(repo_root() / "data" / "plants" / f"{plant}.toml"))
    np.testing.assert_array_equal(ours.H.dense(), theirs.H.dense())
    np.testing.assert_array_equal(ours.problem.r - ours.problem.d, theirs.problem.r - theirs.problem.d)
    assert ours.key == theirs.key and ours.dt == theirs.dt and ours.ilc == theirs.ilc


def test_committed_sweep_row_against_a_direct_run():
    """A row of reports/sweeps/speed_robustness is what a direct run gives (moore2006, gradient, k = 1)."""
    from supercav.ilc.learnable import learnable_split
    from supercav.paths import repo_root
    from supercav.studies import tuning
    from supercav.studies.fair_comparison import front_table, named_setup, tuned_table
    from supercav.studies.speed_robustness import run_row
    from supercav.studies.sweep_report import read_results

    results = read_results(repo_root() / "reports" / "sweeps", "speed_robustness")
    front = front_table(results)
    row = front[(front["plant"] == "moore2006_tutorial") & (front["method"] == "gradient (beta = k/||H||^2)")
                & (front["tuning"] == 1.0)].iloc[0]
    s = named_setup("moore2006_tutorial")
    e0 = s.problem.r - s.problem.d
    (alg,) = [a for m, _, k, a in tuning.method_grid(s, e0) if m.startswith("gradient") and k == 1.0]
    fresh = run_row(s, row["method"], "beta ||H||^2", 1.0, alg, learnable_split(s.H, e0).e_star, 200)
    assert fresh["trials_to_0.001"] == row["trials_to_1e-3"]
    assert fresh["radius_trial_1"] == pytest.approx(row["radius_trial_1"], rel=1e-9)
    assert fresh["radius_min"] == pytest.approx(row["radius_min"], rel=1e-9)
    # every plant has exactly one rule member per method, and the Pareto points reach the target
    assert (front.groupby(["plant", "method"])["rule_member"].sum() == 1).all()
    assert front.loc[front["pareto"], "trials_to_1e-3"].notna().all()
    assert set(tuned_table(front)["plant"]) == set(front["plant"])
