"""Every verdict over its space (issue 30, item 2): the Case 1 facts of one grid point, at full precision.

The claims table judges each row at the reproduction point (w = 2.5e-7, mu at 0.9 of bound (56),
P_0 = 0, 3 s at dt = 0.01 s). The sweeps ``data/sweeps/verdict_grid*.toml`` evaluate the same facts
over the choices the paper leaves open; this module computes them from runs in memory (never from
a rounded table):

:func:`case1_rows`
    classical POILC (once: it does not use mu or P_0) and adaptive POILC for each GI fraction and
    P_0 in {0, I} at one (variant, horizon, w): final ratio, trials to 1e-3, worst ratio, rises
    beyond rounding, ||e_2|| / ||e_0|| (C6), the fixed-point stall (:mod:`supercav.ilc.stall`), the
    final ratio at each Q_d scale (C5, P_0 = 0) and, for classical POILC, the closed-form strict
    decrease (:func:`classical_decrease`).
:func:`peer_rows`
    the conventional methods of claim C11 with their tunings, and whether H + H^T is indefinite.
:func:`shift_uncertainty_rows`
    Delta = c S^k (a causal plant (1 + c z^-k) G, ||Delta|| = |c|) at one w: a rise of ||e||, eq. (60)
    violated, and a rise at a trial t with ||Delta|| <= r_cert(t) (a counterexample to P1c).

A change of ||e|| at rounding level is neither a rise nor a decrease: a rise is
``||e_(j+1)|| > (1 + RISE_RTOL) ||e_j||`` with RISE_RTOL = 1e-12 (:data:`supercav.studies.uncertainty.RISE_RTOL`).
"""

from __future__ import annotations

import numpy as np

from supercav.ilc.lifted import STRUCTURED_THRESHOLD
from supercav.ilc.peers import ArimotoPType, GradientILC, ModelInverseILC, NormOptimalILC
from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.stall import reachable_floor, run_stall
from supercav.studies.experiments import adaptive_from_scenario
from supercav.studies.uncertainty import RISE_FLOOR, RISE_RTOL, DeltaSpec, rises_beyond_rounding, run_under_delta, _summary

__all__ = ["EPS", "TOLERANCE", "LEVEL_FLOOR", "ROUNDING_RATIO", "ratio_columns", "METHOD_LABELS", "parse_values", "w_grid", "run_facts", "classical_decrease",
           "case1_rows", "PEER_TUNINGS", "peer_tuning_label", "peer_rows",
           "shift_uncertainty_rows"]

#: Double precision: a predicted decrease below EPS ||e_j||^2 is below the arithmetic of ||e_j||^2.
EPS = float(np.finfo(float).eps)
#: "Reaches": ||e_j|| <= TOLERANCE ||e_0||.
TOLERANCE = 1e-3
#: Updates from an error at or below LEVEL_FLOOR ||e_0|| are rounding noise: no rise, no worst ratio (section3's floor).
LEVEL_FLOOR = RISE_FLOOR
#: A ratio to ||e_0|| below this is at rounding level (e_j = r - d - H u_j carries ~N eps ||e_0||): it is
#: written as a bound, column ``<name>_below`` = ROUNDING_RATIO, with ``<name>`` empty.
ROUNDING_RATIO = 1e-12
#: Method labels of the POILC rows (as in the other tables).
METHOD_LABELS = {"classical": "classical POILC", "zero": "adaptive POILC (P0 = 0)",
                 "identity": "adaptive POILC (P0 = I)"}


def parse_values(text: str, name: str) -> tuple[float, ...]:
    """A comma-separated list of numbers of a sweep file, e.g. ``"0.25, 0.5"``; ValueError naming it.

    Examples
    --------
    >>> parse_values("0.25, 0.5,0.9", "mu_fractions")
    (0.25, 0.5, 0.9)
    """
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if not values or not all(np.isfinite(values)) or len(set(values)) != len(values):
        raise ValueError(f"{name}: expected distinct finite numbers, got {text!r}")
    return values


