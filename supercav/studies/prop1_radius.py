"""Proposition 1, corrected (claim P1c): a certified uncertainty radius per trial, and its bracket.

The paper's Proposition 1 (Section 3.3) is false (claims C9, C9b). What is true, for the
update the repository runs (adaptive POILC with P_0 = 0, Q_d = q I, mu below bound (56)):

With P_0 = 0 every GI iterate is P_t = H^T s_t(H H^T) (reproduction notes §6): in the SVD
basis H = U diag(sigma) V^T the mode gains of H P_t are, exactly,

    lambda_i(t) = (q / 2) (1 - (1 - 2 mu sigma_i^2)^t),          (eq. (54) with X diagonal)

so S_t = H P_t is symmetric with the sign of q on every mode (|1 - 2 mu sigma_i^2| < 1 for
mu < 1 / sigma_max^2, bound (56)). Write M_t = sign(q) S_t (symmetric positive definite) and
kappa_t = lambda_max(M_t) / lambda_min(M_t). The update of trial t (eq. (50)) on the true plant
(I + Delta) H is e+ = v - alpha Delta g with g = S_t e, v = e - alpha g, if the plant is the same
on trials t - 1 and t. For ANY such Delta with ||Delta||_2 <= delta (causal or not)::

    ||e+|| <= ||v|| + |alpha| delta ||g|| = ||e|| (sqrt(1 - c^2 rho (2 - rho)) + delta c rho),

c = <e, M e> / (||e|| ||M e||) (the cosine of e and M e) and rho = ||g||^2 / (w + ||g||^2)
(both from alpha's own formula). So ||e+|| <= ||e|| iff delta <= f(c, rho) with

    f(c, rho) = (2 - rho) c / (1 + sqrt(1 - rho (2 - rho) c^2)),

increasing in c and decreasing in rho. Kantorovich's inequality gives c >= 2 sqrt(kappa) /
(1 + kappa) for every e, and rho < 1, hence (f(c_K, 1) simplifies exactly)

    r_cert(t) = 1 / sqrt(kappa_t)   ->   ||e_t|| <= ||e_(t-1)|| whenever ||Delta|| <= r_cert(t).

A plant that changes between trials adds a term not bounded by the error (:func:`run_trial_varying`).

The notebook (05) states this with its proof; this module computes every piece:

* :func:`mode_gains`, :func:`condition_numbers`, :func:`certified_radius` (the certificate),
  :func:`rcert_minimum_case` (why min_t r_cert = r_cert(1) = sigma_min / sigma_max);
* :func:`one_step_radius` (f above), :func:`unstructured_radius` (the exact one-step worst
  case over all Delta, rank one, closed form ||v|| + |alpha| delta ||g||);
* :func:`causal_worst_case`, :func:`causal_radius` (the exact one-step worst case over all
  CAUSAL, i.e. lower-triangular, Delta: a lower-triangular Delta with ||Delta|| <= delta maps
  g to y iff ||P_k y|| <= delta ||P_k g|| for every leading block P_k (a finite-dimensional
  form of Lance's theorem on nest algebras; :func:`causal_delta_matrix` constructs the Delta
  row by row), so the worst case is a concave maximisation whose solution is the greatest
  convex minorant of the prefix budgets);
* :func:`radius_table` (all of it along the nominal trajectory);
* :func:`damping_factor`, :func:`run_damped` (the step-size reduction that makes the method
  monotone for a given delta, and what it costs);
* :func:`targeted_counterexample` (a fixed causal Delta aimed at one trial, bisected on its
  norm and checked by a full run along its own trajectory: the top of the fixed-plant bracket).
"""

from __future__ import annotations

import copy

import numpy as np

from supercav.studies.uncertainty import RISE_RTOL, NominalChannel, spectral_norm

__all__ = [
    "RADIUS_COLUMNS", "mode_gains", "condition_numbers", "kantorovich_cosine", "certified_radius",
    "one_step_radius", "nominal_steps", "unstructured_radius", "causal_worst_case", "causal_radius",
    "causal_delta_matrix", "radius_table", "damping_factor", "run_damped", "run_fixed_delta",
    "targeted_delta", "targeted_counterexample", "fir_adversary", "rcert_minimum_case", "run_trial_varying",
    "gain_step_rows", "first_rise",
]

#: Columns of ``tables/prop1_radius.csv``: the bracket r_cert <= r_unstructured_exact <= r_causal_exact (one step
#: from the nominal e_(t-1)); apart, the fixed causal counterexample whose run first rises at that trial (issue 25).
RADIUS_COLUMNS = ("variant", "trial", "kappa", "r_cert", "r_unstructured_exact", "r_causal_exact",
                  "r_fixed_causal_counterexample", "method")


