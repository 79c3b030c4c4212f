"""Baselines the ILC is compared with (claim C6), and the structure of the adaptive iterates (claim C4).

Baselines (H depends only on the fin feedback gain K, so none of them changes H):

* zero output: y = 0, ||e|| = ||r||;
* the fin LQR with N_r = 0: from zero initial state and no reference path the loop stays at
  rest, so it is the zero output again (listed because it is the natural trial 0 when the
  reference path is removed);
* the fin LQR with the DC-gain N_r (the paper's "conventional LQR", ILC trial 0);
* a finite-horizon LQ preview feed-forward on the fin: delta_f = -K x + v with the whole
  sequence v chosen knowing r over the horizon, v = argmin ||r - H_f v||^2 + rho ||v||^2
  (H_f the lifted fin feed-forward -> q map of the loop). rho -> 0 is the best the fin alone
  can do over the horizon; the module also gives rho from the LQR's own weights.

Adaptive POILC's iterates with P_0 = 0 and Q_d = q I have the form
P_j = H^T s_j(H H^T) (notes §6): :func:`p_structure_rows` reports, per trial, the extreme
eigenvalues of H P_j + P_j^T H^T, its symmetry defect and the Lyapunov residual of eq. (52).
"""

from __future__ import annotations


import numpy as np
import scipy.linalg

from supercav.ilc.fast import SVDGIState
from supercav.ilc.lifted import LiftedPlant
from supercav.ilc.markov import markov_parameters

__all__ = ["fin_feedforward_plant", "fin_preview", "preview_weights", "baseline_rows", "first_trial_below",
           "p_structure_rows", "p_structure_by_trial", "p_definiteness_by_trial", "LEAST_SQUARES_RHO"]

#: rho of the least-squares preview, relative to ||H_f||_2^2: small enough that the error is
#: set by what the fin can reach, large enough to keep the solve well conditioned.
LEAST_SQUARES_RHO = 1e-6


def preview_weights(setup, fin_lqr: dict) -> dict:
    """The two preview baselines: the LQR's own trade-off and (almost) pure least squares.

    ``rho = r_fin / q_pitch_rate`` weighs the fin feed-forward against the pitch-rate error as
    the fin LQR's cost weighs delta_f against q; ``rho = LEAST_SQUARES_RHO ||H_f||^2`` is the
    best the fin alone can do over the horizon.
    """
    nh = float(scipy.linalg.svdvals(fin_feedforward_plant(setup).dense())[0] ** 2)
    r_q = fin_lqr["r_fin"] / fin_lqr["q_pitch_rate"]
    return {f"fin LQ preview feed-forward (rho = r_fin / q_weight = {r_q:g})": r_q,
            f"fin least-squares preview feed-forward (rho = {LEAST_SQUARES_RHO:g} ||H_f||^2)": LEAST_SQUARES_RHO * nh}


def fin_feedforward_plant(setup) -> LiftedPlant:
    """Lifted map from a fin feed-forward v (delta_f = -K x + v) to q, aligned with the ILC channel.

    Uses the same relative degree l as the cavitator channel; raises ValueError if the fin
    path has another one (the samples would not line up).
    """
    A, B, C = np.asarray(setup.sysd.A), np.asarray(setup.sysd.B), np.asarray(setup.sysd.C)
    Bf = B[:, 1]
    Acl = A - np.outer(Bf, np.asarray(setup.fin.K)[0])
    l, N = setup.problem.l, setup.H.N
    h = markov_parameters(Acl, Bf, C.reshape(-1), 0.0, n_terms=N + l)
    if np.any(h[:l] != 0) or h[l] == 0:
        raise ValueError(f"the fin path does not have the cavitator channel's relative degree l = {l}")
    return LiftedPlant.from_markov(h, N, l)


def _simulate_fin_feedforward(setup, v) -> dict:
    """Time-domain run of the loop with delta_f = -K x + v(k), delta_c = 0, x(0) = 0."""
    A, B = np.asarray(setup.sysd.A), np.asarray(setup.sysd.B)
    K = np.asarray(setup.fin.K)[0]
    n = setup.r_full.size
    vv = np.zeros(n)
    vv[:v.size] = v
    x = np.zeros(2)
    alpha, q, df = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        alpha[k], q[k] = x
        df[k] = -(K @ x) + vv[k]
        x = A @ x + B[:, 1] * df[k]
    return {"t": setup.t_full, "alpha": alpha, "q": q, "delta_f": df, "delta_c": np.zeros(n)}