def w_grid(default: float = 2.5e-7, k_min: int = -10, k_max: int = 4) -> np.ndarray:
    """The gain penalties ``default * 10^(k/2)``, k = k_min .. k_max (two points a decade).

    Each value is the decimal ``m e p`` with the mantissa ``m`` of ``default`` (even k) or of
    ``default * sqrt(10)`` (odd k) to 15 significant digits, so that a sweep file lists the grid exactly.

    Examples
    --------
    >>> w = w_grid(); w.size, float(w[10]), float(w[0]), float(w[1])
    (15, 2.5e-07, 2.5e-12, 7.90569415042095e-12)
    """
    mantissa, exponent = (float(x) for x in f"{default:.15e}".split("e"))
    values = []
    for k in range(k_min, k_max + 1):
        m = mantissa * (np.sqrt(10.0) if k % 2 else 1.0)
        values.append(float(f"{m:.15g}e{int(exponent) + (k - k % 2) // 2}"))
    return np.array(values)


def _first(mask: np.ndarray) -> int | None:
    hit = np.nonzero(mask)[0]
    return int(hit[0]) if hit.size else None


def ratio_columns(name: str, value) -> dict:
    """``{name: value, name_below: None}``, or ``{name: None, name_below: ROUNDING_RATIO}`` at rounding level.

    Examples
    --------
    >>> ratio_columns("final_ratio", 0.5), ratio_columns("final_ratio", 3e-16)
    ({'final_ratio': 0.5, 'final_ratio_below': None}, {'final_ratio': None, 'final_ratio_below': 1e-12})
    """
    low = value is not None and value < ROUNDING_RATIO
    return {name: None if low or value is None else float(value), f"{name}_below": ROUNDING_RATIO if low else None}


def run_facts(error_norms, tolerance: float = TOLERANCE, floor: float = LEVEL_FLOOR) -> dict:
    """The level facts of one run from its ||e_0|| .. ||e_n|| at full precision.

    ``final_ratio`` ||e_n|| / ||e_0||; ``trials_to_1e-3`` the first j with ||e_j|| <= tolerance ||e_0||
    (None if never); ``e2_ratio`` ||e_2|| / ||e_0|| (None for fewer than 2 trials); ``trials_run`` n.
    Over the updates from an error above ``floor`` ||e_0|| (below it ||e_j|| is rounding noise of e_0,
    :func:`supercav.studies.section3.worst_ratio_above_floor`): ``worst_ratio`` max ||e_(j+1)|| / ||e_j||
    (None if no update qualifies) and ``rises``, the updates with ||e_(j+1)|| > (1 + RISE_RTOL) ||e_j||
    (a change at rounding level is neither a rise nor a decrease). A ratio below ROUNDING_RATIO is
    written as a bound (:func:`ratio_columns`).

    Examples
    --------
    >>> f = run_facts([1.0, 0.5, 0.25, 0.25, 0.5, 0.5 * (1 + 1e-14), 1e-16, 3e-16], tolerance=0.3)
    >>> f["trials_to_1e-3"], f["rises"], f["worst_ratio"], f["e2_ratio"], f["final_ratio"], f["final_ratio_below"]
    (2, 1, 2.0, 0.25, None, 1e-12)
    """
    en = np.asarray(error_norms, dtype=float)
    keep = en[:-1] > floor * en[0]
    ratios = en[1:][keep] / en[:-1][keep]
    return {"trials_run": int(en.size - 1), **ratio_columns("final_ratio", en[-1] / en[0]),
            "trials_to_1e-3": _first(en <= tolerance * en[0]),
            **ratio_columns("worst_ratio", float(np.max(ratios)) if ratios.size else None),
            "rises": rises_beyond_rounding(en, floor),
            **ratio_columns("e2_ratio", float(en[2] / en[0]) if en.size > 2 else None)}