# --------------------------------------------------------------------------------------
# the certificate
# --------------------------------------------------------------------------------------
def mode_gains(sigma, mu: float, q: float, trials) -> np.ndarray:
    """Eigenvalues of H P_t (P_0 = 0, Q_d = q I) per mode and trial, in closed form.

    ``lambda_i(t) = (q / 2) (1 - (1 - 2 mu sigma_i^2)^t)``: the diagonal GI recursion
    x <- x + mu sigma (q - 2 sigma x) in the SVD basis, solved.

    Parameters
    ----------
    sigma : array_like (N,)
        Singular values of H.
    mu, q : float
        GI step (eq. (54)) and Q_d = q I.
    trials : array_like of int
        Trials t >= 1.

    Returns
    -------
    ndarray (len(trials), N)

    Examples
    --------
    >>> mode_gains([1.0], 0.25, -1.0, [1, 2]).ravel().tolist()
    [-0.25, -0.375]
    """
    s2 = np.asarray(sigma, dtype=float) ** 2
    t = np.asarray(trials, dtype=float)[:, None]
    return 0.5 * q * (1.0 - (1.0 - 2.0 * mu * s2[None, :]) ** t)


def condition_numbers(sigma, mu: float, q: float, n_trials: int) -> np.ndarray:
    """kappa_t = cond(H P_t) for t = 1..n (inf where a mode gain is zero)."""
    lam = np.abs(mode_gains(sigma, mu, q, np.arange(1, n_trials + 1)))
    lo = lam.min(axis=1)
    with np.errstate(divide="ignore"):
        return np.where(lo > 0, lam.max(axis=1) / np.where(lo > 0, lo, 1.0), np.inf)


def kantorovich_cosine(kappa):
    """Lower bound 2 sqrt(kappa) / (1 + kappa) of cos(e, M e) over all e (M SPD, cond kappa).

    Examples
    --------
    >>> float(kantorovich_cosine(1.0))
    1.0
    """
    kappa = np.asarray(kappa, dtype=float)
    return 2.0 * np.sqrt(kappa) / (1.0 + kappa)


def certified_radius(kappa):
    """r_cert = 1 / sqrt(kappa) = f(2 sqrt(kappa) / (1 + kappa), 1) (:func:`one_step_radius`).

    Examples
    --------
    >>> float(certified_radius(4.0))
    0.5
    """
    return 1.0 / np.sqrt(np.asarray(kappa, dtype=float))


def rcert_minimum_case(sigma, mu: float) -> str:
    """Which proof (notebook 05) gives min_t r_cert(t) = r_cert(1) = sigma_min / sigma_max, or "".

    x = mu sigma^2. ``"monotone"``: 2 x_max <= 1, kappa_t non-increasing. ``"bounded"``:
    x_min <= min(1/2, 2 x_max (1 - x_max)), kappa_t <= kappa_1 though kappa_t may oscillate.

    Examples
    --------
    >>> rcert_minimum_case([1.0, 0.1], 0.5), rcert_minimum_case([1.0, 0.1], 0.9), rcert_minimum_case([1.0, 0.7], 0.99)
    ('monotone', 'bounded', '')
    """
    s2 = np.asarray(sigma, dtype=float) ** 2
    x_max, x_min = mu * s2.max(), mu * s2.min()
    if not 0 < x_min <= x_max < 1:
        return ""
    if 2 * x_max <= 1:
        return "monotone"
    return "bounded" if x_min <= min(0.5, 2 * x_max * (1 - x_max)) else ""


def one_step_radius(c, rho):
    """f(c, rho) = (2 - rho) c / (1 + sqrt(1 - rho (2 - rho) c^2)).

    The largest delta for which ||e|| (sqrt(1 - c^2 rho (2 - rho)) + delta c rho) <= ||e||:
    the exact one-step radius over unstructured Delta given the cosine c of (e, M e) and
    rho = ||g||^2 / (w + ||g||^2).

    Examples
    --------
    >>> round(float(one_step_radius(1.0, 1.0)), 12)
    1.0
    >>> round(float(one_step_radius(0.6, 1.0)), 12)  # tan(pi/4 - theta/2), cos(theta) = 0.6
    0.333333333333
    """
    c, rho = np.asarray(c, dtype=float), np.asarray(rho, dtype=float)
    return (2.0 - rho) * c / (1.0 + np.sqrt(np.maximum(1.0 - rho * (2.0 - rho) * c * c, 0.0)))


# --------------------------------------------------------------------------------------
# exact one-step worst cases along a trajectory
# --------------------------------------------------------------------------------------
def nominal_steps(channel: NominalChannel, n_trials: int, D: np.ndarray | None = None):
    """The run, one tuple per update: (t, e_(t-1), g_t, alpha_t); nominal (Delta = 0) unless ``D``
    (the plant (I + D) H).

    Same arithmetic as :func:`supercav.studies.uncertainty.run_under_delta`.
    """
    gi = copy.copy(channel.gi)
    gi.start(channel.mu)
    e = channel.e0.copy()
    for t in range(1, n_trials + 1):
        gi.advance()
        _, g = gi.apply(e)
        alpha = float(e @ g) / (channel.w + float(g @ g))  # eq. (50)
        yield t, e, g, alpha
        e = e - alpha * (g if D is None else g + D @ g)


