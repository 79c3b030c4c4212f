"""Peers tuned by a stated rule (notebook 11): each method's one parameter chosen from the plant.

The rules (reproduction notes §7):

* **P-type and Q-filtered P-type**: ``u_{j+1} = Q(u_j + gamma e_j)`` with Q the zero-phase
  (forward-backward) Butterworth low-pass of :class:`~supercav.ilc.peers.QFilteredILC`, so
  ``Q(e^{jw}) = |B(e^{jw})|^2``. Zero-phase Q-filtered ILC converges monotonically in the frequency
  domain when ``|Q(e^{jw})| |1 - gamma G(e^{jw}) e^{jwl}| < 1`` on the band (l the relative degree):
  :func:`band_margin`. ``G(e^{jw}) e^{jwl} = sum_k h_(l+k) e^{-jwk}`` from the lifted H's first column
  (the Markov parameters the lifted model uses). The family: ``gamma = k / G(1)`` (G(1) the DC gain,
  so the sign is right) for k in :data:`GAMMA_FACTORS`, cutoff on :data:`CUTOFF_FRACTIONS` of the
  Nyquist frequency (plain P-type: no Q). The rule picks the largest cutoff whose margin is below 1
  for some k, and then the largest such k.
* **gradient**: ``beta = k / ||H||^2``; **norm-optimal**: ``r = k ||H||^2``; **POILC** (classical and
  adaptive): ``w = k ||H e_0||^2``; **model inverse**: ``gamma = k``.

A method is said to diverge only when no member of its stated family converges (:func:`family_verdict`).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from supercav.ilc.peers import ArimotoPType, GradientILC, ModelInverseILC, NormOptimalILC, QFilteredILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.gi import gi_lyapunov_bound

__all__ = ["GAMMA_FACTORS", "CUTOFF_FRACTIONS", "GRADIENT_FACTORS", "NORM_OPTIMAL_FACTORS", "POILC_FACTORS",
           "INVERSE_GAINS", "markov_response", "q_magnitude", "band_margin", "ptype_rule", "TunedPType",
           "dc_gain", "BAND_MARGIN", "lifted_q", "lifted_spectral_radius", "method_grid", "rule_methods", "family_verdict", "Q_ORDER", "N_FREQUENCIES"]

#: gamma = k / G(1): the P-type family (k = 1 learns the DC error in one trial).
GAMMA_FACTORS = (0.1, 0.25, 0.5, 1.0)
#: Q cutoffs as fractions of the Nyquist frequency (log-spaced, 1e-3 .. 0.9, 13 values).
CUTOFF_FRACTIONS = tuple(float(x) for x in np.round(np.geomspace(1e-3, 0.9, 13), 6))
GRADIENT_FACTORS = (0.25, 0.5, 1.0, 1.9)  # beta ||H||^2 (monotone below 2)
NORM_OPTIMAL_FACTORS = (1e-3, 1e-2, 1e-1, 1.0)  # r / ||H||^2
#: w / ||H e_0||^2: the scenario's vehicle w is 4.8e-9 of it, and adaptive POILC reaches 1e-3 on the vehicle only
#: below about 1.5e-8 (tables/w_sensitivity.csv), so the family spans ten decades from below that
POILC_FACTORS = (1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2)
INVERSE_GAINS = (0.5, 1.0)
Q_ORDER = 2  # Butterworth order of QFilteredILC (its default)
N_FREQUENCIES = 4096  # frequencies on [0, pi] of the band check
#: The rule accepts a band margin up to 1 - BAND_MARGIN.
BAND_MARGIN = 0.02
RULE = {"gradient": 1.0, "norm-optimal": 1e-2, "POILC": 1e-10, "model inverse": 1.0}  # the rule's member


def markov_response(h, n: int = N_FREQUENCIES) -> tuple[np.ndarray, np.ndarray]:
    """``G(e^{jw}) e^{jwl} = sum_k h_(l+k) e^{-jwk}`` on ``n`` frequencies w in [0, pi] (rad/sample)."""
    h = np.asarray(h, dtype=float)
    w = np.linspace(0.0, np.pi, n)
    return w, np.exp(-1j * np.outer(w, np.arange(h.size))) @ h


def dc_gain(h) -> float:
    """``G(1)``: the sum of the Markov parameters."""
    return float(np.sum(h))


def q_magnitude(w, cutoff_hz: float | None, dt: float, order: int = Q_ORDER) -> np.ndarray:
    """``Q(e^{jw}) = |B(e^{jw})|^2`` of the forward-backward Butterworth (1 for no filter)."""
    w = np.asarray(w, dtype=float)
    if cutoff_hz is None:
        return np.ones_like(w)
    sos = scipy.signal.butter(order, cutoff_hz, btype="low", fs=1.0 / dt, output="sos")
    _, b = scipy.signal.sosfreqz(sos, worN=w)
    return np.abs(b) ** 2


def band_margin(h, gamma: float, cutoff_hz: float | None, dt: float, order: int = Q_ORDER) -> float:
    """``max_w |Q(e^{jw})| |1 - gamma G(e^{jw}) e^{jwl}|`` over [0, pi]: below 1, the rule accepts.

    Examples
    --------
    >>> round(band_margin([1.0], 0.5, None, 0.01), 12)  # G = 1: |1 - 0.5| everywhere
    0.5
    """
    w, g = markov_response(h)
    return float(np.max(q_magnitude(w, cutoff_hz, dt, order) * np.abs(1.0 - gamma * g)))


class TunedPType:
    """The rule's choice: ``gamma``, ``k`` (gamma G(1)), ``cutoff_hz`` (None: no Q), ``margin``; None if none."""

    def __init__(self, k, gamma, cutoff_fraction, cutoff_hz, margin, bound=1.0):
        self.k, self.gamma, self.cutoff_fraction, self.cutoff_hz, self.margin = (k, gamma, cutoff_fraction,
                                                                                 cutoff_hz, margin)
        self.bound = bound

    @property
    def accepted(self) -> bool:
        """The band margin is at most the rule's bound (1 - BAND_MARGIN)."""
        return self.margin <= self.bound

    def __repr__(self) -> str:
        return (f"TunedPType(k={self.k}, gamma={self.gamma}, cutoff_fraction={self.cutoff_fraction}, "
                f"margin={self.margin})")