def classical_decrease(H, E, w: float) -> dict:
    """The strict decrease of classical POILC in closed form, trial by trial (eqs. (44), (47)).

    ``||e_(j+1)||^2 = ||e_j||^2 - X_j^2 (2 w + G_j) / (w + G_j)^2``, X_j = <e_j, H e_j>, G_j = ||H e_j||^2:
    strict whenever X_j != 0.

    Parameters
    ----------
    H : ndarray (N, N)
    E : ndarray (n + 1, N)
        The run's errors e_0 .. e_n.
    w : float

    Returns
    -------
    dict
        ``decrease`` (n,) the predicted decrease of each update j (from e_j), ``e_sq`` (n,) ||e_j||^2,
        ``n_x_zero`` the updates with X_j exactly 0, ``decrease_below_eps_from`` the first j from which
        ``decrease_k < EPS ||e_k||^2`` for every k >= j (None if the last update is not below),
        ``decrease_total_below`` a bound on the sum of the predicted decreases from that trial on,
        relative to its ||e_j||^2: EPS sum_k ||e_k||^2 / ||e_j||^2 (each term is below EPS ||e_k||^2; None with it).
    """
    E = np.asarray(E, dtype=float)[:-1]
    HE = E @ np.asarray(H, dtype=float).T
    X = np.einsum("ij,ij->i", E, HE)
    G = np.einsum("ij,ij->i", HE, HE)
    e_sq = np.einsum("ij,ij->i", E, E)
    dec = X * X * (2.0 * w + G) / (w + G) ** 2
    below = dec < EPS * e_sq
    above = np.nonzero(~below)[0]
    start = (int(above[-1]) + 1 if above.size else 0) if below.size and below[-1] else None
    total = None if start is None else float(EPS * np.sum(e_sq[start:]) / e_sq[start])
    return {"decrease": dec, "e_sq": e_sq, "n_x_zero": int(np.sum(X == 0.0)), "decrease_below_eps_from": start,
            "decrease_total_below": total}


def _stall_columns(result, H, floor: float) -> dict:
    s = run_stall(result, H, floor=floor)
    return {"stalls": bool(s.stalled), "stall_trial": s.trial}


def case1_rows(setup, ilc: dict, method: str, w: float, mu_fractions, qd_scales, n_trials: int) -> list[dict]:
    """One POILC method at one (variant, horizon, w) of the Case 1 set-up, perfect model.

    ``method`` is a label of :data:`METHOD_LABELS`. Classical POILC gives one row (it uses neither mu
    nor P_0); adaptive POILC (Q_d = qd I, the scenario's qd) one row per GI fraction of bound (56),
    and for P_0 = 0 also the final ratio at every Q_d scale. Exact fast paths
    (``implementation="auto"``; the path that ran is the ``path`` column).

    Returns
    -------
    list of dict
        All with the same keys (None where a column does not apply): ``mu_fraction``, ``path``, ``N``,
        ``w_over_He0_sq`` (w / ||H e_0||^2), the :func:`run_facts`, ``stalls``, ``stall_trial``
        (:func:`supercav.ilc.stall.run_stall`), ``final_ratio_qd_<s>`` and its ``_below`` (P_0 = 0) and ``n_x_zero``,
        ``decrease_below_eps_from``, ``decrease_total_below`` (classical, :func:`classical_decrease`).
    """
    kinds = {label: kind for kind, label in METHOD_LABELS.items()}
    if method not in kinds:
        raise ValueError(f"method must be one of {', '.join(METHOD_LABELS.values())}, got {method!r}")
    Hd = setup.H.dense()
    e0 = setup.problem.r - setup.problem.d
    floor = reachable_floor(Hd, e0)  # the same for every run of the plant
    base = {"N": int(setup.H.N), "w_over_He0_sq": float(w / np.sum((Hd @ e0) ** 2))}
    qd_cols = {k: None for s in qd_scales for k in ratio_columns(f"final_ratio_qd_{s:g}", None)}
    classical_cols = {"n_x_zero": None, "decrease_below_eps_from": None, "decrease_total_below": None}
    if kinds[method] == "classical":
        cls = run_trials(ClassicalPOILC(w=w, implementation="auto", name=method), setup.problem, n_trials,
                         stop_on_divergence=False)
        dec = classical_decrease(Hd, cls.e, w)
        path = "fft" if setup.H.is_toeplitz and setup.H.N >= STRUCTURED_THRESHOLD else "dense"  # LiftedPlant.matvec
        return [{"mu_fraction": None, "path": f"classical {path} H e", **base, **run_facts(cls.error_norms),
                 **_stall_columns(cls, Hd, floor), **qd_cols, "n_x_zero": dec["n_x_zero"],
                 "decrease_below_eps_from": dec["decrease_below_eps_from"],
                 "decrease_total_below": dec["decrease_total_below"]}]
    p0 = kinds[method]
    rows = []
    for mu_fraction in mu_fractions:
        conf = {**ilc, "w": w, "mu_fraction": mu_fraction, "p0": p0}
        alg = adaptive_from_scenario(setup, conf, name=method)
        res = run_trials(alg, setup.problem, n_trials, stop_on_divergence=False)
        qd = dict(qd_cols)
        if p0 == "zero":  # claim C5: the final ratio at each Q_d scale
            for s in qd_scales:
                other = res if s == 1.0 else run_trials(adaptive_from_scenario(setup, conf, qd_scale=s),
                                                         setup.problem, n_trials, stop_on_divergence=False)
                qd.update(ratio_columns(f"final_ratio_qd_{s:g}", other.error_norms[-1] / other.error_norms[0]))
        rows.append({"mu_fraction": float(mu_fraction),
                     "path": "adaptive " + (alg.fast_state.path if alg.fast_state is not None else "literal"),
                     **base, **run_facts(res.error_norms), **_stall_columns(res, Hd, floor), **qd, **classical_cols})
    return rows


