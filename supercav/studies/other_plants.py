"""Beyond the vehicle (notebook 10): the paper's method and its peers on other plants from the ILC literature.

For each plant of ``data/plants/*.toml`` (:mod:`supercav.ilc.plants`) and the minimum-phase reference
(the double-mass benchmark of :mod:`supercav.ilc.problems`): classical POILC (eq. (44)), the paper's
adaptive POILC (eqs. (48)-(54), one GI step per trial, the literal dense GI step)
with P_0 = 0 and P_0 = I, and the peers of notebook 02 (Arimoto P-type, gradient, norm-optimal,
model inverse) plus a zero-phase Q-filtered P-type law. A method that cannot be set up on a plant
(an H too ill-conditioned to invert) is a row "not applicable" with the reason.

:func:`plant_rows` describes each plant (zeros, definiteness of H + H^T, sigma_min / sigma_max of H,
which is the certified radius r_cert(1) = 1 / sqrt(kappa_1) of the corrected Proposition 1 at trial 1:
with P_0 = 0 the mode gains of H P_1 are q mu sigma_i^2, so kappa_1 = (sigma_max / sigma_min)^2; below
the double-precision floor N eps it is written as that bound, with its true value from extended
precision, :func:`true_r_cert`) and its provenance (``[meta].provenance`` of the plant file).
:func:`horizon_rows` gives r_cert(1) and the model inverse's applicability per (plant, horizon), the
cases over which claims O5 and O6 are judged.
:func:`stall_search` runs classical POILC over the plants and several horizons. The claims rows O1, ...
read these tables: :mod:`supercav.studies.claims.other_plants`.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import scipy.linalg

from supercav.ilc.peers import ArimotoPType, ModelInverseILC, NormOptimalILC, QFilteredILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.ilc.lifted import ILCProblem
from supercav.ilc.plants import PlantSpec, plant_problem, plant_system
from supercav.ilc.stall import reachable_floor, run_stall
from supercav.report.tables import (Columns, BOUND_SUFFIX, ROUNDING_BOUND, digits_fixed, ratios_above, round_significant,
                                    significant, trimmed_above)
from supercav.studies import section3 as s3

__all__ = ["PLANT_METHODS", "PLANTS", "PLANT_HORIZONS", "PLANT_PENALTY", "REFERENCE", "REFERENCE_PROVENANCE", "reference_setup", "plant_setup", "plant_methods", "run_plant",
           "plant_rows", "true_r_cert", "horizon_rows", "merged_zeros", "model_inverse_refusal",
           "worst_ratio_above", "fixed_digits", "penalty_rows", "figure_ratios", "horizon_cases", "stall_search", "STALL_COLUMNS", "TABLES"]

REFERENCE = "double_mass (reference, minimum phase)"
#: The double mass's ``provenance`` (the plant files state theirs in ``[meta].provenance``).
REFERENCE_PROVENANCE = ("secondary: the double-mass benchmark of the ControlSystems.jl ILC tutorial, as re-coded "
                        "in supercav/ilc/problems.py")
#: Horizon of the double-mass reference (s): pi instead of the tutorial's 3 pi keeps N = 157.
REFERENCE_HORIZON = np.pi
#: Norm-optimal weight r relative to ||H||_2^2 (chosen: the plants' gains differ by orders of magnitude).
NORM_OPTIMAL_R_REL = 1e-2
#: Q-filter cutoff as a fraction of the Nyquist frequency (chosen).
Q_CUTOFF_FRACTION = 0.2
ARIMOTO_FRACTION = 0.5
#: The input unit of every plant of notebook 10: the plant files and the double mass give u without a unit.
INPUT_UNIT = "-"
#: The fraction of ||e_0|| that counts as converged (the issue's 1e-3).
TARGET = 1e-3
TABLES = ("other_plants", "other_plants_methods", "other_plants_stalls", "other_plants_horizons")


def reference_setup(horizon: float = REFERENCE_HORIZON, w: float = 1e-6, qd: float = -1.0,
                    mu_fraction: float = 0.9) -> SimpleNamespace:
    """The double-mass benchmark (:func:`supercav.ilc.problems.double_mass_problem`) as a set-up.

    ``w``, ``qd``, ``mu_fraction`` are chosen like the plant files' (w small against ||H e_0||^2).
    """
    from supercav.ilc.problems import double_mass_problem

    G_r, G_u, r, _ = double_mass_problem(T=horizon)
    problem = ILCProblem.from_systems(G_r, G_u, r)
    return SimpleNamespace(name=REFERENCE, key="double_mass", domain="discrete (closed loop, ZOH)",
                           source="ControlSystems.jl ILC tutorial (supercav/ilc/problems.py)",
                           provenance=REFERENCE_PROVENANCE, system=G_u,
                           problem=problem, H=problem.plant,
                           dt=problem.dt, ilc={"w": w, "qd": qd, "mu_fraction": mu_fraction})


def plant_setup(spec: PlantSpec, horizon: float | None = None) -> SimpleNamespace:
    """A plant file as the set-up the methods take (``H``, ``problem``, ``dt``, ``ilc``)."""
    problem = plant_problem(spec, horizon)
    return SimpleNamespace(name=spec.name, key=spec.name, source=spec.source, provenance=spec.provenance,
                           domain=spec.domain,
                           system=plant_system(spec), problem=problem, H=problem.plant, dt=spec.dt,
                           ilc={"w": spec.w, "qd": spec.qd, "mu_fraction": spec.mu_fraction})


def plant_methods(setup) -> list:
    """The methods, configured for one plant, as in notebook 02 (fresh objects, in table order)."""
    ilc, H = setup.ilc, setup.H
    mu = ilc["mu_fraction"] * gi_lyapunov_bound(H.dense())  # eq. (56)
    gamma = s3.arimoto_gain(H, ARIMOTO_FRACTION)
    cutoff = Q_CUTOFF_FRACTION * 0.5 / setup.dt
    q_filtered = QFilteredILC(ArimotoPType(gamma), cutoff, setup.dt)
    q_filtered.name = f"Q-filtered P-type (cutoff {Q_CUTOFF_FRACTION:g} x Nyquist)"
    return [ClassicalPOILC(w=ilc["w"], name="classical POILC"),
            *(AdaptivePOILC(w=ilc["w"], Qd=ilc["qd"], mu=mu, P0=p0, name=f"adaptive POILC (P0 = {label})",
                            implementation="literal")  # the committed results' path
              for p0, label in (("zero", "0"), ("identity", "I"))),
            ArimotoPType(gamma, name=f"Arimoto P-type ({ARIMOTO_FRACTION:g}/h_l)"), *s3.gradient_methods(setup),
            NormOptimalILC(r_weight=NORM_OPTIMAL_R_REL * H.norm2() ** 2,
                           name=f"norm-optimal (r = {NORM_OPTIMAL_R_REL:g} ||H||^2)"),
            ModelInverseILC(), q_filtered]


#: Columns of ``tables/other_plants_methods.csv`` (notebook 10: :func:`run_plant`'s tables; claims O3, O4, O6, O7).
PLANT_METHODS = Columns((
    "plant", "method", "e_0", "e_1", "e_1_below", "e_2", "e_2_below", "e_5", "e_5_below", "e_10", "e_10_below",
    "e_20", "e_20_below", "e_50", "e_50_below", "e_100", "e_100_below", "e_200", "e_200_below", "trials_to_0.1",
    "trials_to_0.01", "trials_to_0.001", "worst_ratio", "rises_beyond_rounding", "final_ratio", "final_ratio_below", "u_peak", "u_energy",
    "u_unit", "trials_run", "diverged_at", "worst_ratio_above_floor", "monotone", "final_sym_rayleigh",
    "applicable", "not_applicable_reason", "stalls"), table="other_plants_methods")


def run_plant(setup, n_trials: int) -> tuple[pd.DataFrame, dict]:
    """Every method on one plant for ``n_trials`` (perfect model, u_0 = 0).

    Returns
    -------
    table : DataFrame
        :func:`supercav.studies.section3.comparison_table`'s columns (its ``u_peak_rad`` and
        ``u_energy_rad2_s``, the vehicle's names, as ``u_peak`` = max |u| and ``u_energy`` = sum u^2 dt
        with ``u_unit`` the plant's input unit, :data:`INPUT_UNIT`: u_energy is in u_unit^2 s), plus ``applicable``,
        ``not_applicable_reason`` (a method whose set-up raises ValueError, e.g. cond(H) beyond
        ModelInverseILC's limit: its numbers are NaN) and ``stalls`` (the fixed-point test
        :func:`supercav.ilc.stall.run_stall`; false for a run that diverged).
    runs : dict
        method -> TrialResult (applicable methods only).
    """
    methods, runs, reasons = plant_methods(setup), {}, {}
    for alg in methods:
        try:
            runs[alg.name] = run_trials(alg, setup.problem, n_trials, stop_on_divergence=False)
        except ValueError as exc:  # the model inverse's message: with the true cond(H), not rounding noise
            reasons[alg.name] = (model_inverse_refusal(setup, METHODS_INVERSE_REASON)
                                 if isinstance(alg, ModelInverseILC) else str(exc))
    table = s3.comparison_table(runs, setup.dt).set_index("method").reindex([m.name for m in methods]).reset_index()
    # the plants' inputs are not the vehicle's cavitator angle in rad: unit-neutral names, the unit beside them
    table = table.rename(columns={"u_peak_rad": "u_peak", "u_energy_rad2_s": "u_energy"})
    table.insert(table.columns.get_loc("u_energy") + 1, "u_unit", getattr(setup, "input_unit", INPUT_UNIT))
    table.insert(0, "plant", setup.name)
    table["applicable"] = table["method"].isin(list(runs))
    table["not_applicable_reason"] = [reasons.get(m, "") for m in table["method"]]
    floor = reachable_floor(setup.H, setup.problem.error(np.zeros(setup.problem.N)))  # ||e*||, every run's e_0
    table["stalls"] = [(runs[m].diverged_at is None and run_stall(runs[m], setup.H, floor).stalled)
                       if m in runs else np.nan for m in table["method"]]
    table["final_sym_rayleigh"] = np.round(table["final_sym_rayleigh"], s3.RAYLEIGH_DECIMALS) + 0.0  # as notebook 02
    for name, level in (("worst_ratio", ROUNDING_BOUND), ("worst_ratio_above_floor", MONOTONE_FLOOR)):
        # over the pairs of trials both above the level, to the digits above it (not into the noise)
        table[name] = [worst_ratio_above(runs[m].error_norms, level) if m in runs else np.nan
                       for m in table["method"]]
    return fixed_digits(table, METHODS_DIGITS), runs


def worst_ratio_above(en, level: float) -> float:
    """max ||e_j+1|| / ||e_j|| over the consecutive pairs of trials whose both norms are above ``level``
    ||e_0|| (a ratio with a noise value is noise: the Moore tutorial's Arimoto run ended at 2e-16 ||e_0||,
    and the ratio into that noise differed by 1.5e-4 between the kernel families), each ratio to the digits
    its smaller norm keeps above the level (:func:`supercav.report.tables.ratios_above`); NaN if none."""
    r = ratios_above(np.asarray(en, dtype=float), level * float(en[0]))
    return float(np.max(r)) if r.size else np.nan


def fixed_digits(table: pd.DataFrame, digits: int, bound_digits: int = 3) -> pd.DataFrame:
    """``table`` with its float columns to ``digits`` significant digits and its bounds (``*_below``) to
    ``bound_digits`` (:data:`BOUND_DIGITS`): the digits that OpenBLAS's kernel families agree on (docs/reproducibility.md)."""
    floats = [c for c in table.columns if table[c].dtype.kind == "f"]
    out = round_significant(table, [c for c in floats if not c.endswith(BOUND_SUFFIX)], digits)
    return round_significant(out, [c for c in floats if c.endswith(BOUND_SUFFIX)], bound_digits)