def unstructured_radius(e, g, alpha: float) -> float:
    """Exact one-step radius over all Delta: (||e|| - ||v||) / (|alpha| ||g||), v = e - alpha g.

    The worst Delta of norm delta is rank one, -delta sign(alpha) v g^T / (||v|| ||g||), and
    gives ||e+|| = ||v|| + |alpha| delta ||g|| (the triangle inequality with equality).
    """
    v = e - alpha * g
    den = abs(alpha) * float(np.linalg.norm(g))
    return float((np.linalg.norm(e) - np.linalg.norm(v)) / den) if den > 0 else float("nan")


def _lower_hull_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Slope of the greatest convex minorant of the points (x_k, y_k), k = 0..n, on each
    interval (x_(k-1), x_k], as an array of n (0 on intervals of zero width)."""
    hull = [0]
    for k in range(1, x.size):
        while len(hull) >= 2:
            o, a = hull[-2], hull[-1]
            if (x[a] - x[o]) * (y[k] - y[o]) - (y[a] - y[o]) * (x[k] - x[o]) <= 0:
                hull.pop()
            else:
                break
        hull.append(k)
    slopes = np.zeros(x.size - 1)
    for a, b in zip(hull[:-1], hull[1:]):
        dx = x[b] - x[a]
        slopes[a:b] = (y[b] - y[a]) / dx if dx > 0 else 0.0
    return slopes


def causal_worst_case(e, g, alpha: float, delta: float) -> dict:
    """The exact worst case of ||e - alpha (g + y)|| over y = Delta g, Delta lower triangular,
    ||Delta||_2 <= delta.

    Such a Delta exists iff ||y_(1..k)|| <= delta ||g_(1..k)|| for every k
    (:func:`causal_delta_matrix`). With v = e - alpha g the objective is
    ||v||^2 + sum_i (2 |alpha| |v_i| |y_i| + alpha^2 y_i^2) for the best signs
    y_i = -sign(alpha v_i) |y_i|; in z_i = y_i^2 it is concave, and its maximum over the
    prefix budgets sum_(i<=k) z_i <= delta^2 ||g_(1..k)||^2 is z_i = c_i v_i^2 with c_i the
    slope of the greatest convex minorant of (||v_(1..k)||^2, delta^2 ||g_(1..k)||^2) (KKT:
    the multipliers of the prefix constraints make c non-decreasing and constant between
    tight prefixes).

    Returns
    -------
    dict
        ``y`` (the worst Delta g), ``e_next_sq`` (||e+||^2), ``W`` = sum |v_i| sqrt(z_i) / delta
        and ``Z`` = sum z_i / delta^2 (so that ||e+||^2 = ||v||^2 + 2 |alpha| delta W +
        alpha^2 delta^2 Z).
    """
    e, g = np.asarray(e, dtype=float), np.asarray(g, dtype=float)
    v = e - alpha * g
    V = np.concatenate([[0.0], np.cumsum(v * v)])
    S = np.concatenate([[0.0], np.cumsum(g * g)])
    c = _lower_hull_slopes(V, S)  # delta = 1; everything scales with delta^2
    z1 = c * v * v
    mag = np.sqrt(z1)
    sgn = -np.sign(alpha * v)
    y = delta * sgn * mag
    W, Z = float(np.abs(v) @ mag), float(z1.sum())
    e_next_sq = float(v @ v) + 2.0 * abs(alpha) * delta * W + alpha * alpha * delta * delta * Z
    return {"y": y, "e_next_sq": e_next_sq, "W": W, "Z": Z}


def causal_radius(e, g, alpha: float) -> float:
    """Exact one-step radius over causal Delta: the delta where ||e+|| = ||e|| in
    :func:`causal_worst_case` (the root of alpha^2 Z delta^2 + 2 |alpha| W delta = ||e||^2 - ||v||^2)."""
    wc = causal_worst_case(e, g, alpha, 1.0)
    v = np.asarray(e) - alpha * np.asarray(g)
    D = float(np.asarray(e) @ np.asarray(e) - v @ v)
    a, W, Z = abs(alpha), wc["W"], wc["Z"]
    if a == 0 or Z <= 0:
        return float("inf") if D >= 0 else 0.0
    if D < 0:
        return 0.0
    return float((-W + np.sqrt(W * W + Z * D)) / (a * Z))


def causal_delta_matrix(x, y, K: float) -> np.ndarray:
    """A lower-triangular Delta with Delta x = y and ||Delta||_2 <= K, built row by row.

    Needs ||y_(1..k)|| <= K ||x_(1..k)|| for every k (then it exists; the condition is also
    necessary, since the leading k x k block of a lower-triangular Delta maps x_(1..k) to
    y_(1..k)). Row k is b = lambda (K^2 x_(1..k) - [Delta_(k-1)^T y_(1..k-1); 0]) with
    lambda = y_k / (K^2 ||x_(1..k)||^2 - ||y_(1..k-1)||^2): the minimum of b^T G^+ b subject
    to b^T x = y_k, G = K^2 I - diag(Delta_(k-1)^T Delta_(k-1), 0), which keeps
    Delta_k^T Delta_k <= K^2 I (Parrott-type row extension).
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    D = np.zeros((n, n))
    w = np.zeros(n)  # Delta_(k-1)^T y_(1..k-1), padded
    xx, yy = 0.0, 0.0
    K2 = K * K
    for k in range(n):
        xx += x[k] * x[k]
        den = K2 * xx - yy
        if y[k] != 0.0:
            if den <= 0:
                raise ValueError(f"no causal Delta of norm {K:g} maps x to y: prefix {k + 1} violates "
                                 "||y_(1..k)|| <= K ||x_(1..k)||")
            lam = y[k] / den
            row = lam * (K2 * x[:k + 1] - w[:k + 1])
            D[k, :k + 1] = row
            w[:k + 1] += row * y[k]
        yy += y[k] * y[k]
    return D


