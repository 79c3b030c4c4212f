"""Causal uncertainty families and the counterexample search for Proposition 1 (Section 3.3).

The ILC update is computed on the nominal model H; the true plant is (I + Delta) H
(multiplicative uncertainty, eq. (58)) or a perturbed loop H_true. With
g = H P_{j+1} e_j and alpha = <e_j, g> / (w + ||g||^2) (eq. (50)) the error of the next
trial is exactly (reproduction notes §6)::

    e_{j+1} = v - alpha Delta g,            v = e_j - alpha g,
    ||e_{j+1}||^2 = ||v||^2 - 2 alpha <v, Delta g> + alpha^2 ||Delta g||^2,
    ||v||^2 + w alpha^2 = ||e_j||^2 - <e_j, g>^2 / (w + ||g||^2)      (eq. (51)).

Eq. (60) keeps the last (second-order) term and drops the cross term
``-2 alpha <v, Delta g>``, which is first order in Delta and of either sign.

Families of Delta (``DeltaSpec.family``):

``shift``
    Delta = c S^k (S the one-sample delay, ``c = sign * delta_norm``): the true plant is
    (1 + c z^-k) G. Causal, ||Delta|| = |c| exactly (k < N).
``lti_toeplitz``
    a random lower-triangular Toeplitz Delta (an LTI uncertainty), first column Gaussian
    times ``decay**k``, scaled to the spectral norm. Causal.
``causal_random``
    a random lower-triangular Delta (a causal time-varying uncertainty), scaled. Causal.
``worst_tril_fixed``
    the lower-triangular part of the one-trial worst case at trial 1, scaled to the norm
    and then held fixed: a causal fixed plant aimed at the first update.
``worst_rank_one``
    for every trial the closed-form maximiser of ||e_{j+1}|| over ||Delta|| <= sigma,
    Delta_j = -sigma sign(alpha) v g^T / (||v|| ||g||) (notes §6). A different Delta on
    every trial and not lower triangular: NOT a causal plant (reported as such).
``worst_rank_one_fixed``
    the trial-1 maximiser, held fixed (a fixed, non-causal plant).
``dense_gaussian``
    a dense Gaussian Delta scaled to the norm: the draws of the original Case 2, kept only
    as a labelled extra (not causal).

Parameter perturbations of the loop (A, B, C) give a true plant H_true (and its own free
response) directly: :func:`true_plant_row`.

Every unit of work is a pure function of picklable arguments returning one row
(:func:`search_row`, :func:`true_plant_row`), so a sweep can map it over a process pool.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse.linalg

from supercav.studies.delta_size import toeplitz_norm
from supercav.ilc.fast import SVDGIState, ToeplitzOperator
from supercav.report.tables import Columns

__all__ = [
    "NominalChannel", "nominal_channel", "DeltaSpec", "FAMILIES", "CAUSAL_FAMILIES",
    "COUNTEREXAMPLE_COLUMNS", "EQ60_COLUMNS", "COUNTEREXAMPLES", "EQ60_SEARCH", "RISE_RTOL", "RISE_FLOOR", "rises_beyond_rounding", "spectral_norm", "shift_apply", "make_delta", "is_causal",
    "one_trial_terms", "worst_rank_one_delta", "run_under_delta", "search_row",
    "true_plant_row", "default_search_specs", "counterexample_search", "search_rows_from_sweeps",
]

#: Columns of ``tables/prop1_counterexamples.csv`` (issue 9, exactly these).
COUNTEREXAMPLE_COLUMNS = ("variant", "family", "params", "delta_norm", "causal", "n_trials", "n_rises",
                          "worst_ratio", "final_ratio")
#: Columns of the eq. (60) check over the same runs (``tables/prop1_eq60_search.csv``).
EQ60_COLUMNS = ("variant", "family", "params", "delta_norm", "causal", "n_trials", "eq60_violations",
                "eq60_max_violation_rel", "eq60_max_violation_rel_below", "cross_term_max_rel",
                "cross_term_max_rel_below")
#: The two tables' columns by name, for the readers (claims C9, C9b).
COUNTEREXAMPLES = Columns(COUNTEREXAMPLE_COLUMNS, table="prop1_counterexamples")
EQ60_SEARCH = Columns(EQ60_COLUMNS, table="prop1_eq60_search")
#: A relative violation or cross term at or below this is rounding noise (eq. (60) holding exactly,
#: e.g. for Delta = c I): written as this bound in the ``*_below`` column, the value left empty.
EQ60_ROUNDING = 1e-13

FAMILIES = ("shift", "lti_toeplitz", "causal_random", "worst_tril_fixed", "worst_rank_one",
            "worst_rank_one_fixed", "dense_gaussian")
#: Families whose Delta is lower triangular (a causal plant) by construction.
CAUSAL_FAMILIES = ("shift", "lti_toeplitz", "causal_random", "worst_tril_fixed")

#: Relative tolerance of "the error rose" (rounding of ||e|| at the 1e-16 level).
RISE_RTOL = 1e-12
#: An update from an error at or below this fraction of ||e_0|| is from rounding noise (e_j = r - d - H u_j
#: carries ~N eps ||e_0||): it is neither a rise nor a decrease.
RISE_FLOOR = 1e-10


def rises_beyond_rounding(error_norms, floor: float = RISE_FLOOR) -> int:
    """How many updates raise the error beyond rounding: the ``j`` with ``||e_(j+1)|| > (1 + RISE_RTOL)
    ||e_j||``, over the updates from ``||e_j|| > floor ||e_0||``.

    The one definition of "a rise" of the monotonicity claims (C3b's non-strict reading, C4, C4b, and the
    verdict grid's rows), judged on a run's full-precision norms, never on a rounded table.

    Examples
    --------
    >>> rises_beyond_rounding([1.0, 0.5, 0.5 * (1 + 1e-14), 0.6, 0.3])
    1
    >>> rises_beyond_rounding([1.0, 1e-16, 3e-16])  # from rounding noise: no rise
    0
    """
    en = np.asarray(error_norms, dtype=float)
    if en.size < 2:
        return 0
    keep = en[:-1] > floor * en[0]
    return int(np.count_nonzero(en[1:][keep] / en[:-1][keep] > 1.0 + RISE_RTOL))


@dataclass(frozen=True)
class NominalChannel:
    """The nominal ILC channel of one variant, prepared for many runs (picklable).

    Attributes
    ----------
    variant : str
    H : ndarray (N, N)
        Nominal lifted plant (the model the update uses).
    e0 : ndarray (N,)
        e_0 = r - d of the nominal loop (u_0 = 0).
    w, q, mu : float
        Gain penalty (eq. 43), Q_d = q I (eq. 52), GI step (eq. 54).
    gi : SVDGIState
        The exact fast path of :mod:`supercav.ilc.fast`, set up (SVD done) but not started;
        each run works on a copy.
    """

    variant: str
    H: np.ndarray
    e0: np.ndarray
    w: float
    q: float
    mu: float
    gi: SVDGIState = field(repr=False)

    @property
    def N(self) -> int:
        return self.H.shape[0]


def nominal_channel(setup, ilc: dict, qd_scale: float = 1.0) -> NominalChannel:
    """The :class:`NominalChannel` of a :class:`~supercav.vehicle.scenario.VehicleILC`.

    mu = ``ilc["mu_fraction"]`` times the bound (56); Q_d = ``ilc["qd"] * qd_scale`` I;
    P_0 from ``ilc["p0"]`` (the SVD path handles both "zero" and "identity").
    """
    H = setup.H.dense()
    q = float(ilc["qd"]) * qd_scale
    op = ToeplitzOperator(setup.H.h_column) if setup.H.is_toeplitz else None
    gi = SVDGIState(H, q, ilc["p0"], op=op)
    mu = float(ilc["mu_fraction"]) * gi.mu_bound
    return NominalChannel(variant=setup.variant, H=H, e0=np.asarray(setup.problem.r - setup.problem.d, float),
                          w=float(ilc["w"]), q=q, mu=mu, gi=gi)


@dataclass(frozen=True)
class DeltaSpec:
    """One uncertainty to try: family, target ||Delta||_2 and family parameters.

    ``params`` is a tuple of (name, value) pairs (hashable, picklable), e.g.
    ``(("k", 3), ("sign", -1))``; :attr:`label` is its text form for tables.
    """

    family: str
    delta_norm: float
    params: tuple = ()

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"DeltaSpec.family must be one of {', '.join(FAMILIES)}, got {self.family!r}")
        if not (np.isfinite(self.delta_norm) and self.delta_norm >= 0):
            raise ValueError(f"DeltaSpec.delta_norm must be a finite number >= 0, got {self.delta_norm!r}")

    def get(self, name, default=None):
        return dict(self.params).get(name, default)

    @property
    def label(self) -> str:
        return "; ".join(f"{k}={v}" for k, v in self.params)

    @property
    def causal(self) -> bool:
        return self.family in CAUSAL_FAMILIES


def shift_apply(g: np.ndarray, k: int, c: float) -> np.ndarray:
    """``c S^k g``: g delayed by k samples (zeros shifted in), times c. The lifted c z^-k."""
    out = np.zeros_like(g)
    if k < g.size:
        out[k:] = c * g[:g.size - k]
    return out


def spectral_norm(D: np.ndarray) -> float:
    """||D||_2, the largest singular value.

    Dense SVD (values only) below 200 x 200; above, Lanczos (``eigsh``, tol 1e-14, at most
    300 iterations) on D^T D by mat-vecs, which agrees with the SVD to ~1e-14 relative for the
    random Delta of the search (well-separated top singular value); if Lanczos does not
    converge in 300 iterations, the dense SVD.
    """
    D = np.asarray(D, dtype=float)
    if not D.size or not np.any(D):
        return 0.0
    if min(D.shape) < 200:
        return float(scipy.linalg.svdvals(D, check_finite=False)[0])
    A = scipy.sparse.linalg.LinearOperator((D.shape[1], D.shape[1]), matvec=lambda x: D.T @ (D @ x), dtype=float)
    try:
        lam = scipy.sparse.linalg.eigsh(A, k=1, which="LA", tol=1e-14, v0=np.ones(D.shape[1]) / np.sqrt(D.shape[1]),
                                        return_eigenvectors=False, maxiter=300)
    except scipy.sparse.linalg.ArpackNoConvergence:  # clustered top singular values: dense SVD
        return float(scipy.linalg.svdvals(D, check_finite=False)[0])
    return float(np.sqrt(max(float(lam[0]), 0.0)))


def _scaled(D: np.ndarray, norm: float) -> np.ndarray:
    s = spectral_norm(D)
    return D * (norm / s) if s > 0 else D


def make_delta(spec: DeltaSpec, N: int) -> np.ndarray | None:
    """The fixed N x N Delta of a spec (None for the shift, applied as an operator, and for
    the trial-dependent worst cases, built during the run)."""
    fam, sig = spec.family, spec.delta_norm
    if fam == "lti_toeplitz":
        rng = np.random.default_rng(list(spec.get("seed", (0,))))
        col = rng.standard_normal(N) * float(spec.get("decay", 1.0)) ** np.arange(N)
        col *= sig / toeplitz_norm(col)  # Lanczos with FFT products: no dense SVD
        return scipy.linalg.toeplitz(col, np.zeros(N))
    if fam == "causal_random":
        rng = np.random.default_rng(list(spec.get("seed", (0,))))
        return _scaled(np.tril(rng.standard_normal((N, N))), sig)
    if fam == "dense_gaussian":
        rng = np.random.default_rng(list(spec.get("seed", (0,))))
        return _scaled(rng.standard_normal((N, N)), sig)
    return None


def is_causal(delta: np.ndarray, rtol: float = 0.0) -> bool:
    """True when the strictly upper part of Delta is zero (a causal lifted operator)."""
    delta = np.asarray(delta)
    upper = np.triu(delta, 1)
    return bool(np.max(np.abs(upper), initial=0.0) <= rtol * np.max(np.abs(delta), initial=0.0))


def one_trial_terms(e: np.ndarray, g: np.ndarray, alpha: float, delta_g: np.ndarray, w: float) -> dict:
    """The exact terms of ||e_{j+1}||^2 for e_{j+1} = e_j - alpha (g + Delta g).

    Returns
    -------
    dict
        ``j_pred`` = ||e||^2 - <e, g>^2 / (w + ||g||^2) (eq. 51, = ||v||^2 + w alpha^2),
        ``cross`` = -2 alpha <v, Delta g> (the term eq. (60) drops),
        ``quad`` = alpha^2 ||Delta g||^2, and ``e_next_sq`` = j_pred - w alpha^2 + cross + quad.

    Examples
    --------
    >>> e, g = np.array([1.0, 0.0]), np.array([1.0, 1.0])
    >>> t = one_trial_terms(e, g, 0.5, np.array([0.0, 0.5]), 0.0)
    >>> round(t["e_next_sq"], 12) == round(float(np.sum((e - 0.5 * (g + [0.0, 0.5])) ** 2)), 12)
    True
    """
    eg = float(e @ g)
    n = w + float(g @ g)
    v = e - alpha * g
    j_pred = float(e @ e) - eg * (eg / n)
    cross = -2.0 * alpha * float(v @ delta_g)
    quad = alpha * alpha * float(delta_g @ delta_g)
    return {"j_pred": j_pred, "cross": cross, "quad": quad, "e_next_sq": j_pred - w * alpha * alpha + cross + quad}


def worst_rank_one_delta(e: np.ndarray, g: np.ndarray, alpha: float, sigma: float) -> np.ndarray:
    """The Delta with ||Delta||_2 <= sigma that maximises ||e - alpha (I + Delta) g|| (closed form).

    Delta = -sigma sign(alpha) v g^T / (||v|| ||g||), v = e - alpha g; then
    ||e_{j+1}|| = ||v|| + sigma |alpha| ||g|| (the triangle inequality with equality).
    Rank one and in general not lower triangular: not a causal plant.
    """
    v = e - alpha * g
    nv, ng = np.linalg.norm(v), np.linalg.norm(g)
    if nv == 0 or ng == 0 or alpha == 0:
        return np.zeros((e.size, e.size))
    return -sigma * np.sign(alpha) * np.outer(v / nv, g / ng)


def run_under_delta(channel: NominalChannel, spec: DeltaSpec, n_trials: int,
                    divergence_factor: float = 1e8) -> dict:
    """Adaptive POILC (model H, exact SVD fast path) against the true plant (I + Delta) H.

    Returns
    -------
    dict
        ``error_norms`` (n+1,), per-update arrays ``lhs``, ``rhs`` (eq. (60) with
        sigma = ``spec.delta_norm``), ``cross``, ``e_sq`` (||e_j||^2), ``causal`` (every
        Delta used lower triangular, checked) and ``delta_first`` (the Delta of trial 1 when
        it is a matrix).
    """
    N, w, sig = channel.N, channel.w, spec.delta_norm
    gi = copy.copy(channel.gi)
    gi.start(channel.mu)
    fixed = make_delta(spec, N)
    causal = spec.causal if fixed is None else is_causal(fixed)
    k, c = int(spec.get("k", 0)), float(spec.get("sign", 1.0)) * sig
    e = channel.e0.copy()
    norms = [float(np.linalg.norm(e))]
    lhs, rhs, cross, esq = [], [], [], []
    delta_first = fixed
    for j in range(n_trials):
        gi.advance()  # P_{j+1}
        Pe, g = gi.apply(e)
        eg = float(e @ g)
        n = w + float(g @ g)
        alpha = eg / n  # eq. (50)
        if spec.family == "shift":
            dg = shift_apply(g, k, c)
        elif spec.family in ("worst_rank_one", "worst_rank_one_fixed", "worst_tril_fixed"):
            if spec.family == "worst_rank_one" or delta_first is None:
                D = worst_rank_one_delta(e, g, alpha, sig)
                if spec.family == "worst_tril_fixed":
                    D = _scaled(np.tril(D), sig)
                if spec.family != "worst_rank_one":
                    delta_first = D
                elif j == 0:
                    delta_first = D
                causal = causal and is_causal(D) if spec.family == "worst_tril_fixed" else False
                dg = D @ g
            else:
                dg = delta_first @ g
        else:
            dg = fixed @ g
        terms = one_trial_terms(e, g, alpha, dg, w)
        e = e - alpha * (g + dg)
        e_next = float(np.linalg.norm(e))
        X_over_n = eg * eg / n
        lhs.append(e_next ** 2 + w * alpha ** 2)
        rhs.append(norms[-1] ** 2 - (1 - sig ** 2) * X_over_n - w * sig ** 2 * X_over_n / n)  # eq. (60)
        cross.append(terms["cross"])
        esq.append(norms[-1] ** 2)
        norms.append(e_next)
        if not np.isfinite(e_next) or e_next > divergence_factor * norms[0]:
            break
    return {"error_norms": np.array(norms), "lhs": np.array(lhs), "rhs": np.array(rhs),
            "cross": np.array(cross), "e_sq": np.array(esq), "causal": bool(causal), "delta_first": delta_first}


def _summary(variant: str, family: str, params: str, delta_norm: float, causal: bool, run: dict) -> dict:
    en = run["error_norms"]
    ratios = en[1:] / en[:-1]
    rises = int(np.sum(en[1:] > en[:-1] * (1 + RISE_RTOL)))
    viol = (run["lhs"] - run["rhs"]) / run["e_sq"]
    return {"variant": variant, "family": family, "params": params, "delta_norm": float(delta_norm),
            "causal": bool(causal), "n_trials": int(en.size - 1), "n_rises": rises,
            "worst_ratio": float(np.max(ratios)) if ratios.size else np.nan,
            "final_ratio": float(en[-1] / en[0]),
            "eq60_violations": int(np.sum(run["lhs"] > run["rhs"] + RISE_RTOL * run["e_sq"])),
            **_value_or_bound("eq60_max_violation_rel", float(np.max(viol)) if viol.size else np.nan),
            **_value_or_bound("cross_term_max_rel", float(np.max(run["cross"] / run["e_sq"])) if viol.size else np.nan)}


def _value_or_bound(name: str, value: float) -> dict:
    """``{name: value, name_below: NaN}``, or ``{name: NaN, name_below: EQ60_ROUNDING}`` when the
    value is rounding noise (0 < |value| <= :data:`EQ60_ROUNDING`)."""
    noise = bool(np.isfinite(value) and 0 < abs(value) <= EQ60_ROUNDING)
    return {name: np.nan if noise else value, f"{name}_below": EQ60_ROUNDING if noise else np.nan}


def search_row(channel: NominalChannel, spec: DeltaSpec, n_trials: int) -> dict:
    """One row of the counterexample search: run one Delta, summarise (pure, picklable).

    Keys: :data:`COUNTEREXAMPLE_COLUMNS` plus the eq. (60) columns of :data:`EQ60_COLUMNS`.
    """
    run = run_under_delta(channel, spec, n_trials)
    return _summary(channel.variant, spec.family, spec.label, spec.delta_norm, run["causal"], run)


def true_plant_row(channel: NominalChannel, H_true: np.ndarray, e0_true: np.ndarray, family: str,
                   params: str, n_trials: int) -> dict:
    """A search row for an explicit true plant (e.g. perturbed A, B, C) and its own e_0.

    Delta = H_true H^-1 - I is formed to report ||Delta||_2 and causality; the run itself
    applies H_true to the model-based update P e (so the free response of the true loop
    enters through e0_true).
    """
    H = channel.H
    delta = scipy.linalg.solve_triangular(H.T, H_true.T, lower=False).T - np.eye(channel.N)
    toeplitz = np.allclose(delta, scipy.linalg.toeplitz(delta[:, 0], np.zeros(channel.N)), rtol=0,
                           atol=1e-12 * max(1.0, np.abs(delta).max()))
    sig = toeplitz_norm(delta[:, 0]) if toeplitz else spectral_norm(delta)
    gi = copy.copy(channel.gi)
    gi.start(channel.mu)
    e = np.asarray(e0_true, float).copy()
    w = channel.w
    norms, lhs, rhs, cross, esq = [float(np.linalg.norm(e))], [], [], [], []
    for _ in range(n_trials):
        gi.advance()
        Pe, g = gi.apply(e)
        eg, n = float(e @ g), w + float(g @ g)
        alpha = eg / n
        Ht_Pe = H_true @ Pe
        cross.append(one_trial_terms(e, g, alpha, Ht_Pe - g, w)["cross"])
        e = e - alpha * Ht_Pe
        X_over_n = eg * eg / n
        lhs.append(float(e @ e) + w * alpha ** 2)
        rhs.append(norms[-1] ** 2 - (1 - sig ** 2) * X_over_n - w * sig ** 2 * X_over_n / n)
        esq.append(norms[-1] ** 2)
        norms.append(float(np.linalg.norm(e)))
    run = {"error_norms": np.array(norms), "lhs": np.array(lhs), "rhs": np.array(rhs),
           "cross": np.array(cross), "e_sq": np.array(esq)}
    return _summary(channel.variant, family, params, sig, is_causal(delta, rtol=1e-12), run)


#: Shift delays tried (samples): every small delay, then a spread up to the horizon.
DEFAULT_SHIFTS = (0, 1, 2, 3, 4, 5, 7, 10, 20, 50, 100)


def default_search_specs(levels, n_random: int = 4, seed: int = 0, shifts=DEFAULT_SHIFTS,
                         decays=(0.9, 0.99, 1.0), n_dense: int = 2) -> list[DeltaSpec]:
    """Every Delta the default search tries for the given ||Delta|| levels.

    Per level: the shift family over ``shifts`` and both signs; ``n_random`` draws of each of
    ``lti_toeplitz`` (cycling over ``decays``) and ``causal_random``; the causal projection
    of the trial-1 worst case; the two rank-one worst cases (not causal); ``n_dense`` dense
    Gaussian draws (the labelled extra). Seeds are [seed, family index, level index, draw].
    """
    specs = []
    for li, sig in enumerate(levels):
        sig = float(sig)
        specs += [DeltaSpec("shift", sig, (("k", int(k)), ("sign", s))) for k in shifts for s in (1, -1)]
        for i in range(n_random):
            specs.append(DeltaSpec("lti_toeplitz", sig, (("seed", (seed, 1, li, i)), ("decay", decays[i % len(decays)]))))
            specs.append(DeltaSpec("causal_random", sig, (("seed", (seed, 2, li, i)),)))
        specs += [DeltaSpec("worst_tril_fixed", sig, (("at_trial", 1),)),
                  DeltaSpec("worst_rank_one", sig, (("per_trial", True),)),
                  DeltaSpec("worst_rank_one_fixed", sig, (("at_trial", 1),))]
        specs += [DeltaSpec("dense_gaussian", sig, (("seed", (seed, 3, li, i)),)) for i in range(n_dense)]
    return specs


def counterexample_search(channel: NominalChannel, specs, n_trials: int, map_fn=map) -> list[dict]:
    """Run :func:`search_row` for every spec (``map_fn`` may be a pool's map); rows in spec order."""
    return list(map_fn(search_row, [channel] * len(specs), specs, [n_trials] * len(specs)))


def search_rows_from_sweeps(frames: dict):
    """The counterexample-search table (:data:`COUNTEREXAMPLE_COLUMNS` and :data:`EQ60_COLUMNS`)
    from committed sweep results (``{sweep name: results DataFrame}``, ``prop1_search`` and
    ``case2_draw`` tasks): one row per Delta tried, ``params`` naming the sweep and N.

    The sweeps' ``parameters`` condition becomes the family ``parameter``.
    """
    import pandas as pd

    parts = [f.assign(sweep=name) for name, f in frames.items() if f is not None]
    if not parts:
        return pd.DataFrame(columns=list(dict.fromkeys(COUNTEREXAMPLE_COLUMNS + EQ60_COLUMNS)) + ["sweep", "N"])
    df = pd.concat(parts, ignore_index=True)
    for c in EQ60_COLUMNS:  # sweeps run before the *_below columns existed have none at rounding level
        if c.endswith("_below") and c not in df:
            df[c] = np.nan
    df["family"] = df["condition"].replace({"parameters": "parameter"})
    df["params"] = ("sweep=" + df["sweep"] + "; N=" + df["N"].astype(int).astype(str) + "; "
                    + df["delta_params"].fillna("").astype(str))
    df["n_trials"] = df["trials_run"]
    return df