#: Computed zeros closer than this (relative to max(1, |z|)) are one multiple zero: the zeros of a
#: double root are only about sqrt(eps) accurate (the Moore tutorial's double discrete zero 0.9802
#: came out as 0.9802 +- 1.1e-6 under OpenBLAS's Haswell kernels and 0.9802 +- 8e-7j under its
#: Sandybridge ones), while their mean is accurate to rounding.
ZERO_MERGE_TOLERANCE = 1e-5


def merged_zeros(zeros, tol: float = ZERO_MERGE_TOLERANCE) -> np.ndarray:
    """``zeros`` with each cluster of computed zeros within ``tol`` max(1, |z|) of one another replaced
    by its mean, repeated by the cluster's size (the multiplicity), and imaginary parts below
    ``tol`` max(1, |z|) dropped; sorted by descending modulus, then real part.

    Examples
    --------
    >>> merged_zeros([0.9802 + 8e-7j, 0.9802 - 8e-7j, -0.7]).tolist()
    [(0.9802+0j), (0.9802+0j), (-0.7+0j)]
    """
    z = np.asarray(zeros, dtype=complex).ravel()
    left, out = list(range(z.size)), []
    while left:
        i = left.pop(0)
        near = [j for j in left if abs(z[j] - z[i]) <= tol * max(1.0, abs(z[i]))]
        left = [j for j in left if j not in near]
        mean = complex(np.mean(z[[i, *near]]))
        if abs(mean.imag) <= tol * max(1.0, abs(mean)):
            mean = complex(mean.real, 0.0)
        out += [mean] * (1 + len(near))
    return np.array(sorted(out, key=lambda w: (-abs(w), w.real, -w.imag)), dtype=complex)


