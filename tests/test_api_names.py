"""One set of names across the plant files and the API (issue 32): ``qd`` / ``Qd``, ``mu_fraction`` /
``mu``, ``implementation="auto"`` as AdaptivePOILC's default, and ``n_trials`` bounded in the runner as
in the notebooks."""

from __future__ import annotations

import numpy as np
import pytest

from supercav.ilc import trials as ilc_trials
from supercav.ilc.peers import ArimotoPType
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials, run_trials_batch
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.ilc.plants import load_plant
from supercav.paths import repo_root
from supercav.studies import other_plants as op


def nmp_problem(N: int = 20) -> ILCProblem:
    """A plant with a zero at 1.2 (H + H^T indefinite): the case the adaptive method is for."""
    h = np.zeros(N + 1)
    h[1] = 1.0
    h[2:] = 0.5 ** np.arange(N - 1) * (0.5 - 1.2)
    plant = LiftedPlant.from_markov(h, N)
    return ILCProblem(plant, np.sin(np.linspace(0.0, np.pi, N)) ** 2, np.zeros(N), l=1)


@pytest.mark.parametrize("implementation", ["literal", "auto"])
def test_qd_is_an_alias_of_Qd(implementation):
    prob = nmp_problem()
    a = run_trials(AdaptivePOILC(1e-3, Qd=-2.0, implementation=implementation), prob, 15)
    b = run_trials(AdaptivePOILC(1e-3, qd=-2.0, implementation=implementation), prob, 15)
    np.testing.assert_array_equal(a.u, b.u)  # the same object: bit for bit
    c = run_trials(AdaptivePOILC(1e-3, implementation=implementation), prob, 15)  # default Q_d = -I
    d = run_trials(AdaptivePOILC(1e-3, qd=-1.0, implementation=implementation), prob, 15)
    np.testing.assert_array_equal(c.u, d.u)
    assert not np.array_equal(a.u, c.u)  # qd does act
    with pytest.raises(ValueError, match="give Qd or its alias qd"):
        AdaptivePOILC(1.0, Qd=-1.0, qd=-1.0)
    with pytest.raises(ValueError, match="Qd must be sign-definite"):
        AdaptivePOILC(1.0, qd=0.0)  # the alias is checked as Qd is


@pytest.mark.parametrize("implementation", ["literal", "auto"])
def test_mu_fraction_is_mu_over_the_bound_56(implementation):
    prob = nmp_problem()
    bound = gi_lyapunov_bound(prob.plant.dense())  # eq. (56)
    alg = AdaptivePOILC(1e-3, mu_fraction=0.5, implementation=implementation)
    res = run_trials(alg, prob, 15)
    assert alg.mu == pytest.approx(0.5 * bound, rel=1e-12) and alg.mu_bound == pytest.approx(bound, rel=1e-12)
    ref = run_trials(AdaptivePOILC(1e-3, mu=0.5 * bound, implementation=implementation), prob, 15)
    np.testing.assert_allclose(res.u, ref.u, rtol=1e-12, atol=1e-14 * np.abs(ref.u).max())
    default = AdaptivePOILC(1e-3, implementation=implementation)
    run_trials(default, prob, 1)
    assert default.mu_fraction == 0.9 and default.mu == pytest.approx(0.9 * bound, rel=1e-12)
    assert AdaptivePOILC(1e-3, mu=0.1).mu_fraction is None


def test_mu_fraction_checks():
    with pytest.raises(ValueError, match=r"give mu or mu_fraction .*not both; got mu = 0.1 and mu_fraction = 0.5"):
        AdaptivePOILC(1.0, mu=0.1, mu_fraction=0.5)
    for bad in (0.0, -0.5, np.nan, np.inf, "0.5", True):
        with pytest.raises(ValueError, match="mu_fraction must be a finite number > 0"):
            AdaptivePOILC(1.0, mu_fraction=bad)
    plant = nmp_problem().plant
    with pytest.raises(ValueError, match=r"mu must be in \(0, 1/lambda_max\(H H\^T\)\).*\(eq. 56\)"):
        AdaptivePOILC(1.0, mu_fraction=1.0).reset(plant)  # the bound itself is excluded
    alg = AdaptivePOILC(1.0, mu_fraction=1.5, allow_unstable_mu=True)
    alg.reset(plant)
    assert alg.mu == pytest.approx(1.5 * gi_lyapunov_bound(plant.dense()), rel=1e-12)