def radius_table(channel: NominalChannel, n_trials: int) -> dict:
    """Per update t = 1..n along the nominal trajectory: kappa_t, r_cert, the exact one-step
    radii (unstructured, causal), the cosine c and rho of the certificate, ||e_(t-1)||.

    Returns
    -------
    dict of ndarray
        ``trial``, ``kappa``, ``r_cert``, ``r_cert_rho`` (f(c_K, rho_bar) with rho_bar from
        lambda_max and ||e_0||: the gain of using w > 0; it assumes ||e_(t-1)|| <= ||e_0||, i.e.
        that every earlier trial was monotone), ``r_unstructured_exact``, ``r_causal_one_step``
        (>= the unstructured one), ``cosine``, ``rho``, ``e_norm``.
    """
    kappa = condition_numbers(channel.gi.s, channel.mu, channel.q, n_trials)
    lam_max = np.abs(mode_gains(channel.gi.s, channel.mu, channel.q, np.arange(1, n_trials + 1))).max(axis=1)
    e0sq = float(channel.e0 @ channel.e0)
    rho_bar = lam_max ** 2 * e0sq / (channel.w + lam_max ** 2 * e0sq)
    ru, rc, cos, rho, en = [], [], [], [], []
    sgn = np.sign(channel.q)
    for t, e, g, alpha in nominal_steps(channel, n_trials):
        ru.append(unstructured_radius(e, g, alpha))
        rc.append(causal_radius(e, g, alpha))
        Me = sgn * g
        cos.append(float(e @ Me / (np.linalg.norm(e) * np.linalg.norm(Me))))
        rho.append(float(g @ g / (channel.w + g @ g)))
        en.append(float(np.linalg.norm(e)))
    return {"trial": np.arange(1, n_trials + 1), "kappa": kappa, "r_cert": certified_radius(kappa),
            "r_cert_rho": one_step_radius(kantorovich_cosine(kappa), rho_bar),
            "r_unstructured_exact": np.array(ru), "r_causal_one_step": np.array(rc),
            "cosine": np.array(cos), "rho": np.array(rho), "e_norm": np.array(en)}


# --------------------------------------------------------------------------------------
# the cost: a step-size reduction that makes the method monotone for a given delta
# --------------------------------------------------------------------------------------
def damping_factor(c: float, rho: float, delta: float) -> float:
    """The largest beta in [0, 1] with f(c, beta rho) >= delta (:func:`one_step_radius`).

    Scaling alpha by beta replaces rho by beta rho in the one-step bound; f(c, x) = delta
    has the root x* = 2 (c - delta) / (c (1 - delta^2)), and f(c, x) -> c as x -> 0, so
    beta = 0 (skip the update) when delta >= c.

    Examples
    --------
    >>> damping_factor(1.0, 1.0, 0.5)
    1.0
    >>> round(damping_factor(0.5, 1.0, 0.4), 6)
    0.47619
    """
    if delta >= c:
        return 0.0
    if delta <= 0:
        return 1.0
    x = 2.0 * (c - delta) / (c * (1.0 - delta * delta))
    return float(min(1.0, x / rho)) if rho > 0 else 1.0