def _zeros_text(zeros) -> str:
    return ", ".join(f"{z.real:.4g}" if z.imag == 0 else f"{z.real:.4g}{z.imag:+.4g}j"
                     for z in merged_zeros(zeros))


def singular_values(setup) -> np.ndarray:
    """The singular values of the set-up's lifted H, descending."""
    return scipy.linalg.svdvals(setup.H.dense())


#: Significant digits of the plants' spectra (``other_plants``: eigenvalues of H + H^T, singular values,
#: r_cert(1) and its true value; ``other_plants_horizons``): OpenBLAS's Haswell and Sandybridge kernels
#: gave values differing by up to 9.3e-10 relative (sigma_max, r_cert(1) of the Moore tutorial; H itself
#: comes from a matrix exponential, docs/reproducibility.md).
SPECTRUM_DIGITS = digits_fixed(9.3e-10)
#: Decimals of ``log10_r_cert_trial1_true`` from extended precision (the kernels move H, and with it the
#: true value, by up to 1.4e-11 relative).
LOG10_DECIMALS = digits_fixed(4e-10)
#: Significant digits (and decimals of its log10) of a sigma_min / sigma_max that double precision resolves
#: but only just (within a few decades of the floor N eps: 1.96e-10 on the discrete plant at 1 s moved by
#: 5.1e-8 relative, its log10 by 2.2e-8 between the two kernel families).
DOUBLE_RATIO_DIGITS = digits_fixed(5.14e-8)
#: Significant digits of ``other_plants_methods``' norms, ratios and input sizes: the double-mass reference's
#: lifted problem itself differs between the kernel families by 1.9e-9 relative (its e_0), and its
#: diverging Arimoto run's input energy by 1.2e-8 (the largest difference measured).
METHODS_DIGITS = digits_fixed(1.23e-8)
#: Significant digits of ``other_plants_stalls``' ``classical_final_ratio`` (2.1e-9 measured) and
#: ``floor_ratio`` (the reachable floor ||e*|| / ||e_0|| through a rank-truncated pseudo-inverse:
#: 1.8e-7 measured on the Freeman facility at 4 s).
CLASSICAL_FINAL_DIGITS, FLOOR_RATIO_DIGITS = digits_fixed(2.11e-9), digits_fixed(1.8e-7)
#: Significant digits of ``other_plants_penalty``'s w, w_rel and final_ratio (3.9e-8 measured), and of its
#: ``final_rho`` one more: the discrete plant's error-scaled adaptive run ends at rho = 0.00267225 within
#: 1e-10 of a 5-digit rounding boundary (0.0026722499 under one kernel family, 0.0026722500 under the
#: other), and 4 digits would write the Freeman facility's rho = 0.99902 as 0.9990; at 6 digits none of
#: the 72 rows flips (measured; the margin is only 26 there).
PENALTY_DIGITS = digits_fixed(3.87e-8)
PENALTY_RHO_DIGITS = PENALTY_DIGITS + 1
#: ``worst_ratio_above_floor``'s relative floor (:func:`supercav.studies.section3.comparison_table`'s).
MONOTONE_FLOOR = 1e-10
#: Significant digits of a rounding bound (``*_below``: 1e-13 ||e_0||, whose e_0 carries the kernels' digits).
BOUND_DIGITS = 3
#: The columns of ``other_plants`` rounded to :data:`SPECTRUM_DIGITS`.
SPECTRUM_COLUMNS = ("eig_min", "eig_max", "sigma_max", "sigma_min", "sigma_min_below", "r_cert_trial1",
                    "r_cert_trial1_below", "r_cert_trial1_true")

