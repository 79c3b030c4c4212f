"""A family of non-minimum-phase plants, each member by a stated formula (notebook 11).

* **continuous**, relative degree n in {1, 3}: ``G(s) = (1 - s / z) / (s / omega_b + 1)^(n + 1)``,
  bandwidth ``omega_b`` = :data:`BANDWIDTH_RAD_S`, right-half-plane zero ``z = ratio * omega_b`` with
  ``ratio`` over two decades (:data:`CONTINUOUS_RATIOS`), sampled with a zero-order hold at
  :data:`DT_S` (python-control): the zero maps to ``e^{z dt}`` and relative degree 3 adds the
  sampling zeros (one outside the unit circle near -3.7).
* **discrete**, relative degree 1: ``G(z) = (1 - p)^2 / (1 - rho) (z - rho) / (z - p)^2`` (DC gain 1,
  poles p = :data:`DISCRETE_POLE`), zero at ``rho`` in :data:`DISCRETE_RADII` (1.01 .. 4).

Each member at each horizon of ``N`` learnable samples; reference ``r(t) = sin^2(pi t / T)`` and the
reachable reference ``r = d + H u*`` (:func:`reachable_problem`). :func:`member_rows` gives per member
sigma_min / sigma_max (true value: extended precision below the double floor), the learnable fraction
and each method's trials to 1e-3 of the learnable part and its plateau.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd

from supercav.ilc.trials import run_trials
from supercav.report.tables import ROUNDING_BOUND, bounded_pair
from supercav.ilc.learnable import (DEFAULT_TARGET, default_rtol, learnable_split, needed_digits,
                                    relative_to_learnable, smallest_singular, trials_to_target, unlearnable_count)
from supercav.ilc.lifted import ILCProblem
from supercav.studies import tuning

__all__ = ["BANDWIDTH_RAD_S", "DT_S", "CONTINUOUS_RATIOS", "DISCRETE_RADII", "DISCRETE_POLE", "HORIZONS",
           "continuous_system", "discrete_system", "member_setup", "smooth_input", "reachable_problem",
           "true_sigma_ratio", "learnable_row", "FAMILY_METHODS", "member_rows", "family_members"]

BANDWIDTH_RAD_S = 2 * np.pi  # 1 Hz
DT_S = 0.01
CONTINUOUS_RATIOS = (0.1, 0.3, 1.0, 3.0, 10.0)  # z / omega_b: two decades
DISCRETE_RADII = (1.01, 1.1, 1.5, 2.0, 4.0)
DISCRETE_POLE = 0.8
HORIZONS = (40, 80, 160)  # learnable samples N
#: The methods run on each member (tuning.rule_methods labels).
FAMILY_METHODS = ("classical POILC", "adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)",
                  "Q-filtered P-type (band rule)", "gradient (1/||H||^2)", "norm-optimal (r = 0.01 ||H||^2)")


def continuous_system(ratio: float, rel_degree: int, dt: float = DT_S, bandwidth: float = BANDWIDTH_RAD_S):
    """ZOH sampling of ``(1 - s/z) / (s/omega_b + 1)^(n+1)``, z = ratio omega_b (module docstring)."""
    import control

    if rel_degree not in (1, 3):
        raise ValueError(f"rel_degree must be 1 or 3, got {rel_degree!r}")
    z = ratio * bandwidth
    den = np.poly1d([1.0 / bandwidth, 1.0]) ** (rel_degree + 1)
    return control.c2d(control.tf([-1.0 / z, 1.0], list(den.coeffs)), dt, method="zoh")


def discrete_system(rho: float, dt: float = DT_S, pole: float = DISCRETE_POLE):
    """``(1 - p)^2 / (1 - rho) (z - rho) / (z - p)^2`` (module docstring)."""
    import control

    k = (1 - pole) ** 2 / (1 - rho)
    return control.tf([k, -k * rho], [1.0, -2 * pole, pole * pole], dt)


def member_setup(kind: str, position: float, N: int) -> SimpleNamespace:
    """One member: ``kind`` in {"continuous_rd1", "continuous_rd3", "discrete"}, the zero's position, N samples."""
    if kind == "discrete":
        sys, zero = discrete_system(position), position
    elif kind in ("continuous_rd1", "continuous_rd3"):
        sys = continuous_system(position, int(kind[-1]))
        zero = float(np.exp(position * BANDWIDTH_RAD_S * DT_S))
    else:
        raise ValueError(f"kind must be continuous_rd1, continuous_rd3 or discrete, got {kind!r}")
    M = N  # samples 0 .. N; the relative degree l = 1 (ZOH: h_1 != 0) leaves N learnable samples
    t = np.arange(M + 1) * DT_S
    problem = ILCProblem.from_systems(None, sys, np.sin(np.pi * t / t[-1]) ** 2)
    name = f"{kind} ({'z/omega_b' if kind != 'discrete' else 'rho'} = {position:g}, N = {problem.N})"
    return SimpleNamespace(name=name, key=name, kind=kind, position=position, zero_radius=zero, system=sys,
                           problem=problem, H=problem.plant, dt=DT_S,
                           ilc={"w": 1e-8, "qd": -1.0, "mu_fraction": 0.9})


def smooth_input(N: int, scale: float = 1.0) -> np.ndarray:
    """``u*(k) = scale sin^2(pi k / (N - 1)) (1 + 0.5 sin(2 pi k / (N - 1)))``: smooth, zero at both ends."""
    x = np.arange(N) / max(N - 1, 1)
    return scale * np.sin(np.pi * x) ** 2 * (1.0 + 0.5 * np.sin(2 * np.pi * x))


