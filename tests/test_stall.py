"""The fixed-point stall test (supercav.ilc.stall): a stall is a fixed point, not a level."""

import numpy as np
import pytest

from supercav.ilc.peers import GradientILC
from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.ilc.stall import (FIRST_ORDER_TOL, first_order_decrease, first_order_from_run, fixed_point_stall,
                                reachable_floor, run_stall)


def _problem(H, e0):
    return ILCProblem(LiftedPlant.from_dense(np.asarray(H, float)), np.asarray(e0, float), np.zeros(len(e0)), l=0)


def test_constructed_fixed_point_of_classical_poilc_stalls_below_any_level():
    # H + H^T = diag(2, -2) is indefinite; e = s (1, 1) has <e, H e> = 0 exactly, so alpha = 0 and e is a fixed
    # point of eq. (45) at any level s: a level test calls s = 1e-3 "no stall".
    H = np.diag([1.0, -1.0])
    for s in (1.0, 1e-3):
        res = run_trials(ClassicalPOILC(w=1e-12), _problem(H, [s, s]), 30)
        stall = run_stall(res, H)
        assert stall.stalled and stall.trial == 0
        assert stall.first_order <= FIRST_ORDER_TOL
        np.testing.assert_allclose(res.error_norms, res.error_norms[0], rtol=0, atol=1e-15 * s)


def test_slowly_converging_run_far_above_the_level_does_not_stall():
    # gradient ILC on a badly conditioned diagonal plant: ||e|| creeps down from 0.7 of its start
    H = np.diag([1.0, 1e-2])
    res = run_trials(GradientILC(beta=0.5), _problem(H, [1.0, 1.0]), 200)
    en = res.error_norms
    assert en[-1] > 0.6 * en[0] and np.all(np.diff(en) < 0)  # slow, steady, far above 1e-2
    assert not run_stall(res, H).stalled


def test_classical_poilc_converging_run_does_not_stall():
    H = np.array([[2.0, 0.0], [0.5, 2.0]])  # H + H^T positive definite: zero convergence
    res = run_trials(ClassicalPOILC(w=1e-12), _problem(H, [1.0, -0.4]), 100)
    assert res.error_norms[-1] < 1e-6 * res.error_norms[0] and not run_stall(res, H).stalled


def test_the_unreachable_floor_is_not_a_stall():
    # the second direction is outside the range of H: every method stops at ||e*|| = 0.5
    H = np.diag([1.0, 0.0])
    assert reachable_floor(H, [2.0, 0.5]) == pytest.approx(0.5, abs=1e-15)
    res = run_trials(GradientILC(beta=1.0), _problem(H, [2.0, 0.5]), 30)
    assert res.error_norms[-1] == pytest.approx(0.5, rel=1e-12)
    assert not run_stall(res, H).stalled
    # the same run judged without the floor is a fixed point
    assert run_stall(res, H, floor=0.0).stalled


def test_first_order_from_run_matches_the_update_direction_of_classical_poilc():
    rng = np.random.default_rng(1)
    H = np.tril(rng.normal(size=(6, 6))) + 3 * np.eye(6)
    res = run_trials(ClassicalPOILC(w=1e-9), _problem(H, rng.normal(size=6)), 5)
    direct = [first_order_decrease(e, H @ e) for e in res.e[:-1]]
    np.testing.assert_allclose(first_order_from_run(res.__class__(res.table.drop(columns=["first_order"], errors="ignore"),
                                                                  res.u, res.e, res.method), H), direct, rtol=1e-9)


def test_undecided_without_enough_following_trials_and_bad_input():
    assert not fixed_point_stall([1.0, 0.5, 0.5], [0.5, 0.0]).stalled  # 1 trial after j = 1: not enough
    with pytest.raises(ValueError, match="do not match"):
        fixed_point_stall([1.0, 0.5], [0.1, 0.2])
    with pytest.raises(ValueError, match="finite"):
        fixed_point_stall([1.0, np.nan], [0.1])