#: r_cert(1) within this factor of the double-precision floor N eps (or below it) is computed in extended precision.
EXTENDED_PRECISION_MARGIN = 1e3
#: :func:`true_r_cert`'s extended-precision results by the SHA-256 of H's bytes (notebook 10 asks twice per plant).
_TRUE_R_CERT: dict = {}


def true_r_cert(setup) -> dict:
    """r_cert(1) = sigma_min / sigma_max of the set-up's H, its true value.

    Double precision where it resolves it (above :data:`EXTENDED_PRECISION_MARGIN` times the floor
    ``N eps``); else in extended precision (mpmath block inverse iteration on H^-T H^-1,
    :func:`supercav.ilc.learnable.smallest_singular`, at :func:`~supercav.ilc.learnable.needed_digits`
    digits; computed once per H). The test is on the double-precision value itself, not on the zeros
    alone: with a small first Markov parameter h_l (a sampled relative-degree-3 plant) sigma_min falls
    below the floor before ``|z|^-N`` does.

    The value is rounded to the digits the kernels fix: from extended precision
    :data:`SPECTRUM_DIGITS` significant digits and :data:`LOG10_DECIMALS` decimals of its log10, in
    double precision :data:`DOUBLE_RATIO_DIGITS` of both.

    Returns
    -------
    dict
        ``r_cert_trial1_true`` (float; 0.0 only below the double range, ~1e-308: then read the log10),
        ``log10_r_cert_trial1_true``, ``r_cert_trial1_true_from`` ("double" or "mpmath, D digits").
    """
    import hashlib

    from supercav.ilc.learnable import needed_digits, smallest_singular

    H = setup.H.dense()
    key = hashlib.sha256(np.ascontiguousarray(H).tobytes()).hexdigest()  # the same H: the same answer
    if key in _TRUE_R_CERT:
        return dict(_TRUE_R_CERT[key])
    sv = singular_values(setup)
    ratio = float(sv[-1] / sv[0])
    if ratio > EXTENDED_PRECISION_MARGIN * sv.size * np.finfo(float).eps:
        return {"r_cert_trial1_true": significant(ratio, DOUBLE_RATIO_DIGITS),
                "log10_r_cert_trial1_true": round(float(np.log10(ratio)), DOUBLE_RATIO_DIGITS),
                "r_cert_trial1_true_from": "double"}
    digits = needed_digits(np.asarray(setup.system.zeros()), sv.size, 1)
    log10 = float(smallest_singular(H, k=1, digits=digits).sigma_ratio_log10[0])
    _TRUE_R_CERT[key] = {"r_cert_trial1_true": significant(float(10.0 ** log10), SPECTRUM_DIGITS),
                         "log10_r_cert_trial1_true": round(log10, LOG10_DECIMALS),
                         "r_cert_trial1_true_from": f"mpmath, {digits} digits"}
    return dict(_TRUE_R_CERT[key])


