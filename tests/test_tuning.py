"""Peers tuned by a stated rule (supercav.studies.tuning): the P-type band rule against a direct run."""

import numpy as np
import pytest

from supercav.ilc.peers import ArimotoPType, QFilteredILC
from supercav.ilc.trials import run_trials
from supercav.ilc.plants import load_plant
from supercav.paths import repo_root
from supercav.studies import other_plants as op
from supercav.studies import tuning


@pytest.fixture(scope="module")
def robot():
    return op.plant_setup(load_plant(repo_root() / "data/plants/longman2000_robot_joint.toml"))


def _run(setup, gamma, cutoff_hz, n=200):
    inner = ArimotoPType(gamma)
    alg = inner if cutoff_hz is None else QFilteredILC(inner, cutoff_hz, setup.dt)
    return run_trials(alg, setup.problem, n, stop_on_divergence=False)


def test_band_margin_against_a_pure_gain():
    assert tuning.band_margin([2.0], 0.25, None, 0.01) == pytest.approx(0.5)
    assert tuning.band_margin([2.0], 1.5, None, 0.01) == pytest.approx(2.0)


def test_the_band_rule_against_a_direct_run(robot):
    h = robot.H.dense()[:, 0]
    rule = tuning.ptype_rule(h, robot.dt, filtered=True, H=robot.H)
    assert rule.accepted and rule.margin <= 1 - tuning.BAND_MARGIN
    res = _run(robot, rule.gamma, rule.cutoff_hz)
    du = np.linalg.norm(np.diff(res.u, axis=0), axis=1)
    assert res.diverged_at is None and res.error_norms.max() <= res.error_norms[0]
    assert du[-1] < 1e-3 * du[0]  # u_j converges
    assert np.all(du[1:] <= du[:-1] * (1 + 1e-6))  # monotonically
    # a member the rule rejects: gamma = 0.5 / G(1) at 0.2 x Nyquist (notebook 10's cutoff)
    bad_gamma, bad_cutoff = 0.5 / tuning.dc_gain(h), 0.2 * 0.5 / robot.dt
    assert tuning.band_margin(h, bad_gamma, bad_cutoff, robot.dt) > 1
    bad = _run(robot, bad_gamma, bad_cutoff)
    assert bad.error_norms[-1] > 10 * bad.error_norms[0]  # it grows


def test_unfiltered_rule_rejects_and_the_family_verdict():
    # G = 1 - 1.5 q^-1 (a zero at 1.5): |1 - gamma G| >= 1 somewhere for every gamma = k / G(1) of the family
    rule = tuning.ptype_rule([1.0, -1.5], 0.01, filtered=False)
    assert not rule.accepted
    assert tuning.family_verdict([False, False]) == "diverges (every member)"
    assert tuning.family_verdict([False, True]) == "converges"
    assert tuning.family_verdict([False, False], [True, False]) == "no member converges in the trials run"