def reachable_problem(problem: ILCProblem) -> ILCProblem:
    """The same plant with the reachable reference ``r = d + H u*`` (:func:`smooth_input`), ||H u*|| = ||r - d||."""
    u = smooth_input(problem.N)
    y = problem.plant.matvec(u)
    scale = np.linalg.norm(problem.r - problem.d) / np.linalg.norm(y)
    return ILCProblem(problem.plant, problem.d + scale * y, problem.d, problem.l, problem.dt, problem.t)


def true_sigma_ratio(setup, rtol: float | None = None) -> dict:
    """sigma_min / sigma_max of H: double precision, and in mpmath when it is below ``N eps`` (the floor).

    Returns ``sigma_ratio_double``, ``log10_sigma_ratio`` (true value), ``extended_precision`` (bool),
    ``digits``, ``n_below_floor`` (zeros with |z|^-N below the floor).
    """
    H = setup.H.dense()
    N = H.shape[0]
    s = np.linalg.svd(H, compute_uv=False)
    floor = default_rtol(N)
    zeros = np.asarray(setup.system.zeros())
    k = unlearnable_count(zeros, N, floor)
    if s[-1] > 1e3 * floor * s[0] or k == 0:
        return {**bounded_pair("sigma_ratio_double", s[-1] / s[0]), "log10_sigma_ratio": float(np.log10(s[-1] / s[0])),
                "extended_precision": False, "digits": 16, "n_below_floor": int(k)}
    digits = needed_digits(zeros, N, 1)  # the smallest one alone needs no separation from the others
    mp = smallest_singular(H, k=1, digits=digits)
    return {**bounded_pair("sigma_ratio_double", s[-1] / s[0]), "log10_sigma_ratio": float(mp.sigma_ratio_log10[0]),
            "extended_precision": True, "digits": digits, "n_below_floor": int(k)}


def learnable_row(setup, problem: ILCProblem, rtol: float | None = None) -> dict:
    """``||e*||``, the learnable fraction and the rank of the split for one problem on the set-up's H."""
    sp = learnable_split(setup.H, problem.r - problem.d, rtol)
    return {"e0_norm": float(np.linalg.norm(problem.r - problem.d)), "unlearnable_norm": sp.unlearnable_norm,
            "learnable_fraction": sp.learnable_fraction, "rank": sp.rank, "rtol": sp.rtol, "e_star": sp.e_star}


def member_rows(setup, n_trials: int, methods=FAMILY_METHODS, target: float = DEFAULT_TARGET) -> list[dict]:
    """Every method of ``methods`` on one member (both references): trials to 1e-3 of the learnable part, plateau."""
    sig = true_sigma_ratio(setup)
    rows = []
    for ref, problem in (("sin^2", setup.problem), ("reachable", reachable_problem(setup.problem))):
        lr = learnable_row(setup, problem)
        e_star = lr.pop("e_star")
        e0 = problem.r - problem.d
        probe = SimpleNamespace(**{**vars(setup), "problem": problem})
        for label, rule, alg in tuning.rule_methods(probe, e0):
            if label not in methods:
                continue
            res = run_trials(alg, problem, n_trials, stop_on_divergence=False)
            rel = relative_to_learnable(res.e, e_star)
            en = res.error_norms
            e0n = lr["e0_norm"]
            star = lr["unlearnable_norm"]
            vs = (abs(en[-1] - star) / star if star > ROUNDING_BOUND * e0n else np.nan)  # relative to noise: none
            rows.append({"kind": setup.kind, "position": setup.position, "zero_radius": setup.zero_radius,
                         "N": problem.N, "reference": ref, **sig, **{k: v for k, v in lr.items() if k != "unlearnable_norm"},
                         **bounded_pair("unlearnable_norm", star, e0n), "method": label, "rule": rule,
                         f"trials_to_{target:g}_learnable": trials_to_target(rel, target),
                         f"trials_to_{target:g}_e0": trials_to_target(en / en[0], target),
                         # rounding-level values as bounds (issue 32): their digits are one CPU's
                         **bounded_pair("final_ratio", en[-1] / en[0]),
                         **bounded_pair("final_learnable_ratio", rel[-1]),
                         **bounded_pair("plateau", en[-1], e0n), **bounded_pair("plateau_vs_unlearnable", vs),
                         "diverged_at": np.nan if res.diverged_at is None else int(res.diverged_at)})
    return rows


def family_members(horizons=HORIZONS, continuous_ratios=CONTINUOUS_RATIOS, discrete_radii=DISCRETE_RADII):
    """(kind, position, N) of every member, in table order."""
    out = []
    for N in horizons:
        for kind in ("continuous_rd1", "continuous_rd3"):
            out += [(kind, float(x), int(N)) for x in continuous_ratios]
        out += [("discrete", float(x), int(N)) for x in discrete_radii]
    return out


def family_table(n_trials: int, horizons=HORIZONS, continuous_ratios=CONTINUOUS_RATIOS,
                 discrete_radii=DISCRETE_RADII) -> pd.DataFrame:
    """:func:`member_rows` over :func:`family_members`."""
    rows = []
    for kind, pos, N in family_members(horizons, continuous_ratios, discrete_radii):
        rows += member_rows(member_setup(kind, pos, N), n_trials)
    return pd.DataFrame(rows)