def run_damped(channel: NominalChannel, delta: float, n_trials: int, rule: str = "online",
               adversary: str | None = None) -> dict:
    """Adaptive POILC with alpha scaled by beta_t so that every trial is monotone for ||Delta|| <= delta.

    ``rule="online"``: beta_t from the cosine c of (e, M e) and rho measured on the model at
    each trial (the exact unstructured one-step condition, so necessary and sufficient for
    monotonicity against every Delta of norm delta at that trial). ``rule="a_priori"``: from
    Kantorovich's bound c_K(kappa_t) and rho = 1 only (a schedule fixed before the run).
    ``adversary="worst_rank_one"`` runs against the per-trial worst Delta of norm ``delta``
    (:func:`supercav.studies.uncertainty.worst_rank_one_delta` of the damped step); None: the
    nominal plant.

    Returns
    -------
    dict
        ``error_norms`` (n+1,), ``beta`` (n,).
    """
    from supercav.studies.uncertainty import worst_rank_one_delta

    if rule not in ("online", "a_priori"):
        raise ValueError(f"rule must be 'online' or 'a_priori', got {rule!r}")
    gi = copy.copy(channel.gi)
    gi.start(channel.mu)
    kappa = condition_numbers(channel.gi.s, channel.mu, channel.q, n_trials)
    e = channel.e0.copy()
    norms, betas = [float(np.linalg.norm(e))], []
    sgn = np.sign(channel.q)
    for t in range(n_trials):
        gi.advance()
        _, g = gi.apply(e)
        ng2 = float(g @ g)
        alpha = float(e @ g) / (channel.w + ng2)
        if rule == "online":
            ne = float(np.linalg.norm(e))
            c = float(sgn * (e @ g)) / (ne * np.sqrt(ng2)) if ne > 0 and ng2 > 0 else 1.0
            beta = damping_factor(c, ng2 / (channel.w + ng2), delta)
        else:
            beta = damping_factor(float(kantorovich_cosine(kappa[t])), 1.0, delta)
        a = beta * alpha
        dg = worst_rank_one_delta(e, g, a, delta) @ g if (adversary == "worst_rank_one" and a != 0) else 0.0
        e = e - a * (g + dg)
        norms.append(float(np.linalg.norm(e)))
        betas.append(beta)
    return {"error_norms": np.array(norms), "beta": np.array(betas)}


# --------------------------------------------------------------------------------------
# the top of the fixed-plant bracket: fixed causal Delta, checked by full runs from trial 1
# --------------------------------------------------------------------------------------
def run_fixed_delta(channel: NominalChannel, apply_delta, n_trials: int) -> np.ndarray:
    """||e_j||, j = 0..n, of adaptive POILC on the true plant (I + Delta) H, Delta fixed.

    ``apply_delta(g)`` returns Delta g (a dense matrix product or an FIR convolution).
    """
    gi = copy.copy(channel.gi)
    gi.start(channel.mu)
    e = channel.e0.copy()
    norms = [float(np.linalg.norm(e))]
    for _ in range(n_trials):
        gi.advance()
        _, g = gi.apply(e)
        alpha = float(e @ g) / (channel.w + float(g @ g))
        e = e - alpha * (g + apply_delta(g))
        n = float(np.linalg.norm(e))
        norms.append(n)
        if not np.isfinite(n):
            break
    return np.array(norms)


def run_trial_varying(channel: NominalChannel, apply_delta, n_trials: int) -> dict:
    """Adaptive POILC on a plant that changes between trials, (I + Delta_t) H at trial t.

    e_t = e_0 - (I + Delta_t) H u_t = e_(t-1) - alpha (I + Delta_t) g - (Delta_t - Delta_(t-1)) H u_(t-1):
    the last term (change times input) is what the certificate's recursion, ``incremental_norms``, lacks.
    ``apply_delta(t, x)`` returns Delta_t x. Returns ``error_norms``, ``incremental_norms`` (n+1,) and
    ``input_terms`` (||(Delta_t - Delta_(t-1)) H u_(t-1)||, n,).
    """
    gi = copy.copy(channel.gi)
    gi.start(channel.mu)
    e, ei, y = channel.e0.copy(), channel.e0.copy(), np.zeros(channel.N)  # y = H u_(t-1)
    en, ein, terms = [float(np.linalg.norm(e))], [float(np.linalg.norm(ei))], []
    for t in range(1, n_trials + 1):
        gi.advance()
        (_, g), (_, gn) = gi.apply(e), gi.apply(ei)
        terms.append(float(np.linalg.norm(apply_delta(t, y) - apply_delta(t - 1, y))))
        y = y + float(e @ g) / (channel.w + float(g @ g)) * g  # H (u_t - u_(t-1)) = alpha g, eq. (50)
        e = channel.e0 - y - apply_delta(t, y)
        ei = ei - float(ei @ gn) / (channel.w + float(gn @ gn)) * (gn + apply_delta(t, gn))
        en.append(float(np.linalg.norm(e)))
        ein.append(float(np.linalg.norm(ei)))
    return {"error_norms": np.array(en), "incremental_norms": np.array(ein), "input_terms": np.array(terms)}