#: Columns of ``tables/other_plants.csv`` (:func:`plant_rows` without its ``source``; claims O5, O6).
PLANTS = Columns((
    "plant", "domain", "dt_s", "N", "relative_degree_l", "discrete_zeros", "zeros_outside_unit_circle",
    "n_positive", "n_negative", "eig_min", "eig_max", "H+H^T", "sigma_max", "sigma_min", "sigma_min_below",
    "sigma_min_at_rounding_level", "r_cert_trial1", "r_cert_trial1_below", "r_cert_trial1_true",
    "log10_r_cert_trial1_true", "r_cert_trial1_true_from", "provenance"), table="other_plants")


def plant_rows(setups) -> pd.DataFrame:
    """One row per plant: provenance, N, l, discrete zeros, H + H^T, sigma_min / sigma_max = r_cert(1).

    A sigma_min below N eps sigma_max is rounding noise: it is written as that bound (columns
    ``sigma_min_below`` and ``r_cert_trial1_below``, the values left empty) with
    ``sigma_min_at_rounding_level`` true; ``r_cert_trial1_true`` is its true value
    (:func:`true_r_cert`: extended precision there). ``provenance``: how far the model was checked
    (:data:`supercav.ilc.plants.PROVENANCE_KINDS`, then the short citation).
    """
    rows = []
    for s in setups:
        H = s.H.dense()
        ev = scipy.linalg.eigvalsh(H + H.T)
        sv = singular_values(s)
        zeros = np.asarray(s.system.zeros())
        floor = sv[0] * sv.size * np.finfo(float).eps  # below it sigma_min is rounding noise
        rows.append({"plant": s.name, "domain": s.domain, "dt_s": float(s.dt), "N": s.problem.N,
                     "relative_degree_l": s.problem.l, "discrete_zeros": _zeros_text(zeros),
                     "zeros_outside_unit_circle": int(np.sum(np.abs(zeros) > 1.0)),
                     "n_positive": int(np.sum(ev > 0)), "n_negative": int(np.sum(ev < 0)),
                     "eig_min": float(ev[0]), "eig_max": float(ev[-1]),
                     "H+H^T": "indefinite" if ev[0] < 0 < ev[-1] else "definite",
                     "sigma_max": float(sv[0]), "sigma_min": float(max(sv[-1], floor)),
                     "sigma_min_at_rounding_level": bool(sv[-1] <= floor),
                     "r_cert_trial1": float(max(sv[-1], floor) / sv[0]), **true_r_cert(s),
                     "provenance": s.provenance, "source": s.source})
    table = pd.DataFrame(rows)
    noise = table["sigma_min_at_rounding_level"].astype(bool)
    for c in ("sigma_min", "r_cert_trial1"):  # the bound, not one CPU's digits of sigma_min
        table.insert(table.columns.get_loc(c) + 1, c + "_below", table[c].where(noise))
        table[c] = table[c].where(~noise)
    table = round_significant(table, SPECTRUM_COLUMNS, SPECTRUM_DIGITS)  # the digits the kernels fix
    return round_significant(table, ["r_cert_trial1"], DOUBLE_RATIO_DIGITS)  # as its true value's