def lifted_q(N: int, cutoff_hz: float | None, dt: float, order: int = Q_ORDER) -> np.ndarray:
    """The N x N matrix of QFilteredILC's filter (``sosfiltfilt`` with its edge padding; I for no filter)."""
    if cutoff_hz is None:
        return np.eye(N)
    sos = scipy.signal.butter(order, cutoff_hz, btype="low", fs=1.0 / dt, output="sos")
    return scipy.signal.sosfiltfilt(sos, np.eye(N), axis=0)


def lifted_spectral_radius(H, gamma: float, cutoff_hz: float | None, dt: float) -> float:
    """``rho(Q (I - gamma H))``: the finite trial's iteration u_{j+1} = Q (I - gamma H) u_j + const converges iff < 1."""
    A = np.asarray(H.dense() if hasattr(H, "dense") else H, dtype=float)
    M = lifted_q(A.shape[0], cutoff_hz, dt) @ (np.eye(A.shape[0]) - gamma * A)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def ptype_rule(h, dt: float, filtered: bool, gamma_factors=GAMMA_FACTORS,
               cutoff_fractions=CUTOFF_FRACTIONS, margin: float = BAND_MARGIN, H=None) -> TunedPType:
    """The P-type gain (and Q cutoff) by the band rule of the module docstring.

    ``filtered=False``: the largest k with band margin <= 1 - ``margin`` without Q; ``True``: the
    largest cutoff with a k whose band margin is <= 1 - ``margin``, then the largest such k. The
    frequency-domain condition is the infinite horizon's; with ``H`` (the lifted plant) a member must
    also give the finite trial's iteration a spectral radius ``rho(Q (I - gamma H)) < 1``
    (:func:`lifted_spectral_radius`: the filter's edge padding can break the band condition's promise).
    Without an accepted member the result is the member of smallest band margin, ``accepted`` False.
    """
    h = np.asarray(h, dtype=float)
    g1 = dc_gain(h)
    if g1 == 0:
        raise ValueError("ptype_rule needs a plant with a non-zero DC gain G(1)")
    nyq = 0.5 / dt
    w, g = markov_response(h)
    cutoffs = [None] if not filtered else sorted(cutoff_fractions, reverse=True)
    best = None
    for frac in cutoffs:
        fc = None if frac is None else frac * nyq
        qm = q_magnitude(w, fc, dt)
        for k in sorted(gamma_factors, reverse=True):
            m = float(np.max(qm * np.abs(1.0 - (k / g1) * g)))
            if m <= 1.0 - margin and (H is None or lifted_spectral_radius(H, k / g1, fc, dt) < 1.0):
                return TunedPType(k, k / g1, frac, fc, m, 1.0 - margin)
            if best is None or m < best.margin:
                best = TunedPType(k, k / g1, frac, fc, m, 1.0 - margin)
    return best


def _h(setup) -> np.ndarray:
    return setup.H.dense()[:, 0]


def _ptype(setup, k: float, cutoff_fraction, label: str):
    g = k / dc_gain(_h(setup))
    inner = ArimotoPType(g, name=label)
    if cutoff_fraction is None:
        return inner
    alg = QFilteredILC(inner, cutoff_fraction * 0.5 / setup.dt, setup.dt, order=Q_ORDER)
    alg.name = label
    return alg


def _adaptive(setup, w: float, p0: str, name: str):
    ilc = getattr(setup, "ilc", None) or {"qd": -1.0, "mu_fraction": 0.9}
    mu = ilc["mu_fraction"] * gi_lyapunov_bound(setup.H.dense())  # eq. (56)
    return AdaptivePOILC(w=w, Qd=ilc["qd"], mu=mu, P0=p0, name=name)