def gain_step_rows(channel: NominalChannel, r_cert: np.ndarray, switch_trials, n_trials: int,
                   fraction: float = 0.5) -> list[dict]:
    """The plant gain steps by +-``fraction`` r_cert(t0) at trial t0 and stays (:func:`run_trial_varying`).

    With ||Delta_t0|| <= r_cert(t0): i - 1 <= ||e_t0|| / ||e_(t0-1)|| <= 1 + i, i = ||Delta_t0 H u_(t0-1)|| /
    ||e_(t0-1)|| (the input over the error); from t0 + 1 on the plant is fixed and the certificate holds.
    """
    rows = []
    for t0 in switch_trials:
        for c in (fraction * float(r_cert[t0 - 1]), -fraction * float(r_cert[t0 - 1])):
            run = run_trial_varying(channel, lambda t, x, c=c, t0=t0: (c if t >= t0 else 0.0) * x, n_trials)
            en, ei = run["error_norms"], run["incremental_norms"]
            ratio, i = en[1:] / en[:-1], run["input_terms"][t0 - 1] / en[t0 - 1]
            cert = abs(c) <= r_cert[t0:]  # trials t0 + 1..n
            rows.append({"variant": channel.variant, "switch_trial": int(t0), "gain_step": c,
                         "r_cert_switch": float(r_cert[t0 - 1]), "ratio_at_switch": float(ratio[t0 - 1]),
                         "input_over_error": float(i), "lower_bound": float(i - 1), "upper_bound": float(1 + i),
                         "incremental_ratio_at_switch": float(ei[t0] / ei[t0 - 1]), "trials_after": n_trials - t0,
                         "trials_after_certified": int(cert.sum()),
                         "rises_after_certified": int(np.sum(ratio[t0:][cert] > 1 + RISE_RTOL)),
                         "worst_ratio_after": float(ratio[t0:].max()), "final_ratio": float(en[-1] / en[0]),
                         "n_trials": int(n_trials)})
    return rows


def first_rise(norms: np.ndarray) -> int:
    """First trial j with ||e_j|| > ||e_(j-1)|| (1 + RISE_RTOL), or -1."""
    hit = np.nonzero(norms[1:] > norms[:-1] * (1 + RISE_RTOL))[0]
    return int(hit[0]) + 1 if hit.size else -1


def _steps_under(channel: NominalChannel, D: np.ndarray | None, target_trial: int):
    """(e_(t-1), g_t, alpha_t) of trial t = ``target_trial`` on the plant (I + D) H (D None: nominal)."""
    for t, e, g, alpha in nominal_steps(channel, target_trial, D):
        if t == target_trial:
            return e, g, alpha
    raise ValueError(f"target_trial must be >= 1, got {target_trial!r}")


def targeted_delta(channel: NominalChannel, target_trial: int, delta: float, history_iterations: int = 0) -> np.ndarray:
    """A lower-triangular Delta of norm <= delta aimed at the rise of trial ``target_trial``.

    ``history_iterations = 0``: the exact one-step causal worst case from the nominal
    e_(t-1) (:func:`causal_worst_case`, built by :func:`causal_delta_matrix`). Otherwise the
    aim is re-taken from the trajectory under the current Delta that many times, averaging
    the new and the old Delta (a convex combination keeps ||Delta|| <= delta and the
    triangle): a fixed plant that accounts for its own effect on trials 1..t-1.
    """
    D = None
    for it in range(int(history_iterations) + 1):
        e, g, alpha = _steps_under(channel, D, target_trial)
        y = causal_worst_case(e, g, alpha, delta)["y"]
        new = causal_delta_matrix(g, y, delta * (1 + 1e-12))
        D = new if D is None else 0.5 * (D + new)
    return D


def _bisect(rises, lo: float, hi: float, rel_tol: float):
    """Smallest level in [lo, hi] (to rel_tol) at which ``rises(level)`` is true, or None."""
    if not rises(hi):
        return None
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if rises(mid):
            hi = mid
        else:
            lo = mid
    return hi


def targeted_counterexample(channel: NominalChannel, target_trial: int, n_trials: int, hi: float = 1.0,
                            rel_tol: float = 1e-4, history_iterations: int = 0) -> dict:
    """Smallest ||Delta|| at which the targeted causal Delta (:func:`targeted_delta`), held fixed
    as the true plant, makes ||e_j|| rise on some trial of a full run of ``n_trials``.

    Bisection on delta in [lo, hi], lo the exact one-step causal radius of the target trial
    from the nominal trajectory (with ``history_iterations = 0`` the targeted Delta cannot
    make that trial rise below it). The result is a genuine counterexample: a fixed causal
    plant, its spectral norm computed, its rise seen in the run.

    Returns
    -------
    dict
        ``delta`` (the bisected level; None if no rise up to ``hi``), ``delta_norm``
        (||Delta||_2 computed), ``first_rise_trial``, ``worst_ratio``,
        ``one_step_causal_radius``, ``evaluations``, ``is_causal``.
    """
    e, g, a = _steps_under(channel, None, target_trial)
    one_step = causal_radius(e, g, a)
    lo = min(one_step, hi) if history_iterations == 0 else 0.0
    count = [0]

    def rises(level):
        count[0] += 1
        D = targeted_delta(channel, target_trial, level, history_iterations)
        return first_rise(run_fixed_delta(channel, lambda x: D @ x, n_trials)) > 0

    found = _bisect(rises, 0.999 * lo, hi, rel_tol)
    out = {"delta": found, "one_step_causal_radius": one_step, "evaluations": count[0]}
    if found is None:
        return {**out, "delta_norm": np.nan, "first_rise_trial": -1, "worst_ratio": np.nan, "is_causal": True}
    D = targeted_delta(channel, target_trial, found, history_iterations)
    norms = run_fixed_delta(channel, lambda x: D @ x, n_trials)
    return {**out, "delta_norm": spectral_norm(D), "first_rise_trial": first_rise(norms),
            "worst_ratio": float(np.max(norms[1:] / norms[:-1])), "is_causal": bool(not np.any(np.triu(D, 1)))}