def fin_preview(setup, rho: float) -> dict:
    """Finite-horizon LQ preview feed-forward on the fin: v = argmin ||r - H_f v||^2 + rho ||v||^2.

    Parameters
    ----------
    setup : VehicleILC
    rho : float
        Weight on ||v||^2 (rad^-2 relative to the (rad/s)^2 of the error); > 0.

    Returns
    -------
    dict
        ``error_norm`` (lifted), ``v``, the time-domain run (``q``, ``delta_f``, ``alpha``,
        ``delta_c``, ``t``) and ``check`` = max |q_sim - H_f v| over the learnable samples.
    """
    if not rho > 0:
        raise ValueError(f"rho must be > 0, got {rho!r}")
    Hf = fin_feedforward_plant(setup).dense()
    r = setup.problem.r
    v = scipy.linalg.solve(Hf.T @ Hf + rho * np.eye(Hf.shape[0]), Hf.T @ r, assume_a="pos")
    e = r - Hf @ v
    sim = _simulate_fin_feedforward(setup, v)
    l = setup.problem.l
    check = float(np.max(np.abs(sim["q"][l:l + r.size] - Hf @ v)))
    return {"error_norm": float(np.linalg.norm(e)), "v": v, "check": check, **sim}


def first_trial_below(error_norms, value: float):
    """First trial j with ||e_j|| < value, or None."""
    hit = np.nonzero(np.asarray(error_norms) < value)[0]
    return int(hit[0]) if hit.size else None


def baseline_rows(setup, error_norms, rho_values: dict, small_angle_bound: float) -> list[dict]:
    """One row per baseline: its ||e||, the first ILC trial below it, peak |delta_f| and |alpha|.

    ``rho_values`` maps a label to the preview weight rho (e.g. {"LQ preview, rho = r_fin /
    q_weight": 100.0, "least-squares preview, rho = 1e-9 ||H_f||^2": ...}).
    """
    from supercav.vehicle.scenario import trial_peaks

    N = setup.H.N
    lqr = trial_peaks(setup, np.zeros((1, N)), small_angle_bound).iloc[0]
    r_norm = float(np.linalg.norm(setup.problem.r))
    rows = [
        {"baseline": "zero output (y = 0)", "error_norm": r_norm, "alpha_max_rad": 0.0, "delta_f_max_rad": 0.0},
        {"baseline": "fin LQR with N_r = 0 (loop at rest: y = 0)", "error_norm": r_norm, "alpha_max_rad": 0.0,
         "delta_f_max_rad": 0.0},
        {"baseline": f"fin LQR with DC-gain N_r = {setup.fin.N_r:.4g} (ILC trial 0)",
         "error_norm": float(error_norms[0]), "alpha_max_rad": float(lqr["alpha_max_rad"]),
         "delta_f_max_rad": float(lqr["delta_f_max_rad"])},
    ]
    for label, rho in rho_values.items():
        p = fin_preview(setup, rho)
        if p["check"] > 1e-9 * max(1.0, np.abs(setup.problem.r).max()):
            raise AssertionError(f"fin preview: lifted and time-domain q differ by {p['check']:.3g}")
        rows.append({"baseline": label, "error_norm": p["error_norm"], "alpha_max_rad": float(np.abs(p["alpha"]).max()),
                     "delta_f_max_rad": float(np.abs(p["delta_f"]).max()), "rho": float(rho)})
    for row in rows:
        j = first_trial_below(error_norms, row["error_norm"])
        row["ilc_beats_at_trial"] = np.nan if j is None else j
        row["inside_bound"] = bool(row["alpha_max_rad"] <= small_angle_bound and row["delta_f_max_rad"] <= small_angle_bound)
    return rows