def method_grid(setup, e0) -> list[tuple[str, str, float, object]]:
    """Every method over its family: ``(method label, tuning text, tuning value, algorithm)``.

    The method labels are those of the other tables; the tuning value is the family's factor
    (w / ||H e_0||^2, gamma G(1), r / ||H||^2, beta ||H||^2, the inverse's gain). The Q-filtered
    P-type members use the band rule's cutoff (:func:`ptype_rule`).
    """
    H = setup.H
    s2 = H.norm2() ** 2
    he2 = float(np.sum(H.matvec(e0) ** 2))
    out = []
    for k in POILC_FACTORS:
        w = k * he2
        out.append(("classical POILC", "w / ||H e_0||^2", k, ClassicalPOILC(w=w, name="classical POILC")))
        for p0, lab in (("zero", "0"), ("identity", "I")):
            name = f"adaptive POILC (P0 = {lab})"
            out.append((name, "w / ||H e_0||^2", k, _adaptive(setup, w, p0, name)))
    for k in GAMMA_FACTORS:
        out.append(("Arimoto P-type (gamma = k / G(1))", "gamma G(1)", k,
                    _ptype(setup, k, None, "Arimoto P-type (gamma = k / G(1))")))
    q = ptype_rule(_h(setup), setup.dt, filtered=True, H=H)
    for k in GAMMA_FACTORS:
        out.append((f"Q-filtered P-type (cutoff {q.cutoff_fraction:g} x Nyquist, band rule)", "gamma G(1)", k,
                    _ptype(setup, k, q.cutoff_fraction, "Q-filtered P-type")))
    for k in GRADIENT_FACTORS:
        out.append(("gradient (beta = k/||H||^2)", "beta ||H||^2", k,
                    GradientILC(beta=k / s2, name="gradient (beta = k/||H||^2)")))
    for k in NORM_OPTIMAL_FACTORS:
        out.append(("norm-optimal (r = k ||H||^2)", "r / ||H||^2", k,
                    NormOptimalILC(r_weight=k * s2, name="norm-optimal (r = k ||H||^2)")))
    for k in INVERSE_GAINS:
        out.append(("model inverse", "gamma", k, ModelInverseILC(gamma=k)))
    return out


def rule_methods(setup, e0) -> list[tuple[str, str, object]]:
    """One member per method, by the stated rule: ``(method label, rule text, algorithm)``.

    P-type and Q-filtered P-type: :func:`ptype_rule`; gradient beta = 1/||H||^2; norm-optimal
    r = 1e-2 ||H||^2; POILC w = 1e-10 ||H e_0||^2; model inverse gamma = 1.
    """
    H = setup.H
    s2 = H.norm2() ** 2
    he2 = float(np.sum(H.matvec(e0) ** 2))
    w = RULE["POILC"] * he2
    p = ptype_rule(_h(setup), setup.dt, filtered=False, H=H)
    q = ptype_rule(_h(setup), setup.dt, filtered=True, H=H)
    p_text = (f"gamma = {p.k:g}/G(1), band margin {p.margin:.3g}" + ("" if p.accepted else
                                                                      " (no member of the family meets the band rule)"))
    q_text = (f"gamma = {q.k:g}/G(1), cutoff {q.cutoff_fraction:g} x Nyquist, band margin {q.margin:.3g}"
              + ("" if q.accepted else " (no member meets the band rule)"))
    return [("classical POILC", f"w = {RULE['POILC']:g} ||H e_0||^2", ClassicalPOILC(w=w, name="classical POILC")),
            ("adaptive POILC (P0 = 0)", f"w = {RULE['POILC']:g} ||H e_0||^2",
             _adaptive(setup, w, "zero", "adaptive POILC (P0 = 0)")),
            ("adaptive POILC (P0 = I)", f"w = {RULE['POILC']:g} ||H e_0||^2",
             _adaptive(setup, w, "identity", "adaptive POILC (P0 = I)")),
            ("Arimoto P-type (band rule)", p_text, _ptype(setup, p.k, None, "Arimoto P-type (band rule)")),
            ("Q-filtered P-type (band rule)", q_text,
             _ptype(setup, q.k, q.cutoff_fraction, "Q-filtered P-type (band rule)")),
            ("gradient (1/||H||^2)", "beta = 1/||H||^2", GradientILC(beta=1.0 / s2, name="gradient (1/||H||^2)")),
            ("norm-optimal (r = 0.01 ||H||^2)", "r = 1e-2 ||H||^2",
             NormOptimalILC(r_weight=RULE["norm-optimal"] * s2, name="norm-optimal (r = 0.01 ||H||^2)")),
            ("model inverse", "gamma = 1", ModelInverseILC())]


def family_verdict(converged, diverged=None) -> str:
    """The verdict over a family's members: ``"converges"`` if any member converges, ``"diverges (every
    member)"`` if every member diverges, else ``"no member converges in the trials run"``.

    ``diverged`` (one flag per member) defaults to "not converged" (every non-converging member diverged).
    """
    flags = [bool(c) for c in converged]
    div = [not c for c in flags] if diverged is None else [bool(d) for d in diverged]
    if not flags:
        return "not applicable"
    if any(flags):
        return "converges"
    return "diverges (every member)" if all(div) else "no member converges in the trials run"