def test_mu_fraction_is_kept_by_update_model():
    prob = nmp_problem()
    alg = AdaptivePOILC(1e-3, mu_fraction=0.3, implementation="literal")
    alg.reset(prob.plant)
    other = LiftedPlant.from_dense(2.0 * prob.plant.dense())
    alg.update_model(other)
    assert alg.mu == pytest.approx(0.3 * gi_lyapunov_bound(other.dense()), rel=1e-12)


def test_a_plant_files_ilc_table_is_the_keyword_set():
    """AdaptivePOILC(w=, qd=, mu_fraction=) from a plant file gives notebook 10's adaptive run."""
    spec = load_plant(repo_root() / "data/plants/moore2006_tutorial.toml")
    setup = op.plant_setup(spec, horizon=40.0)
    ilc = {"w": spec.w, "qd": spec.qd, "mu_fraction": spec.mu_fraction}
    assert ilc == setup.ilc  # the file's [ilc] keys, as notebook 10 holds them
    notebook = next(m for m in op.plant_methods(setup) if m.name == "adaptive POILC (P0 = 0)")
    assert notebook.implementation == "literal"  # the committed results' path
    a = run_trials(notebook, setup.problem, 10)
    b = run_trials(AdaptivePOILC(**ilc, implementation="literal"), setup.problem, 10)
    np.testing.assert_array_equal(a.u, b.u)
    c = run_trials(AdaptivePOILC(**ilc), setup.problem, 10)  # the default: the exact fast path
    np.testing.assert_allclose(c.error_norms, a.error_norms, rtol=1e-9)


def test_adaptive_default_implementation_is_auto():
    alg = AdaptivePOILC(1.0)
    assert alg.implementation == "auto" == ClassicalPOILC(1.0).implementation
    alg.reset(nmp_problem().plant)
    assert alg.fast_state is not None and alg.P is None


BAD_TRIALS = [0, -1, 2.5, 5001, 10 ** 9, np.nan, np.inf, "5", None, True, [3]]


@pytest.mark.parametrize("n_trials", BAD_TRIALS, ids=repr)
def test_n_trials_bounded_in_the_api(n_trials):
    prob = nmp_problem(5)
    message = r"n_trials must be an integer in \[1, 5000\], got "
    with pytest.raises(ValueError, match=message):
        run_trials(ClassicalPOILC(1.0), prob, n_trials)
    with pytest.raises(ValueError, match=message):
        run_trials_batch([ClassicalPOILC(1.0), ClassicalPOILC(2.0)], prob, n_trials)


def test_n_trials_accepted_values():
    prob = nmp_problem(5)
    assert len(run_trials(ArimotoPType(0.5), prob, 1).error_norms) == 2
    assert len(run_trials(ArimotoPType(0.5), prob, np.int64(3)).error_norms) == 4
    assert len(run_trials(ArimotoPType(0.5), prob, 3.0).error_norms) == 4  # an integral float, as before
    res = run_trials(ArimotoPType(0.5), prob, ilc_trials.MAX_TRIALS, stop_on_divergence=False)
    assert res.diverged_at is None and len(res.error_norms) == ilc_trials.MAX_TRIALS + 1


def test_n_trials_bound_is_the_notebooks_and_scenario_files():
    from supercav.studies.notebook_params import NOTEBOOKS
    from supercav.vehicle.params import MAX_TRIALS

    assert ilc_trials.MAX_TRIALS == MAX_TRIALS == 5000
    bounds = []
    for nb in NOTEBOOKS:
        for name, field in nb.params.model_fields.items():
            if name.startswith("n_trials") or name.endswith("n_trials"):
                meta = {type(m).__name__: m for m in field.metadata}
                bounds.append(meta["Le"].le)
    assert bounds and max(bounds) == ilc_trials.MAX_TRIALS  # no notebook may ask the runner for more