def model_inverse_refusal(setup, template: str = "cond(H) = {cond:.3g} (true value) exceeds "
                                                "max_condition = {max_condition:g}") -> str:
    """Why :class:`~supercav.ilc.peers.ModelInverseILC` does not set up on the set-up's H, or "" if it does.

    The model inverse refuses cond(H) above its ``max_condition``; its own message quotes cond(H) in
    double precision, which beyond 1/eps is rounding noise (7.6e21 under OpenBLAS's Haswell kernels,
    8.1e20 under its Sandybridge ones for the same H), so the reason (``template``, with ``cond`` and
    ``max_condition``) quotes the true value 1 / r_cert(1) (:func:`true_r_cert`).
    """
    inverse = ModelInverseILC()
    try:
        inverse.reset(setup.H)
        return ""
    except ValueError:
        cond = 10.0 ** -true_r_cert(setup)["log10_r_cert_trial1_true"]
        return template.format(cond=cond, max_condition=inverse.max_condition)


#: ``not_applicable_reason`` of the model inverse in ``other_plants_methods`` (its own message, with the true cond(H)).
METHODS_INVERSE_REASON = ("H is ill-conditioned: condition number {cond:.3g} (true value, extended precision) "
                          "exceeds max_condition = {max_condition:.3g}")