#: The peers of claim C11 and their tunings: model inverse gain; norm-optimal r / ||H||^2; Arimoto f
#: (gamma = f / h_l); gradient step times ||H||^2.
PEER_TUNINGS = {"model inverse": (1.0,), "norm-optimal": (1e-3, 1e-2, 1e-1), "Arimoto P-type": (0.25, 0.5, 1.0),
                "gradient": (1.9, 1.0)}


def peer_tuning_label(method: str, value: float) -> str:
    """The ``tuning`` column of a peer row.

    Examples
    --------
    >>> peer_tuning_label("norm-optimal", 1e-2), peer_tuning_label("Arimoto P-type", 0.5)
    ('r = 0.01 ||H||^2', 'gamma = 0.5 / h_l')
    """
    return {"model inverse": "gamma = {:g}", "norm-optimal": "r = {:g} ||H||^2",
            "Arimoto P-type": "gamma = {:g} / h_l", "gradient": "beta = {:g} / ||H||^2"}[method].format(value)


def _peer(method: str, value: float, setup, s2: float, arimoto_gain):
    if method == "model inverse":
        return ModelInverseILC(gamma=value)
    if method == "norm-optimal":
        return NormOptimalILC(r_weight=value * s2)
    if method == "Arimoto P-type":
        return ArimotoPType(arimoto_gain(setup.H, value))
    return GradientILC(beta=value / s2)