def test_run_stall_computes_the_floor_only_for_a_fixed_point():
    # the floor only removes candidates: without a fixed point above zero it is not needed (NaN)
    H = np.diag([1.0, 1e-2])
    slow = run_trials(GradientILC(beta=0.5), _problem(H, [1.0, 1.0]), 50)
    assert np.isnan(run_stall(slow, H).floor) and not run_stall(slow, H, floor=0.0).stalled
    Hs = np.diag([1.0, -1.0])
    fixed = run_trials(ClassicalPOILC(w=1e-12), _problem(Hs, [0.3, 0.3]), 20)
    lazy, explicit = run_stall(fixed, Hs), run_stall(fixed, Hs, floor=reachable_floor(Hs, fixed.e[0]))
    assert lazy == explicit and lazy.stalled and lazy.floor == pytest.approx(0.0, abs=1e-15)


def test_no_second_stall_definition_in_the_package():
    """In addition to the behavioural tests: the level test's names are gone from supercav/ and notebooks/."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    files = [*(root / "supercav").rglob("*.py"), *(root / "notebooks").glob("*.py")]
    hits = [f"{f.relative_to(root)}" for f in files
            if any(name in f.read_text(encoding="utf-8") for name in ("STALL_RATIO", "STALL_PROGRESS", "s3.stalls(",
                                                                       "section3.stalls", "def stalls("))]
    assert hits == []


# --------------------------------------------------------------------------------------
# eq. (46)'s strict decrease, from the closed form
# --------------------------------------------------------------------------------------
from supercav.ilc.stall import poilc_decrease, strict_decrease  # noqa: E402


def test_closed_form_decrease_equals_the_update_in_exact_arithmetic():
    # one classical trial: ||e||^2 - ||e - alpha g||^2 = X^2 (2w + ||g||^2) / (w + ||g||^2)^2, g = H e, checked
    # in exact rational arithmetic on the same double-precision inputs
    from fractions import Fraction as F

    rng = np.random.default_rng(3)
    H, e, w = np.tril(rng.normal(size=(5, 5))), rng.normal(size=5), 0.37
    g = H @ e
    E, G, W = [F(float(x)) for x in e], [F(float(x)) for x in g], F(w)
    X = sum(a * b for a, b in zip(E, G))
    alpha = X / (W + sum(b * b for b in G))
    direct = sum(a * a for a in E) - sum((a - alpha * b) ** 2 for a, b in zip(E, G))
    assert poilc_decrease(e, g, w) == pytest.approx(float(direct), rel=1e-13)
    assert poilc_decrease(e, np.zeros(5), w) == 0.0


def test_strict_decrease_counts_exact_fixed_points_and_the_trial_below_double_precision():
    # an exact fixed point: X_j = 0 on every trial, eq. (46)'s strict reading fails on all of them
    H = np.diag([1.0, -1.0])
    res = run_trials(ClassicalPOILC(w=1e-12), _problem(H, [1.0, 1.0]), 12)
    sd = strict_decrease(res, lambda j, e: H @ e, 1e-12)
    assert (sd.n_x_zero, sd.strict, sd.below_eps_from) == (12, False, 0)
    # a converging run: every decrease is visible, none below double precision
    H = np.array([[2.0, 0.0], [0.5, 2.0]])
    res = run_trials(ClassicalPOILC(w=1e-12), _problem(H, [1.0, -0.4]), 20)
    sd = strict_decrease(res, lambda j, e: H @ e, 1e-12)
    assert sd.strict and sd.below_eps_from is None and sd.rounding_changes == 0
    # the same rule on a slow creep whose decrease falls below eps ||e||^2: it says from which trial
    H = np.diag([1.0, -1.0 + 1e-9])
    res = run_trials(ClassicalPOILC(w=1e-12), _problem(H, [1.0, 1.0]), 30)
    sd = strict_decrease(res, lambda j, e: H @ e, 1e-12)
    assert sd.strict and sd.below_eps_from == 0 and sd.total_below_eps < 30 * np.finfo(float).eps