#: Columns of ``tables/other_plants_horizons.csv`` (:func:`horizon_rows`; claims O5, O6 and their regions).
PLANT_HORIZONS = Columns((
    "plant", "horizon_s", "N", "zeros_outside_unit_circle", "largest_zero_modulus", "r_cert_trial1",
    "r_cert_trial1_below", "r_cert_trial1_true", "log10_r_cert_trial1_true", "r_cert_trial1_true_from",
    "cond_H_true", "certifies_0.001", "model_inverse_applicable", "model_inverse_reason"), table="other_plants_horizons")


def horizon_rows(setups_by_horizon) -> pd.DataFrame:
    """Claims O5 and O6 per (plant, horizon): r_cert(1) (bound and true value) and the model inverse.

    ``setups_by_horizon``: iterable of (horizon_s, set-up) (:func:`horizon_cases`). Per case:
    ``r_cert_trial1`` = sigma_min / sigma_max in double precision, or below the floor ``N eps`` the
    bound ``r_cert_trial1_below`` with the true value ``r_cert_trial1_true`` (:func:`true_r_cert`);
    ``cond_H_true`` = 1 / r_cert_trial1_true (the 2-norm condition number); ``certifies_1e-3``:
    r_cert(1) >= :data:`TARGET` (true value); ``model_inverse_applicable``: whether
    :class:`~supercav.ilc.algorithms.ModelInverseILC` sets up on H (it refuses cond(H) > 1e12, computed
    in double precision), with its reason when not (the true cond(H): the double-precision one is
    rounding noise there).
    """
    rows = []
    for horizon, s in setups_by_horizon:
        sv = singular_values(s)
        N = sv.size
        zeros = np.asarray(s.system.zeros())
        floor = N * np.finfo(float).eps
        ratio = float(sv[-1] / sv[0])
        true = true_r_cert(s)
        reason = model_inverse_refusal(s)
        applicable = not reason
        rows.append({"plant": s.name, "horizon_s": float(horizon), "N": N,
                     "zeros_outside_unit_circle": int(np.sum(np.abs(zeros) > 1.0)),
                     "largest_zero_modulus": significant(float(np.max(np.abs(merged_zeros(zeros)), initial=0.0)),
                                                         SPECTRUM_DIGITS),
                     "r_cert_trial1": np.nan if ratio <= floor else significant(ratio, DOUBLE_RATIO_DIGITS),
                     "r_cert_trial1_below": float(f"{floor:.3g}") if ratio <= floor else np.nan, **true,
                     "cond_H_true": significant(float(10.0 ** -true["log10_r_cert_trial1_true"]),
                                                DOUBLE_RATIO_DIGITS),
                     f"certifies_{TARGET:g}": bool(true["log10_r_cert_trial1_true"] >= np.log10(TARGET)),
                     "model_inverse_applicable": applicable, "model_inverse_reason": reason})
    return pd.DataFrame(rows)


#: Columns of ``tables/other_plants_penalty.csv`` (:func:`penalty_rows`; the region of O3).
PLANT_PENALTY = Columns((
    "plant", "method", "penalty", "w", "w0_factor", "w_rel", "trials_to_1e-3", "final_ratio", "final_ratio_below",
    "final_rho", "slowdown_from_w", "removes_slowdown", "trials_run"), table="other_plants_penalty")


def penalty_rows(setups, n_trials: int) -> pd.DataFrame:
    """``other_plants_penalty``: :func:`supercav.studies.penalty.penalty_comparison` on the set-ups (the
    exact SVD path), its floats to :data:`PENALTY_DIGITS` (bounds to :data:`BOUND_DIGITS`)."""
    from supercav.studies import penalty

    table = penalty.penalty_comparison({s.name: (s, s.ilc) for s in setups}, n_trials, implementation="svd",
                                       kind="plant")
    rho = round_significant(table, ["final_rho"], PENALTY_RHO_DIGITS)["final_rho"]
    return fixed_digits(table, PENALTY_DIGITS).assign(final_rho=rho)