def peer_rows(setup, method: str, n_trials: int, arimoto_gain, tunings=None) -> list[dict]:
    """One conventional method of claim C11 at each of its tunings on one (variant, horizon), perfect model.

    ``method`` a key of :data:`PEER_TUNINGS` (``tunings`` default its values): model inverse with gain
    gamma, norm-optimal ILC with r = value ||H||^2, Arimoto P-type with gamma = ``arimoto_gain(H, value)``
    (pass :func:`supercav.studies.section3.arimoto_gain`, value / h_l: this module sits below section3 in
    the import graph), gradient ILC with beta = value / ||H||^2. Each row:
    ``tuning``, ``N``, ``indefinite`` (H + H^T has eigenvalues of both signs), ``eig_min``, ``eig_max``
    (of H + H^T), ``diverged`` and the :func:`run_facts`.
    """
    from supercav.vehicle.scenario import definiteness

    if method not in PEER_TUNINGS:
        raise ValueError(f"method must be one of {', '.join(PEER_TUNINGS)}, got {method!r}")
    s2 = setup.H.norm2() ** 2
    d = definiteness(setup.H)
    rows = []
    for value in PEER_TUNINGS[method] if tunings is None else tunings:
        res = run_trials(_peer(method, value, setup, s2, arimoto_gain), setup.problem, n_trials, stop_on_divergence=False)
        rows.append({"tuning": peer_tuning_label(method, value), "N": int(setup.H.N),
                     "indefinite": bool(d["verdict"] == "indefinite"), "eig_min": float(d["eig_min"]),
                     "eig_max": float(d["eig_max"]), "diverged": res.diverged_at is not None,
                     **run_facts(res.error_norms)})
    return rows


def shift_uncertainty_rows(channel, shift: int, levels, n_trials: int, r_cert) -> list[dict]:
    """Adaptive POILC (P_0 = 0) of a nominal channel under Delta = c S^k for c = +-level.

    The true plant is (I + c S^k) H, i.e. (1 + c z^-k) G: causal, fixed over the trials,
    ||Delta||_2 = |c| (k < N).

    Parameters
    ----------
    channel : supercav.studies.uncertainty.NominalChannel
        With P_0 = 0 (its w, mu and Q_d = q I are the run's).
    shift : int
        k.
    levels : sequence of float
        |c|, each run with both signs.
    n_trials : int
    r_cert : ndarray (n_trials,)
        The corrected Proposition 1's certified radius of trial t = 1 .. n, r_cert(t) = 1 / sqrt(kappa(H P_t))
        (:func:`supercav.studies.prop1_radius.certified_radius` of
        :func:`~supercav.studies.prop1_radius.condition_numbers`; passed in, this module sits below
        prop1_radius in the import graph).

    Returns
    -------
    list of dict
        Per c: ``sign``, ``level`` (= ||Delta||), ``N``, ``causal``, ``trials_run``, ``rises`` (||e|| rose
        beyond RISE_RTOL), ``first_rise_trial``, ``eq60_violations`` (updates violating eq. (60),
        :func:`supercav.studies.uncertainty.run_under_delta`), ``r_cert_min`` (min over the run), ``p1c_rises``
        (rises at a trial t with ||Delta|| <= r_cert(t): counterexamples to P1c), ``first_p1c_trial``,
        ``worst_ratio``, ``final_ratio`` (with their ``_below`` bounds).
    """
    r_cert = np.asarray(r_cert, dtype=float)
    if r_cert.shape != (n_trials,):
        raise ValueError(f"r_cert must have one value per trial ({n_trials}), got shape {r_cert.shape}")
    rows = []
    for sign in (-1, 1):
        for level in levels:
            spec = DeltaSpec("shift", float(level), (("k", int(shift)), ("sign", sign)))
            run = run_under_delta(channel, spec, n_trials)
            summary = _summary(channel.variant, "shift", spec.label, level, run["causal"], run)
            en = run["error_norms"]
            rose = en[1:] > en[:-1] * (1.0 + RISE_RTOL)  # rose[t - 1]: trial t
            certified = level <= r_cert[: rose.size]
            p1c = rose & certified
            rows.append({"sign": sign, "level": float(level), "N": channel.N, "causal": bool(run["causal"]),
                         "trials_run": int(en.size - 1), "rises": int(rose.sum()),
                         "first_rise_trial": None if (t := _first(rose)) is None else t + 1,
                         "eq60_violations": int(summary["eq60_violations"]),
                         "r_cert_min": float(np.min(r_cert)), "p1c_rises": int(p1c.sum()),
                         "first_p1c_trial": None if (t := _first(p1c)) is None else t + 1,
                         **ratio_columns("worst_ratio", summary["worst_ratio"]),
                         **ratio_columns("final_ratio", summary["final_ratio"])})
    return rows