def _fir_apply(h: np.ndarray, N: int):
    return lambda x: np.convolve(h, x)[:N]


def fir_adversary(channel: NominalChannel, target_trial: int, n_trials: int, taps: int, seed: int,
                  n_starts: int = 4, iterations: int = 150, hi: float = 1.0, rel_tol: float = 1e-3) -> dict:
    """A causal LTI Delta (FIR, ``taps`` coefficients) aimed at one trial, bisected on its norm.

    At a level delta: projected gradient ascent of the one-step rise at ``target_trial`` from
    the nominal e_(t-1), ||v - alpha T_g h||^2 (T_g h = g convolved with h, analytic
    gradient), each step rescaled to the H-infinity norm delta (max |h(e^{i w})| on an FFT
    grid of 8 N points; the lifted norm of the N x N Toeplitz Delta is at most the
    H-infinity norm, and is computed for the result); starts: the causal Toeplitz projection of the rank-one worst case, pure delays
    of either sign, and seeded random taps. The best h is then held fixed as the true plant
    and a full run decides whether ||e_j|| rises; bisection on delta as in
    :func:`targeted_counterexample`.

    Returns
    -------
    dict
        ``delta``, ``delta_norm``, ``first_rise_trial``, ``worst_ratio``, ``taps`` (the FIR
        coefficients found, as a list), ``evaluations``.
    """
    from supercav.studies.delta_size import toeplitz_norm

    N = channel.N
    steps = {t: (e, g, a) for t, e, g, a in nominal_steps(channel, target_trial)}
    e, g, a = steps[target_trial]
    v = e - a * g
    L = int(min(taps, N))
    rng = np.random.default_rng(seed)

    n_fft = 1 << int(np.ceil(np.log2(8 * N)))

    def normalise(h, level):  # to ||Delta||_Hinf = level on the FFT grid (>= the lifted norm)
        nrm = float(np.abs(np.fft.rfft(h, n_fft)).max())
        return h * (level / nrm) if nrm > 0 else h

    def corr(x):  # T_g^T x: lags 0..L-1 of the correlation of x with g
        return np.array([x[k:] @ g[:N - k] for k in range(L)])

    # starting shapes: the rank-one worst case projected on causal Toeplitz, delays, random
    R = -np.sign(a) * np.outer(v / max(np.linalg.norm(v), 1e-300), g / max(np.linalg.norm(g), 1e-300))
    proj = np.array([np.mean(np.diagonal(R, -k)) for k in range(L)])
    starts = [proj]
    for k in (0, 1, 2, 5, 10, 20, 50, 75, 100, 150):
        if k < L:
            for s in (1.0, -1.0):
                h = np.zeros(L)
                h[k] = s
                starts.append(h)
    starts += [rng.standard_normal(L) * 0.95 ** np.arange(L) for _ in range(n_starts)]
    count = [0]

    def best_shape(level):
        best, best_val = None, -np.inf
        for h0 in starts:
            h = normalise(h0.astype(float), level)
            val = None
            for _ in range(iterations):
                y = np.convolve(h, g)[:N]
                r = v - a * y
                val = float(r @ r)
                grad = -2.0 * a * corr(r)
                step = 0.1 * level / max(np.linalg.norm(grad), 1e-300)
                h_new = normalise(h + step * grad, level)
                y_new = np.convolve(h_new, g)[:N]
                if float((v - a * y_new) @ (v - a * y_new)) <= val:
                    break
                h = h_new
            y = np.convolve(h, g)[:N]
            val = float((v - a * y) @ (v - a * y))
            if val > best_val:
                best, best_val = h, val
        return best

    shapes = {}

    def rises(level):
        count[0] += 1
        h = best_shape(level)
        shapes[level] = h
        return first_rise(run_fixed_delta(channel, _fir_apply(h, N), n_trials)) > 0

    lo = min(causal_radius(e, g, a), hi)
    found = _bisect(rises, 0.999 * lo, hi, rel_tol)
    out = {"delta": found, "evaluations": count[0]}
    if found is None:
        return {**out, "delta_norm": np.nan, "first_rise_trial": -1, "worst_ratio": np.nan, "taps": []}
    h = shapes[found]
    norms = run_fixed_delta(channel, _fir_apply(h, N), n_trials)
    return {**out, "delta_norm": toeplitz_norm(np.r_[h, np.zeros(N - L)]), "first_rise_trial": first_rise(norms),
            "worst_ratio": float(np.max(norms[1:] / norms[:-1])), "taps": [float(x) for x in h]}