def figure_ratios(error_norms, top: float = 1e2) -> np.ndarray:
    """||e_j|| / ||e_j0|| as the methods figures draw it: to :data:`METHODS_DIGITS` significant digits and
    the digits above the rounding bound (:data:`~supercav.report.tables.ROUNDING_BOUND`), clipped to
    [ROUNDING_BOUND, ``top``]: a diverging run does not hide the others, and rounding noise is drawn as
    the bound, not as one CPU's digits."""
    en = np.asarray(error_norms, dtype=float)
    ratio = trimmed_above(significant(en / en[0], METHODS_DIGITS), ROUNDING_BOUND)
    return np.clip(ratio, ROUNDING_BOUND, top)


def horizon_cases(specs, scales) -> list:
    """(horizon_s, set-up) of the reference and each plant at each multiple ``scales`` of its horizon."""
    return [(k * h, reference_setup(k * h) if spec is None else plant_setup(spec, k * h))
            for k in scales for spec, h in [(None, REFERENCE_HORIZON), *((p, p.horizon) for p in specs)]]


#: ||e*|| / ||e_0|| below this is rounding level: ``other_plants_stalls`` writes the bound (``floor_ratio_below``).
FLOOR_RATIO_ROUNDING = 1e-12
#: Columns of ``tables/other_plants_stalls.csv`` (:func:`stall_search`; claims O1, O2 read them), by name:
#: ``STALL_COLUMNS.H_H_T == "H+H^T"``.
STALL_COLUMNS = Columns(("plant", "horizon_s", "N", "n_positive", "H+H^T", "classical_final_ratio", "stalls",
                         "stall_trial", "floor_ratio", "floor_ratio_below", "final_sym_rayleigh"),
                        table="other_plants_stalls")


def stall_search(setups_by_horizon, n_trials: int) -> pd.DataFrame:
    """Classical POILC at each (plant, horizon): definiteness of H + H^T and the fixed-point stall test.

    ``setups_by_horizon``: iterable of (horizon_s, set-up). ``stalls`` / ``stall_trial`` are
    :func:`supercav.ilc.stall.run_stall` (the one stall test of every table; claim C3's too): the
    first trial j at which the normalised first-order decrease is at rounding level and ||e|| stays
    unchanged over the following trials, while ||e_j|| is above the reachable floor ||e*||
    (:func:`supercav.ilc.stall.reachable_floor`, default rank tolerance N eps sigma_max: on a
    plant with a discrete zero outside the unit circle the smallest singular values of H fall
    below it once the horizon is long enough, and ||e*|| is then not at rounding level).
    ``floor_ratio`` = ||e*|| / ||e_0||, written as the bound ``floor_ratio_below`` =
    :data:`FLOOR_RATIO_ROUNDING` when below it;
    ``final_sym_rayleigh`` is e_n^T (H + H^T) e_n / ||e_n||^2, 0 at a fixed point of the classical
    update.
    """
    rows = []
    for horizon, s in setups_by_horizon:
        ev = scipy.linalg.eigvalsh(s.H.dense() + s.H.dense().T)
        res = run_trials(ClassicalPOILC(w=s.ilc["w"]), s.problem, n_trials)
        en = res.error_norms
        floor = reachable_floor(s.H, res.e[0])
        stall, floor_ratio = run_stall(res, s.H, floor), floor / en[0]
        rounding = floor_ratio < FLOOR_RATIO_ROUNDING
        rows.append({"plant": s.name, "horizon_s": float(horizon), "N": s.problem.N, "n_positive": int(np.sum(ev > 0)),
                     "H+H^T": "indefinite" if ev[0] < 0 < ev[-1] else "definite",
                     "classical_final_ratio": significant(float(en[-1] / en[0]), CLASSICAL_FINAL_DIGITS),
                     "stalls": stall.stalled,
                     "stall_trial": np.nan if stall.trial is None else int(stall.trial),
                     "floor_ratio": np.nan if rounding else significant(float(floor_ratio), FLOOR_RATIO_DIGITS),
                     "floor_ratio_below": FLOOR_RATIO_ROUNDING if rounding else np.nan,
                     "final_sym_rayleigh": float(np.round(s3.sym_rayleigh(s.H, res.e[-1][None, :])[0],
                                                         s3.RAYLEIGH_DECIMALS)) + 0.0})
    return pd.DataFrame(rows, columns=STALL_COLUMNS.names)
