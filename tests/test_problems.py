"""A benchmark posed elsewhere (ControlSystems.jl ILC tutorial) runs unchanged."""

import control
import numpy as np
import pytest

from supercav.ilc.peers import NormOptimalILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.lifted import ILCProblem
from supercav.ilc.problems import double_mass_problem


@pytest.fixture(scope="module")
def problems():
    Gr, Gu, r, t = double_mass_problem(Jl=1.0)
    Gr_act, Gu_act, _, _ = double_mass_problem(Jl=1.5)
    return ILCProblem.from_systems(Gr, Gu, r), ILCProblem.from_systems(Gr_act, Gu_act, r), (Gr_act, r, t)


def test_lifted_problem_matches_simulation(problems):
    _, actual, (G, r, t) = problems
    u = np.sin(np.arange(actual.N) * 0.05)
    full = np.zeros_like(r)
    full[:u.size] = u
    y = control.forced_response(control.ss(G), T=t, U=r + full).outputs
    e_sim = r[actual.l:actual.l + actual.N] - y[actual.l:actual.l + actual.N]
    # the tutorial's closed loop is a 7th-order transfer function; two state-space realisations
    # of it agree to ~1e-8 relative, so compare at 1e-6 of the signal size
    np.testing.assert_allclose(actual.error(u), e_sim, rtol=0, atol=1e-6 * np.abs(e_sim).max())


@pytest.mark.parametrize("make", [lambda: NormOptimalILC(r_weight=1e-3), lambda: ClassicalPOILC(w=1e-3),
                                  lambda: AdaptivePOILC(w=1e-3)])
def test_methods_improve_on_the_actual_plant_with_a_wrong_model(problems, make):
    nominal, actual, _ = problems
    res = run_trials(make(), actual, 10, model=nominal.plant)
    en = res.error_norms
    assert en[-1] < en[0]  # no guarantee of monotone steps with a 50 % inertia error, but progress


def test_perfect_model_monotone(problems):
    nominal, _, _ = problems
    for alg in (ClassicalPOILC(w=1e-3), AdaptivePOILC(w=1e-3), NormOptimalILC(r_weight=1e-3)):
        en = run_trials(alg, nominal, 10).error_norms
        assert np.all(np.diff(en) <= 1e-12 * en[0]), alg.name