# --------------------------------------------------------------------------------------
# notebook 05: verification, bracket and cost, as tables
# --------------------------------------------------------------------------------------
def verification_search(channel: NominalChannel, r_cert: np.ndarray, levels, n_trials: int, seed: int,
                        n_random: int = 2, shifts=(0, 1, 2, 5, 10, 50)) -> dict:
    """Every search family at each level, with the per-trial check of the certificate.

    For each Delta (:func:`supercav.studies.uncertainty.default_search_specs`: shifts, LTI Toeplitz,
    causal random, the causal worst-case projection, the rank-one worst cases per trial and
    fixed, dense Gaussian) the run's ratios ||e_t|| / ||e_(t-1)|| are checked at every trial t
    with ||Delta|| <= r_cert(t): the certificate says none of them exceeds 1.

    Returns
    -------
    dict
        ``runs``, ``trials_certified``, ``rises_certified`` (must be 0),
        ``closest_ratio`` (largest ratio at a certified trial), ``min_delta_over_rcert_at_rise``
        (over every rise found: ||Delta|| / r_cert(t) at the rising trial, > 1).
    """
    from supercav.studies.uncertainty import default_search_specs, run_under_delta

    specs = default_search_specs(sorted(float(x) for x in levels), n_random=n_random, seed=seed, shifts=shifts,
                                 n_dense=1)
    runs = certified = rises = 0
    closest, over = 0.0, np.inf
    for spec in specs:
        norms = run_under_delta(channel, spec, n_trials)["error_norms"]
        ratio = norms[1:] / norms[:-1]
        t = np.arange(1, ratio.size + 1)
        ok = spec.delta_norm <= r_cert[t - 1]
        runs += 1
        certified += int(ok.sum())
        rise = ratio > 1 + RISE_RTOL
        rises += int((rise & ok).sum())
        if ok.any():
            closest = max(closest, float(ratio[ok].max()))
        if rise.any():
            over = min(over, float(np.min(spec.delta_norm / r_cert[t[rise] - 1])))
    return {"runs": runs, "trials_certified": certified, "rises_certified": rises, "closest_ratio": closest,
            "min_delta_over_rcert_at_rise": over}


def sweep_below_certificate(frame, r_cert_min: float) -> dict:
    """Committed sweep runs (any family, causal or not) with ||Delta|| <= min_t r_cert(t):
    how many, how many rose (must be 0), and the largest ratio among them."""
    below = frame[frame["delta_norm"].astype(float) <= r_cert_min]
    return {"runs": int(len(below)), "rises": int((below["n_rises"].astype(int) > 0).sum()),
            "closest_ratio": float(below["worst_ratio"].max()) if len(below) else float("nan")}


def trials_to(error_norms: np.ndarray, fraction: float):
    """First trial with ||e_j|| <= fraction ||e_0||, or None."""
    hit = np.nonzero(error_norms <= fraction * error_norms[0])[0]
    return int(hit[0]) if hit.size else None


def cost_rows(channel: NominalChannel, deltas, n_trials: int) -> list[dict]:
    """What a monotone step costs: the damped update (:func:`run_damped`) for each delta and
    rule against the undamped one on the nominal plant (Case 1), and its worst rise against
    the per-trial worst Delta of that norm (the certificate says none, for the online rule)."""
    base = run_damped(channel, 0.0, n_trials)["error_norms"]
    b2, b3 = trials_to(base, 1e-2), trials_to(base, 1e-3)
    rows = []
    for delta in deltas:
        for rule in ("online", "a_priori"):
            nom = run_damped(channel, float(delta), n_trials, rule=rule)
            adv = run_damped(channel, float(delta), n_trials, rule=rule, adversary="worst_rank_one")
            en, ea = nom["error_norms"], adv["error_norms"]
            t3 = trials_to(en, 1e-3)
            rows.append({"variant": channel.variant, "delta": float(delta), "rule": rule, "trials": n_trials,
                         "beta_trial1": float(nom["beta"][0]), "skipped_trials": int(np.sum(nom["beta"] == 0)),
                         "trials_to_1e-2": trials_to(en, 1e-2), "trials_to_1e-3": t3,
                         "undamped_trials_to_1e-2": b2, "undamped_trials_to_1e-3": b3,
                         "final_ratio": float(en[-1] / en[0]), "undamped_final_ratio": float(base[-1] / base[0]),
                         "slowdown_to_1e-3": (float(t3 / b3) if (t3 is not None and b3) else float("nan")),
                         "worst_ratio_under_worst_delta": float(np.max(ea[1:] / ea[:-1]))})
    return rows