def p_structure_rows(setup, ilc: dict, trials, p0: str = "zero") -> list[dict]:
    """H P_j + P_j^T H^T of adaptive POILC's GI iterates at the given trials (dense check).

    For each trial j: extreme eigenvalues of H P_j + P_j^T H^T, the symmetry defect
    ||H P_j - (H P_j)^T||_F / ||H P_j||_F (0 when P_j = H^T s_j(H H^T)) and the residual
    ||Q_d - H P_j - P_j^T H^T||_F of eq. (52) (||Q_d||_F = |q| sqrt(N)). The iterates come
    from the SVD fast path, P_j formed densely at each requested trial.
    """
    H = setup.H.dense()
    q = float(ilc["qd"])
    gi = SVDGIState(H, q, p0)
    gi.start(float(ilc["mu_fraction"]) * gi.mu_bound)
    want = sorted(set(int(t) for t in trials))
    rows, j = [], 0
    for t in want:
        while j < t:
            gi.advance()
            j += 1
        P = gi.dense_P()
        HP = H @ P
        M = HP + HP.T
        ev = scipy.linalg.eigvalsh(M)
        rows.append({"variant": setup.variant, "p0": p0, "trial": t, "eig_min": float(ev[0]), "eig_max": float(ev[-1]),
                     "symmetry_defect": float(np.linalg.norm(HP - HP.T) / max(np.linalg.norm(HP), 1e-300)),
                     "lyapunov_residual": float(np.linalg.norm(q * np.eye(H.shape[0]) - M)),
                     "qd_norm": float(abs(q) * np.sqrt(H.shape[0]))})
    return rows


def p_structure_by_trial(setup, ilc: dict, n_trials: int) -> dict:
    """Extreme eigenvalues of H P_j + P_j^T H^T for every trial j = 1..n (P_0 = 0, Q_d = q I).

    In the SVD basis H = U S V^T the GI iterate is P_j = V diag(x_j) U^T, so
    H P_j = U diag(s x_j) U^T is symmetric and H P_j + P_j^T H^T has the eigenvalues 2 s x_j
    exactly (dense check: :func:`p_structure_rows`).
    """
    gi = SVDGIState(setup.H.dense(), float(ilc["qd"]), "zero")
    if not gi.diagonal:
        raise ValueError("p_structure_by_trial needs P_0 = 0 and Q_d = q I")
    gi.start(float(ilc["mu_fraction"]) * gi.mu_bound)
    lo, hi, res = [], [], []
    for _ in range(n_trials):
        gi.advance()
        ev = 2.0 * gi.s * gi.x
        lo.append(float(ev.min()))
        hi.append(float(ev.max()))
        res.append(gi.residual)
    return {"trial": np.arange(1, n_trials + 1), "eig_min": np.array(lo), "eig_max": np.array(hi),
            "lyapunov_residual": np.array(res)}


def _is_definite(M: np.ndarray) -> bool:
    """True when the symmetric M is positive or negative definite (a Cholesky factor exists)."""
    for sign in (-1.0, 1.0):
        try:
            np.linalg.cholesky(sign * M)
            return True
        except np.linalg.LinAlgError:
            continue
    return False


def p_definiteness_by_trial(setup, ilc: dict, n_trials: int, p0: str = "zero") -> list[dict]:
    """Whether H P_j + P_j^T H^T is sign-definite on every trial j = 1..n (any P_0).

    In the SVD basis H = U S V^T with P = V X U^T, H P + P^T H^T = U (S X + X^T S) U^T, so its
    definiteness is that of S X + X^T S (a Cholesky factorisation per trial, of one sign or
    the other). For P_0 = 0 and Q_d = q I the iterate is diagonal and the test reads the
    signs of 2 s x directly.
    """
    gi = SVDGIState(setup.H.dense(), float(ilc["qd"]), p0)
    gi.start(float(ilc["mu_fraction"]) * gi.mu_bound)
    rows = []
    for j in range(1, n_trials + 1):
        gi.advance()
        if gi.diagonal:
            ev = 2.0 * gi.s * gi.x
            definite = bool(np.all(ev < 0) or np.all(ev > 0))
        else:
            SX = gi.s[:, None] * gi.X
            definite = _is_definite(SX + SX.T)
        rows.append({"variant": setup.variant, "p0": p0, "trial": j, "definite": definite})
    return rows
